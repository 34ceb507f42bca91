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
                    s_fast[row] = K._velocity_grid(0, geom, offsets, c_fast, wrapped, inv, forces, eta,
                                                   lx, ly, xyd, fast[row])
                    s_exact[row] = K._velocity_grid_exact(0, geom, offsets, c_exact, wrapped, inv, forces,
                                                          eta, lx, ly, xyd, exact[row])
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


# ---------------------------------------------------------------- the xi record of C(x)
from shearjam.analysis import correlation  # noqa: E402


def _frozen_minimum(c, x, fit_bins=None):
    if fit_bins is None:
        fit_bins = correlation._fit_bins(c)
        if fit_bins is None:
            return float("nan")
    k, half_width, sel = fit_bins
    sel = sel[np.isfinite(c[sel])]
    if sel.size < 3:
        return float(x[k])
    h = x[1] - x[0]
    u = (x[sel] - x[k]) / h
    a2, a1, _ = np.polyfit(u, c[sel], 2)
    shift = -0.5 * a1 / a2 if a2 > 0 else 0.0
    return float(x[k] + np.clip(shift, -half_width - 0.5, half_width + 0.5) * h)


def _frozen_minima(curves, x, fit_bins):
    out = np.full(curves.shape[0], np.nan)
    if fit_bins is None:
        return out
    k, half_width, sel = fit_bins
    whole = np.all(np.isfinite(curves[:, sel]), axis=1)
    if sel.size < 3:
        out[whole] = float(x[k])
    elif whole.any():
        h = x[1] - x[0]
        u = (x[sel] - x[k]) / h
        lhs = np.vander(u, 3)
        scale = np.sqrt((lhs * lhs).sum(axis=0))
        coef = np.linalg.lstsq(lhs / scale, curves[whole][:, sel].T, rcond=u.size * np.finfo(float).eps)[0]
        a2, a1 = coef[0] / scale[0], coef[1] / scale[1]
        with np.errstate(invalid="ignore", divide="ignore"):
            shift = np.where(a2 > 0, -0.5 * a1 / np.where(a2 > 0, a2, 1.0), 0.0)
        out[whole] = x[k] + np.clip(shift, -half_width - 0.5, half_width + 0.5) * h
    for row in np.flatnonzero(~whole):
        out[row] = _frozen_minimum(curves[row], x, fit_bins)
    return out


def _frozen_xi_record(sums, counts, x):
    """VelocityCorrelation._record_scalars before (xi, its error and n_eff) from the pooled blocks."""
    total, nframes = sums.sum(0), counts.sum()
    c_full = correlation._normalised(total, nframes)
    xi_full = _frozen_minimum(c_full, x)
    n_b = sums.shape[0]
    if n_b < 4:
        return xi_full, float("nan"), float("nan")
    fit_bins = correlation._fit_bins(c_full)
    jk_c = correlation._normalised(total[None] - sums, nframes - np.asarray(counts, dtype=float))
    jk_xi = _frozen_minima(jk_c, x, fit_bins)
    if not (np.isfinite(xi_full) and np.all(np.isfinite(jk_xi))):
        return xi_full, float("nan"), float("nan")
    est = _frozen_series_error(n_b * xi_full - (n_b - 1) * jk_xi)
    return xi_full, est.err, est.n_eff


def _synthetic_blocks(rng, n_b, bins, xi_bins, holes):
    """Block sums (n_b, 3, bins) of a standing wave with its minimum near bin ``xi_bins``."""
    x = np.arange(bins) * 0.5
    curve = np.cos(np.pi * np.arange(bins) / (2 * xi_bins)) * np.exp(-np.arange(bins) / (3 * xi_bins))
    sn = rng.integers(50, 100, (n_b, bins)).astype(float)
    sv = sn * (curve[None] + rng.normal(0, 0.05, (n_b, bins)))
    if holes:                       # bins without a pair in some blocks (replicates stay finite)
        sn[rng.integers(0, n_b, 3), rng.integers(1, bins, 3)] = 0.0
        sv[sn == 0] = 0.0
    self_term = np.zeros((n_b, bins))
    self_term[:, 0] = rng.uniform(0.9, 1.1, n_b)
    return np.stack([sv, sn, self_term], axis=1), np.ones(n_b), x


