"""Velocity correlation C(x): grid/FFT estimator against the pair definition, xi of known fields."""

import numpy as np
import pytest

from shearjam.analysis import VelocityCorrelation, velocity_correlation
from shearjam.analysis.correlation import exact_pair_sums, grid_pair_sums
from shearjam.frame import Frame


@pytest.mark.parametrize("box", [(15.0, 12.0, 3.7), (14.0, 14.0, -6.9)])
def test_grid_estimator_averages_to_the_pair_definition(box):
    rng = np.random.default_rng(0)
    n = 250
    pos = np.column_stack([rng.uniform(0, box[0], n), rng.uniform(0, box[1], n)])
    v = np.sin(2 * np.pi * pos[:, 0] / (box[0] / 2)) + rng.normal(0, 0.3, n)
    exact_v, exact_n = exact_pair_sums(pos, v, box, 0.5, 1.0)
    nx = int(round(box[0] / 0.5))
    acc_v, acc_n = np.zeros_like(exact_v), np.zeros_like(exact_n)
    m = 3000
    for _ in range(m):
        off = rng.uniform(0, 1, 2) * np.array([box[0] / nx, box[1] / round(box[1])])
        sv, sn = grid_pair_sums(pos, v, box, 0.5, 1.0, offset=off)
        acc_v += sv
        acc_n += sn
    # the average over random grid offsets converges to the tent-kernel pair sums
    np.testing.assert_allclose(acc_n / m, exact_n, rtol=0.03, atol=0.5)
    np.testing.assert_allclose(acc_v / m, exact_v, atol=0.03 * np.abs(exact_v).max())
    # while a single grid is not the pair definition (the check above is not trivial)
    sv, _ = grid_pair_sums(pos, v, box, 0.5, 1.0)
    assert np.abs(sv - exact_v).max() > 0.03 * np.abs(exact_v).max()


def _wave_frames(n_frames, wavelength, box, n=400, noise=0.5, seed=1):
    rng = np.random.default_rng(seed)
    for k in range(n_frames):
        pos = np.column_stack([rng.uniform(0, box[0], n), rng.uniform(0, box[1], n)])
        phase = rng.uniform(0, 2 * np.pi)
        vy = np.cos(2 * np.pi * pos[:, 0] / wavelength + phase) + rng.normal(0, noise, n)
        vel = np.column_stack([rng.normal(size=n), vy])
        yield Frame(positions=pos, box=box, time=float(k), strain=0.1 * k, velocities=vel)


def _mexican_hat_frames(n_frames, s, box, n=500, seed=1):
    """v_y(x) a random field with C(x) = (1 - x^2/s^2) exp(-x^2 / 2 s^2): minimum at sqrt(3) s."""
    rng = np.random.default_rng(seed)
    q = 2 * np.pi * np.arange(1, 200) / box[0]
    amp = np.sqrt(2 * q ** 2 * np.exp(-(q * s) ** 2 / 2))
    for k in range(n_frames):
        pos = np.column_stack([rng.uniform(0, box[0], n), rng.uniform(0, box[1], n)])
        phase = rng.uniform(0, 2 * np.pi, q.size)
        vy = np.cos(np.outer(pos[:, 0], q) + phase) @ amp
        yield Frame(positions=pos, box=box, time=float(k), strain=0.1 * k,
                    velocities=np.column_stack([np.zeros(n), vy]))


def _hat(x, s):
    return (1 - x ** 2 / s ** 2) * np.exp(-x ** 2 / (2 * s ** 2))


def test_xi_of_a_field_with_a_known_minimum():
    box, s = (30.0, 10.0, 2.0), 2.0
    frames = list(_mexican_hat_frames(150, s, box))
    res = velocity_correlation(frames, discard_strain=0.0, block_strain=1.0)
    assert res.xi == pytest.approx(np.sqrt(3) * s, abs=0.1)
    # what the estimator should give: the tent-smoothed C(x) on 0.5-wide bins, parabolic minimum
    u = np.linspace(-1, 1, 2001)
    w = np.clip(1 - np.abs(u), 0, None)
    c = [np.sum(w * _hat(np.abs(xb + 0.5 * u), s)) for xb in (3.0, 3.5, 4.0)]
    expected = 3.5 + 0.25 * (c[0] - c[2]) / (c[0] - 2 * c[1] + c[2])
    assert abs(res.xi - expected) < 3 * res.xi_err
    assert 0 < res.xi_err < 0.2 and res.n_blocks >= 4
    assert not res.xi_at_half_box and res.xi_significant
    t = res.table
    x = t["x"].to_numpy()
    expect = _hat(x, s)
    np.testing.assert_allclose(t["C_norm"][x > 0.6], expect[x > 0.6], atol=0.08)
    assert t["C_norm"].iloc[0] == 1.0
    # the exact pair estimator gives the same xi within the errors
    pairs = velocity_correlation(frames[:40], discard_strain=0.0, method="pairs", block_strain=0.5)
    grid = velocity_correlation(frames[:40], discard_strain=0.0, block_strain=0.5)
    assert abs(pairs.xi - np.sqrt(3) * s) < 0.15
    assert pairs.xi == pytest.approx(grid.xi, abs=3 * np.hypot(pairs.xi_err, grid.xi_err))


def test_xi_at_half_box_is_flagged():
    box = (12.0, 12.0, 0.0)
    res = velocity_correlation(list(_wave_frames(60, 12.0, box)), discard_strain=0.0)
    assert res.xi == pytest.approx(6.0, abs=0.3)
    assert res.xi_at_half_box
    d = res.to_dict()
    assert d["xi_at_half_box"] is True and set(res.scalars()) >= {"xi", "xi_err"}


def test_uncorrelated_field_has_no_negative_minimum_or_a_tiny_one():
    rng = np.random.default_rng(3)
    frames = [Frame(positions=rng.uniform(0, 10, (300, 2)), box=(10.0, 10.0, 0.0), strain=float(k),
                    velocities=rng.normal(size=(300, 2))) for k in range(20)]
    res = velocity_correlation(frames, discard_strain=0.0)
    assert np.all(np.abs(res.table["C_norm"][1:]) < 0.05)
    assert not res.xi_significant


def test_accumulator_needs_velocities():
    acc = VelocityCorrelation(discard_strain=0.0)
    with pytest.raises(Exception, match="velocities"):
        acc.update(Frame(positions=np.zeros((3, 2)), box=(5.0, 5.0, 0.0), strain=0.0))
