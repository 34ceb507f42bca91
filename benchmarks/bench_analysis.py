"""Throughput and memory of the transverse-MSD analysis, against MDAnalysis in the same run.

Measures (timings exclude generating the synthetic data, which is made in chunks):

1. ``TransverseMSD`` on N = 8192 random walks for ``--frames`` (>= 1e4) frames:
   frames/s and bytes/s (positions, float64 x and y), accumulator only (frames
   carry the displacement, as our driver's do) and through ``read_trajectory``
   from wrapped positions (unwrapping included);
2. peak traced memory of the accumulation at two run lengths (it must not
   grow with the number of frames);
3. reading a LAMMPS text dump of N = 8192 (``--dump-frames`` frames), and
   ASE's reader on the first frames of the same file for reference;
4. MDAnalysis ``EinsteinMSD`` (y only, the same unsheared data) on a
   ``MemoryReader`` at a few lengths, with our accumulator on the same frames,
   and the scaling of both.  Without ``tidynamics`` MDAnalysis's FFT path is
   unavailable and its windowed algorithm (O(T^2 N)) is timed; that is said in
   the output.

The last line of stdout is one JSON object with all figures.

Usage::

    python benchmarks/bench_analysis.py            # full (about a minute or two)
    python benchmarks/bench_analysis.py --quick    # small sizes, seconds
"""

import argparse
import json
import os
import pickle
import resource
import sys
import tempfile
import time
import tracemalloc

import numpy as np

from shearjam.analysis import TransverseMSD, read_trajectory, write_lammps_dump
from shearjam.frame import Frame


def _chunks(n_particles, n_frames, chunk, seed=0, box=90.0):
    """Yield (y_unwrapped, x) chunks of random walks, continuing across chunks."""
    rng = np.random.default_rng(seed)
    y = rng.uniform(0, box, n_particles)
    x = rng.uniform(0, box, n_particles)
    done = 0
    while done < n_frames:
        m = min(chunk, n_frames - done)
        steps = rng.normal(0.0, 0.05, size=(m, n_particles))
        steps[0] += y
        ys = np.cumsum(steps, axis=0)
        y = ys[-1].copy()
        yield ys, np.broadcast_to(x, ys.shape)
        done += m


def bench_accumulator(n, frames, chunk=500, box=90.0, trace=False):
    """Time TransverseMSD.update over frames that carry the displacement (as our driver's).

    Returns (seconds, peak traced memory allocated while updating beyond what
    was live before, accumulator state in bytes, result).  Tracing memory slows
    allocation, so time and memory come from separate calls (``trace``).
    """
    acc = TransverseMSD(rate=1e-3, discard_strain=0.0)
    zeros = np.zeros(n)
    k = 0
    elapsed = 0.0
    peak_extra = 0
    if trace:
        tracemalloc.start()
    for ys, xs in _chunks(n, frames, chunk, box=box):
        batch = [Frame(positions=np.column_stack([xs[i], zeros]), box=(box, box, 0.0),
                       time=float(k + i), nonaffine_displacement=np.column_stack([zeros, ys[i]]))
                 for i in range(ys.shape[0])]
        if trace:
            base = tracemalloc.get_traced_memory()[0]
            tracemalloc.reset_peak()
        t0 = time.perf_counter()
        for frame in batch:
            acc.update(frame)
        elapsed += time.perf_counter() - t0
        if trace:
            peak_extra = max(peak_extra, tracemalloc.get_traced_memory()[1] - base)
        del batch
        k += ys.shape[0]
    if trace:
        tracemalloc.stop()
    state = len(pickle.dumps(acc))
    return elapsed, peak_extra, state, acc.result()


def _wrapped_stream(n, frames, chunk=500, box=90.0):
    k = 0
    for ys, xs in _chunks(n, frames, chunk, box=box):
        wrapped = np.mod(ys, box)
        for i in range(ys.shape[0]):
            yield Frame(positions=np.column_stack([xs[i], wrapped[i]]), box=(box, box, 0.0),
                        time=float(k + i))
        k += ys.shape[0]