def test_xi_record_is_the_record_before_bit_for_bit():
    rng = np.random.default_rng(8)
    acc = correlation.VelocityCorrelation(rate=0.1, discard_strain=0.0)
    checked = 0
    for n_b, bins, xi_bins, holes in [(50, 32, 2, False), (64, 32, 6, True), (5, 32, 3, False),
                                      (3, 32, 2, False), (40, 89, 20, True), (30, 12, 40, False)]:
        sums, counts, x = _synthetic_blocks(rng, n_b, bins, xi_bins, holes)
        acc._pooled = lambda s=sums, c=counts, x=x: (s, c, x)
        new = acc._record_scalars()
        old = _frozen_xi_record(sums, counts, x)
        for key, want in zip(("xi", "xi_err", "xi_n_eff"), old):
            got = new[key]
            assert got == want or (np.isnan(got) and np.isnan(want)), (n_b, bins, key, got, want)
        checked += np.isfinite(old[1])
    assert checked >= 3


def test_replicates_with_an_empty_fit_bin_take_the_one_curve_path():
    rng = np.random.default_rng(9)
    sums, counts, x = _synthetic_blocks(rng, 20, 32, 6, False)
    total, nframes = sums.sum(0), counts.sum()
    fit_bins = correlation._fit_bins(correlation._normalised(total, nframes))
    k, _, sel = fit_bins
    # one block holds all pairs of one fit bin: leaving it out leaves that bin empty
    sums[:, :2, sel[0]] = 0.0
    sums[7, :2, sel[0]] = (5.0, 10.0)
    total = sums.sum(0)
    left = nframes - counts
    jk = correlation._normalised(total[None] - sums, left)
    assert np.isnan(jk[7, sel[0]]) and np.isfinite(jk[:7, sel]).all()
    at = correlation._normalised_at(total, sums, left, sel)
    assert at.tobytes() == np.ascontiguousarray(jk[:, sel]).tobytes()
    new = correlation._minima(at, x, fit_bins, at_fit_bins=True)
    old = _frozen_minima(jk, x, fit_bins)
    assert new.tobytes() == old.tobytes() and np.isfinite(new[7])
    assert correlation._minima(jk, x, fit_bins).tobytes() == old.tobytes()


# ---------------------------------------------------------------- block rows in one compiled pass
def test_block_rows_are_np_add_at_bit_for_bit():
    from shearjam.analysis.blocks import BlockSums
    rng = np.random.default_rng(12)
    values = rng.normal(size=(300, 3, 32)) * rng.uniform(0.1, 1e3, (300, 1, 1))
    new, old = BlockSums((3, 32), max_blocks=64), BlockSums((3, 32), max_blocks=64)
    for lo, hi in ((0, 7), (7, 150), (150, 151), (151, 300)):     # across merges (block length 8)
        new.add_rows(lo, values[lo:hi], counts=1.0)
        r = lo                                                     # the np.add.at loop before
        while r < hi:
            old._fit(r)
            end = min(hi, old.max_blocks * old.block_length)
            b = np.arange(r, end) // old.block_length
            np.add.at(old.sums, b, values[r:end])
            np.add.at(old.counts, b, 1.0)
            r = end
    assert new.block_length == old.block_length == 8
    assert new.sums.tobytes() == old.sums.tobytes() and new.counts.tobytes() == old.counts.tobytes()


# ---------------------------------------------------------------- a real run of the four observables
from test_lean_records import _run_all_four, start_state  # noqa: E402,F401  (its fixture and scene)


