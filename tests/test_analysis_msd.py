"""Transverse MSD and D/rate: known diffusion, MDAnalysis, error calibration, streaming."""

import pickle

import numpy as np
import pandas as pd
import pytest

from shearjam.analysis import TransverseMSD, read_trajectory, transverse_msd, write_lammps_dump
from shearjam.analysis.synthetic import sheared_random_walks
from shearjam.errors import InputError
from shearjam.frame import Frame


def test_strain_is_taken_from_a_ten_digit_lammps_dump(tmp_path):
    """The tilt history of a dump written with 10 significant digits (not rate * time) is the strain axis."""
    import re
    rate, frame_time = 0.02, 2.5                       # strain 0.05 per frame: the tilt flips often
    frames = sheared_random_walks(30, 400, box_length=12.0, rate=rate, frame_time=frame_time,
                                  diffusivity=0.01, seed=4)
    path = tmp_path / "walk.dump"
    write_lammps_dump(path, frames)
    text = path.read_text()
    # LAMMPS-like: box bounds and tilt with 10 significant digits
    ten = re.sub(r"(?m)^(\S+) (\S+) (\S+)$", lambda m: " ".join(f"{float(v):.10g}" for v in m.groups()), text)
    assert ten != text
    path.write_text(ten)
    stated = 1.03 * rate                                # a rate 3 % off: lags must not follow it
    res = transverse_msd(path, rate=stated, timestep=frame_time, window=(1.0, 100.0))
    spacing = rate * frame_time
    np.testing.assert_allclose(res.msd["strain"], res.msd["lag_frames"] * spacing, rtol=1e-8)
    np.testing.assert_allclose(res.msd["lag_time"], res.msd["strain"] / stated, rtol=1e-12)
    assert np.isfinite(res.D_over_rate)


def test_strain_comes_from_the_frames_not_rate_times_time():
    rate = 0.1
    y = np.cumsum(np.random.default_rng(0).normal(size=(50, 4)), axis=0)
    frames = list(_walk_frames(y, dg=1.0))
    for k, fr in enumerate(frames):       # strains 0.3 per frame, times 1: rate * time would say 0.1
        fr.strain = 0.3 * k
    acc = TransverseMSD(rate=rate, discard_strain=0.6, lags_per_level=4)
    for fr in frames:
        acc.update(fr)
    res = acc.result()
    assert res.n_frames == 48                        # the cut: 0.6 of strain is two frames, not six
    np.testing.assert_allclose(res.msd["strain"], 0.3 * res.msd["lag_frames"], rtol=1e-12)


def _walk_frames(y, dg=1.0, L=1e9):
    n = y.shape[1]
    for k in range(y.shape[0]):
        yield Frame(positions=np.zeros((n, 2)), box=(L, L, 0.0), time=k * dg,
                    nonaffine_displacement=np.column_stack([np.zeros(n), y[k]]))


def test_sheared_lammps_dump_gives_the_known_diffusivity(tmp_path):
    rate, D, frame_time = 0.02, 0.01, 2.5          # D/rate = 0.5 d0^2, strain 0.05 per frame
    frames = sheared_random_walks(100, 2000, box_length=12.0, rate=rate, frame_time=frame_time,
                                  diffusivity=D, seed=11)
    path = tmp_path / "walk.dump"
    write_lammps_dump(path, frames)
    res = transverse_msd(path, rate=rate, timestep=frame_time, window=(1.0, 100.0))
    assert res.n_blocks >= 4
    assert res.window_used[0] >= 1.0 and res.window_used[1] <= 100.0
    assert np.isfinite(res.D_over_rate_err) and res.D_over_rate_err > 0
    assert abs(res.D_over_rate - D / rate) < 3 * res.D_over_rate_err
    # the MSD is diffusive at every lag: Delta^2 = 2 D tau
    t = res.msd
    np.testing.assert_allclose(t["msd"], 2 * D * t["lag_time"], rtol=0.2)