def bench_reader_pipeline(n, frames):
    """read_trajectory (unwrapping wrapped positions) + TransverseMSD, minus making the data."""
    t0 = time.perf_counter()
    for _ in _wrapped_stream(n, frames):
        pass
    t_make = time.perf_counter() - t0
    acc = TransverseMSD(rate=1e-3, discard_strain=0.0)
    t0 = time.perf_counter()
    for frame in read_trajectory(_wrapped_stream(n, frames)):
        acc.update(frame)
    return time.perf_counter() - t0 - t_make


def bench_dump(n, frames, tmpdir):
    path = os.path.join(tmpdir, "bench.dump")
    rng = np.random.default_rng(1)
    L = 90.0

    def gen():
        pos = rng.uniform(0, L, size=(n, 2))
        for k in range(frames):
            pos = np.mod(pos + rng.normal(0, 0.05, pos.shape), L)
            xy = ((k * 0.3 + L / 2) % L) - L / 2
            yield Frame(positions=pos, box=(L, L, xy), step=k * 100, ids=np.arange(1, n + 1),
                        image=np.zeros((n, 2), dtype=np.int64),
                        velocities=rng.normal(size=(n, 2)), radii=np.full(n, 0.5))
    write_lammps_dump(path, gen())
    size = os.path.getsize(path)
    t0 = time.perf_counter()
    count = 0
    for _ in read_trajectory(path, timestep=0.1, rate=1e-3):
        count += 1
    ours = time.perf_counter() - t0
    ase_frames = min(3, frames)
    ase_time = float("nan")
    try:
        import ase.io
        t0 = time.perf_counter()
        ase.io.read(path, index=f":{ase_frames}", format="lammps-dump-text")
        ase_time = time.perf_counter() - t0
    except Exception as exc:  # report, do not fail the benchmark
        print(f"ASE reader failed: {exc}", file=sys.stderr)
    os.remove(path)
    return {"dump_frames": count, "dump_bytes": size, "dump_read_s": ours,
            "dump_frames_per_s": count / ours, "dump_MB_per_s": size / ours / 1e6,
            "ase_frames": ase_frames, "ase_read_s": ase_time,
            "ase_frames_per_s": ase_frames / ase_time if ase_time == ase_time else None}