def _frozen_add_rows(self, first, values, counts=1.0):
    values = np.asarray(values, dtype=float)
    r, total = 0, values.shape[0]
    while r < total:
        self._fit(first + r)
        end = min(total, self.max_blocks * self.block_length - first)
        b = (first + np.arange(r, end)) // self.block_length
        np.add.at(self.sums, b, values[r:end])
        np.add.at(self.counts, b, counts)
        r = end


def _frozen_consume_batch(self, batch, mask, g):
    lx, ly = batch.meta["box"]
    self._start((lx, ly, 0.0))
    rows = np.flatnonzero(mask)
    if rows[-1] - rows[0] + 1 == rows.size:
        rows = slice(rows[0], rows[-1] + 1)
    v, n = batch.grid[rows, 0], batch.grid[rows, 1]
    count = float(n[0].sum())
    sumsq = np.asarray(batch.sumsq)[rows]
    sv, sn = correlation.binned_pair_sums(v, n, sumsq, count)
    contributions = np.zeros((sv.shape[0], 3, sv.shape[-1]))
    contributions[:, 0], contributions[:, 1] = sv, sn
    contributions[:, 2, 0] = sumsq / count
    strains = np.asarray(g)[rows]
    self._blocks.add_rows(self._k, contributions, counts=1.0)
    if self._g[0] is None:
        self._g[0] = float(strains[0])
    self._g[1] = float(strains[-1])
    self._k += strains.size


def _frozen_record_options(self, box):
    """VelocityCorrelation.record_options before the in-loop pair sums: the grids, always."""
    nx, ny, _, _ = correlation._geometry(box, self.bin_width, self.strip_width)
    return {"grid": (nx, ny), "offsets": self._peek_offsets, "borrow": True,
            "batch": correlation._RECORD_BATCH}


def _frozen_record_scalars(self):
    sums, counts, x = self._pooled()
    xi, err, n_eff = _frozen_xi_record(sums, counts, x)
    return {"xi": xi, "xi_err": err, "xi_n_eff": n_eff}


def test_a_run_of_the_four_observables_reports_the_numbers_before_bit_for_bit(start_state, monkeypatch):
    from shearjam.analysis import blocks, mobile, stress
    new = _run_all_four(start_state, 2)
    with monkeypatch.context() as patch:
        for module in (stress, correlation, mobile):
            patch.setattr(module, "series_error", _frozen_series_error)
        patch.setattr(correlation, "_minimum", _frozen_minimum)
        patch.setattr(correlation, "_minima", _frozen_minima)
        patch.setattr(correlation.VelocityCorrelation, "_record_scalars", _frozen_record_scalars)
        patch.setattr(blocks.BlockSums, "add_rows", _frozen_add_rows)
        patch.setattr(correlation.VelocityCorrelation, "_consume_batch", _frozen_consume_batch)
        patch.setattr(correlation.VelocityCorrelation, "record_options", _frozen_record_options)
        old = _run_all_four(start_state, 2)
    assert_same_runs(new, old)


def assert_same_runs(new, old):
    """Two :func:`_run_all_four` outputs: every scalar, convergence row and C(x) column, bit for bit."""
    assert list(new) == list(old)
    for name in new:
        scalars, conv, _ = new[name]
        old_scalars, old_conv, _ = old[name]
        assert list(scalars) == list(old_scalars)
        for key in scalars:
            a, b = scalars[key], old_scalars[key]
            assert a == b or (np.isnan(a) and np.isnan(b)), (name, key, a, b)
        assert conv.shape == old_conv.shape and len(conv) >= 5, name
        for col in conv.columns:
            a, b = conv[col].to_numpy(), old_conv[col].to_numpy()
            assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), (name, col)
        assert np.isfinite(scalars[list(scalars)[1]]), name        # an error was computed
    table, old_table = new["corr"][2].table, old["corr"][2].table
    for col in table.columns:
        assert table[col].to_numpy().tobytes() == old_table[col].to_numpy().tobytes(), col
