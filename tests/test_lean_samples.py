"""The faster samplers and records of the N = 1024 scene give the numbers before them (issue 8).

Each piece is checked against the code it replaces (kept, or frozen here):
the velocity-grid binning that tests the floors' margin instead of dividing
(against :func:`_kernels._velocity_grid_exact`, bit for bit, on grids built to
land on the cells' edges).
"""

import numpy as np

from shearjam.simulate import _kernels as K


def _grid_inputs(rng, n, xy_fraction, on_edges):
    lx, ly = 31.36930433493474, 15.68465216746737
    nx, ny = 63, 31
    hx, hy = lx / nx, ly / ny
    xyd = xy_fraction * lx
    y = rng.uniform(0, ly, n)
    x = rng.uniform(0, lx, n) + y / ly * xyd
    if on_edges:                 # multiples of the cell sizes: quotients at integers, +- rounding
        x[: n // 2] = rng.integers(0, nx, n // 2) * hx
        y[n // 4: 3 * n // 4] = rng.integers(0, ny, n // 2) * hy
    wrapped = np.ascontiguousarray(np.stack([x, y], axis=1))
    inv = rng.permutation(n)
    forces = rng.normal(size=(n, 2))
    geom = np.array([[nx, ny, hx, hy]])
    offsets = rng.uniform(0, 1, (1, 8, 2))
    if on_edges:
        offsets[0, :4] = 0.0
    return geom, offsets, wrapped, inv, forces, lx, ly, xyd


def test_velocity_grid_is_the_dividing_binning_bit_for_bit():
    rng = np.random.default_rng(11)
    seen_fallback = False
    for xy_fraction in (0.0, 0.4, -0.48):
        for on_edges in (False, True):
            geom, offsets, wrapped, inv, forces, lx, ly, xyd = _grid_inputs(rng, 1024, xy_fraction, on_edges)
            cells = geom[0, 0] * geom[0, 1]
            for eta in (1.0, 0.7):
                fast, exact = np.zeros((8, 2, int(cells))), np.zeros((8, 2, int(cells)))
                s_fast, s_exact = np.zeros(8), np.zeros(8)
                c_fast, c_exact = np.zeros(1, np.int64), np.zeros(1, np.int64)
                for row in range(8):
                    K._velocity_grid(0, row, geom, offsets, c_fast, wrapped, inv, forces, eta, lx, ly,
                                     xyd, fast, s_fast)
                    K._velocity_grid_exact(0, row, geom, offsets, c_exact, wrapped, inv, forces, eta,
                                           lx, ly, xyd, exact, s_exact)
                assert fast.tobytes() == exact.tobytes()
                assert s_fast.tobytes() == s_exact.tobytes()
                assert c_fast[0] == c_exact[0] == 8
            if on_edges:
                # the edges are where the reciprocal's floor is wrong: binning them without
                # the exact fallback would put disks in the neighbouring cell
                h = geom[0, 2]
                q = wrapped[:, 0] * (1.0 / h)
                seen_fallback |= bool(np.any(np.floor(q) != np.floor(wrapped[:, 0] / h)))
    assert seen_fallback


# ---------------------------------------------------------------- series_error of one series
from shearjam.analysis import uncertainty  # noqa: E402


def _frozen_series_error(series, min_blocks=4):
    """series_error before its compiled level choice (the array expressions)."""
    x = np.asarray(series, dtype=float)
    n = x.size
    mean = float(x.mean()) if n else float("nan")
    nan = float("nan")
    if n < max(2, min_blocks):
        return uncertainty.MeanError(mean, nan, nan, nan, int(n))
    var0 = float(x.var(ddof=1))
    if var0 == 0.0:
        return uncertainty.MeanError(mean, 0.0, float(n), float(n - 1), int(n))
    s, gamma, sizes = uncertainty._blocking_levels(x[:, None], min_blocks)
    err, nb = uncertainty._blocking_choice(s, gamma, sizes)
    err, nb = float(err[0]), float(nb[0])
    n_eff = var0 / err ** 2 if err > 0 else float(n)
    return uncertainty.MeanError(mean, err, float(min(n_eff, n)), float(nb - 1), int(nb))


def _series_cases():
    rng = np.random.default_rng(4)
    cases = []
    for n in (2, 3, 4, 5, 7, 8, 31, 64, 100, 999, 1000, 1024, 4097):
        for rho in (0.0, 0.6, 0.95, -0.5):
            x = np.empty(n)
            x[0] = rng.normal()
            for i in range(1, n):
                x[i] = rho * x[i - 1] + np.sqrt(1 - rho * rho) * rng.normal()
            cases.append(x + rng.choice([0.0, 3.0, -1e4]))
    steps = np.repeat([0.0, 1.0], 50)                     # strongly correlated: a coarse level
    cases += [steps, np.ones(40), np.r_[np.ones(39), 2.0], np.arange(12.0),
              np.r_[rng.normal(size=30), np.nan], np.r_[rng.normal(size=30), np.inf],
              rng.normal(size=(200, 3))[:, 1]]            # a strided column
    return cases


def test_series_error_is_the_array_expressions_bit_for_bit():
    for x in _series_cases():
        for min_blocks in (4, 2, 8):
            with np.errstate(invalid="ignore"):      # (the inf case: its variance)
                new, old = uncertainty.series_error(x, min_blocks), _frozen_series_error(x, min_blocks)
            for name in ("mean", "err", "n_eff", "dof", "n_blocks"):
                a, b = float(getattr(new, name)), float(getattr(old, name))
                assert (a == b) or (np.isnan(a) and np.isnan(b)), (name, x.size, min_blocks, a, b)
    # the level choice matters: the correlated series reads a coarser level than white noise
    assert uncertainty.series_error(np.repeat([0.0, 1.0], 50)).n_blocks < 50