def bench_mdanalysis(n, lengths):
    try:
        import MDAnalysis as mda
        from MDAnalysis.analysis.msd import EinsteinMSD
        from MDAnalysis.coordinates.memory import MemoryReader
    except ImportError:
        return {"mdanalysis": "not installed"}
    try:
        import tidynamics  # noqa: F401
        fft = True
    except ImportError:
        fft = False
    rows = []
    for T in lengths:
        ys = next(_chunks(n, T, T))[0]
        coords = np.zeros((T, n, 3), dtype=np.float32)
        coords[:, :, 1] = ys
        u = mda.Universe.empty(n, trajectory=True)
        u.load_new(coords, format=MemoryReader)
        t0 = time.perf_counter()
        ref = EinsteinMSD(u, select="all", msd_type="y", fft=fft).run().results.timeseries
        t_mda = time.perf_counter() - t0
        # ours on exactly the same (float32-rounded) data
        acc = TransverseMSD(rate=1.0, discard_strain=0.0)
        yy = coords[:, :, 1].astype(float)
        zeros = np.zeros(n)
        frames = [Frame(positions=np.zeros((n, 2)), box=(1e9, 1e9, 0.0), time=float(i),
                        nonaffine_displacement=np.column_stack([zeros, yy[i]])) for i in range(T)]
        t0 = time.perf_counter()
        for f in frames:
            acc.update(f)
        res = acc.result()
        t_ours = time.perf_counter() - t0
        level0 = res.msd[res.msd.lag_frames < 16]
        diff = float(np.max(np.abs(level0.msd.to_numpy() - ref[level0.lag_frames.to_numpy()])))
        rows.append({"frames": T, "mdanalysis_s": t_mda, "mdanalysis_frames_per_s": T / t_mda,
                     "mdanalysis_coordinate_MB": coords.nbytes / 1e6,
                     "ours_s": t_ours, "ours_frames_per_s": T / t_ours, "max_abs_diff_level0": diff})
        del u, coords, frames
    out = {"mdanalysis_fft": fft, "mdanalysis_runs": rows}
    if len(rows) >= 2:
        a, b = rows[0], rows[-1]
        out["mdanalysis_time_exponent"] = float(np.log(b["mdanalysis_s"] / a["mdanalysis_s"])
                                                / np.log(b["frames"] / a["frames"]))
        out["ours_time_exponent"] = float(np.log(b["ours_s"] / a["ours_s"])
                                          / np.log(b["frames"] / a["frames"]))
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=8192)
    parser.add_argument("--frames", type=int, default=10000)
    parser.add_argument("--dump-frames", type=int, default=40)
    parser.add_argument("--mda-frames", default="150,300")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    if args.quick:
        args.particles, args.frames, args.dump_frames, args.mda_frames = 1024, 1000, 5, "100,200"
    n = args.particles
    out = {"n_particles": n, "load_average": os.getloadavg()[0]}

    # warm the compiled kernel once (cache=True keeps it on disk)
    bench_accumulator(64, 50)
    t, _, state, res = bench_accumulator(n, args.frames)
    _, peak, _, _ = bench_accumulator(n, args.frames, trace=True)
    bytes_per_frame = n * 2 * 8
    out.update({"msd_frames": args.frames, "msd_s": t, "msd_frames_per_s": args.frames / t,
                "msd_MB_per_s": args.frames * bytes_per_frame / t / 1e6,
                "msd_peak_extra_MB": peak / 1e6, "msd_state_MB": state / 1e6,
                "msd_lags": int(len(res.msd)), "msd_max_lag_frames": int(res.msd.lag_frames.max())})
    short = max(1000, args.frames // 5)
    _, peak_short, state_short, _ = bench_accumulator(n, short, trace=True)
    out.update({"msd_short_run_frames": short, "msd_peak_extra_MB_short_run": peak_short / 1e6,
                "msd_state_MB_short_run": state_short / 1e6})
    t_r = bench_reader_pipeline(n, short)
    out.update({"reader_msd_frames": short, "reader_msd_frames_per_s": short / t_r,
                "reader_msd_MB_per_s": short * bytes_per_frame / t_r / 1e6})
    with tempfile.TemporaryDirectory() as tmp:
        out.update(bench_dump(n, args.dump_frames, tmp))
    out.update(bench_mdanalysis(n, [int(v) for v in args.mda_frames.split(",")]))
    out["max_rss_MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3

    print(f"TransverseMSD, N={n}: {out['msd_frames_per_s']:.0f} frames/s "
          f"({out['msd_MB_per_s']:.0f} MB/s) over {args.frames} frames; state "
          f"{out['msd_state_MB']:.1f} MB, peak extra while updating {out['msd_peak_extra_MB']:.2f} MB "
          f"({out['msd_short_run_frames']} frames: state {out['msd_state_MB_short_run']:.1f} MB, "
          f"peak extra {out['msd_peak_extra_MB_short_run']:.2f} MB)")
    print(f"through read_trajectory (unwrapping wrapped positions): "
          f"{out['reader_msd_frames_per_s']:.0f} frames/s")
    print(f"LAMMPS dump read: {out['dump_frames_per_s']:.1f} frames/s ({out['dump_MB_per_s']:.0f} MB/s); "
          f"ASE's reader: {out['ase_frames_per_s'] or float('nan'):.2f} frames/s")
    for row in out.get("mdanalysis_runs", []):
        print(f"MDAnalysis EinsteinMSD (fft={out['mdanalysis_fft']}) T={row['frames']}: "
              f"{row['mdanalysis_frames_per_s']:.1f} frames/s; ours on the same frames "
              f"{row['ours_frames_per_s']:.0f} frames/s; level-0 max |diff| {row['max_abs_diff_level0']:.1e}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