def test_msd_equals_mdanalysis_einstein_msd():
    mda = pytest.importorskip("MDAnalysis")
    from MDAnalysis.analysis.msd import EinsteinMSD
    from MDAnalysis.coordinates.memory import MemoryReader
    try:
        import tidynamics  # noqa: F401
        fft = True
    except ImportError:
        fft = False     # the windowed algorithm computes the same all-origins average
    rng = np.random.default_rng(5)
    T, N, L, m = 700, 30, 7.0, 8
    # MDAnalysis holds float32 coordinates: use values it represents exactly
    y = np.cumsum(rng.normal(0, 0.3, size=(T, N)), axis=0).astype(np.float32).astype(float)
    x = rng.uniform(0, L, size=(T, N))
    pos = np.stack([x, np.mod(y, L)], axis=2)   # wrapped: our reader unwraps it
    acc = TransverseMSD(rate=1.0, discard_strain=0.0, lags_per_level=m)
    for frame in read_trajectory(pos, box=(L, L, 0.0), timestep=1.0):
        acc.update(frame)
    table = acc.result().msd

    def mdanalysis_msd(stride):
        u = mda.Universe.empty(N, trajectory=True)
        coords = np.zeros((T, N, 3), dtype=np.float32)
        coords[:, :, 1] = y
        u.load_new(coords[::stride], format=MemoryReader)
        return EinsteinMSD(u, select="all", msd_type="y", fft=fft).run().results.timeseries

    # level l of the multiple-tau scheme is the all-origins MSD of the trajectory strided by m**l
    for level in range(3):
        stride = m ** level
        rows = table[(table.lag_frames >= stride) & (table.lag_frames < stride * m)]
        assert len(rows) == m - 1
        ref = mdanalysis_msd(stride)[rows.lag_frames.to_numpy() // stride]
        np.testing.assert_allclose(rows.msd.to_numpy(), ref, rtol=0, atol=1e-10)


def _one_run(seed, T=1200, N=64, sd=0.2, dg=0.05):
    rng = np.random.default_rng(seed)
    y = np.cumsum(rng.normal(0, sd, size=(T, N)), axis=0)
    acc = TransverseMSD(rate=1.0, discard_strain=1.0)
    for frame in _walk_frames(y, dg):
        acc.update(frame)
    return acc.result()


def test_error_of_d_matches_the_scatter_of_independent_runs():
    results = [_one_run(seed) for seed in range(100)]
    d = np.array([r.D_over_rate for r in results])
    err = np.array([r.D_over_rate_err for r in results])
    naive = np.array([r.D_over_rate_err_naive for r in results])
    truth = 0.2 ** 2 / 2 / 0.05
    scatter = d.std(ddof=1)
    # with 100 runs the scatter is known to ~7 %, the mean error (from 4-8 blocks
    # per run) to a few %: the reported error must match the scatter
    assert 0.8 < scatter / err.mean() < 1.25, (scatter, err.mean())
    # and cover the truth about as often as a standard error should (few blocks: t-like tails)
    assert 0.55 < np.mean(np.abs(d - truth) < err) < 0.8
    # a naive error over lags is several times too small (so this test can fail)
    assert scatter / naive.mean() > 3
    assert abs(d.mean() - truth) < 3 * scatter / np.sqrt(len(d))
    # the window was clipped to the data: 4 complete blocks of a 59-strain run
    assert results[0].n_blocks >= 4 and results[0].window_used[1] < 59 / 4


def test_streaming_equals_stored_and_pickles(tmp_path):
    frames = list(sheared_random_walks(30, 400, box_length=9.0, rate=0.05, frame_time=1.0,
                                       diffusivity=0.02, seed=2))
    path = tmp_path / "w.dump"
    write_lammps_dump(path, frames)
    stored = transverse_msd(path, rate=0.05, timestep=1.0, window=(1.0, 5.0))
    acc = TransverseMSD(rate=0.05, window=(1.0, 5.0))
    for k, frame in enumerate(read_trajectory(frames)):
        acc.update(frame)
        if k == 200:                      # a checkpoint in the middle of the run
            acc = pickle.loads(pickle.dumps(acc))
    live = acc.result()
    np.testing.assert_allclose(live.msd["msd"], stored.msd["msd"], rtol=1e-8)
    assert live.D_over_rate == pytest.approx(stored.D_over_rate, rel=1e-8)
    assert live.D_over_rate_err == pytest.approx(stored.D_over_rate_err, rel=1e-6)


def test_memory_grows_only_by_ring_levels():
    def size(T):
        rng = np.random.default_rng(0)
        acc = TransverseMSD(rate=1.0, discard_strain=0.0)
        for frame in _walk_frames(np.cumsum(rng.normal(size=(T, 10)), axis=0), 0.01):
            acc.update(frame)
        # the convergence log adds one record per doubling of the strain (O(log T)): set apart
        log = acc.__dict__.pop("_convergence")
        return len(pickle.dumps(acc)), acc.result(), len(log["rows"]), acc._buffers.shape[0]
    small, _, rows_small, levels_small = size(300)
    large, res, rows_large, levels_large = size(6000)
    # one ring level (N x m floats) per factor m = 16 of the run, added as it is reached
    assert (levels_small, levels_large) == (3, 4)
    assert 10 * 16 * 8 <= large - small <= 10 * 16 * 8 + 64
    assert rows_large - rows_small == 4           # 3 -> 60 strain: 4 more doublings
    assert res.msd["lag_frames"].max() >= 4096   # long lags are still there


def test_ring_levels_added_mid_batch_or_between_batches_give_the_same_numbers():
    """Levels are allocated as reached; where that happens (a batch, between batches) does not matter."""
    from types import SimpleNamespace
    y = np.cumsum(np.random.default_rng(2).normal(0, 0.1, size=(1100, 20)), axis=0)
    tables = []
    for size in (1, 5, 64, 1100):
        acc = TransverseMSD(rate=1.0, discard_strain=0.0, lags_per_level=4)
        for start in range(0, len(y), size):
            k = np.arange(start, min(len(y), start + size))
            values = np.zeros((k.size, y.shape[1], 2))
            values[:, :, 1] = y[k]
            acc.update_batch(SimpleNamespace(steps=k, strain=0.01 * k, time=0.01 * k, values=values))
        assert acc._buffers.shape[0] == 6          # 4**5 = 1024 <= 1099 < 4**6
        tables.append(acc.result().msd)
    for table in tables[1:]:
        pd.testing.assert_frame_equal(table, tables[0], rtol=1e-13, atol=0)   # sums regrouped by batch
    assert tables[0]["lag_frames"].max() == 4 ** 5    # sample 0 is the one origin of level 5


def test_bad_input_is_refused():
    with pytest.raises(InputError, match="window"):
        TransverseMSD(window=(5, 1))
    acc = TransverseMSD(rate=1.0, discard_strain=0.0)
    frames = list(_walk_frames(np.zeros((4, 3))))
    acc.update(frames[0])
    acc.update(frames[1])
    frames[2].time = 2.5
    with pytest.raises(InputError, match="equally spaced"):
        acc.update(frames[2])
    with pytest.raises(InputError, match="no steady-state"):
        TransverseMSD(rate=1.0).result()
