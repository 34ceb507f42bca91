"""The rate exponent at phi_J: the ratio of exponents a grid pins without a collapse.

At phi = phi_J every two-branch form reduces to a power law of the rate (its
scaling variable ``X = rate / |dphi|^b`` is infinite there)::

    D/rate, xi ~ rate^(-nu/lambda)        p, sigma ~ rate^(kappa/mu)

and the same power law holds near phi_J wherever ``rate >> |dphi|^b`` (the
plastic branch, where both branches meet).  So the log-log slope of an
observable against the rate, measured at each packing fraction and
interpolated to phi_J, tests the ratio of the exponents directly, with no
master curve and no choice of polynomial degree.  A collapse fit pins nu and
lambda separately only where the data reach both branches' crossovers; on a
grid that is mostly plastic flow they come out strongly correlated while
their ratio is what the data hold (compare ``CollapseResult.derived``).

How much the slope changes with phi close to phi_J shows how far the data
are from that limit: with lambda ~ 4 the crossover rate ``|dphi|^lambda``
is ~1e-10 at ``|dphi| = 0.003``, so a sharp crossover would give the same
slope at every phi within a few thousandths of phi_J over rates 1e-5 ...
1e-3; a slope that keeps changing there means a broad crossover (or
corrections to scaling), and then only the interpolation to phi_J itself
measures the exponent ratio.  The slope changes quickly with phi there, so
phi_J's own error (``phi_J_err``) matters and is propagated.
"""

import math

import numpy as np
import pandas as pd

from .compare import PHI_J_LITERATURE
from .errors import CollapseInputError
from .result import _clean

__all__ = ["RateExponents", "rate_exponents"]


def _power_law_fit(log_rate, log_value, sigma):
    """Weighted least squares of log value on log rate: slope, its error, chi2_red.

    ``sigma`` is the one-sigma error of log value (NaN where unknown: then
    every point is weighted alike and the error comes from the scatter).  The
    slope's error is scaled by sqrt(chi2_red) where that exceeds 1, so that
    scatter beyond the stated errors widens it.
    """
    n = len(log_rate)
    weighted = np.all(np.isfinite(sigma)) and np.all(sigma > 0)
    w = 1.0 / sigma ** 2 if weighted else np.ones(n)
    A = np.column_stack([log_rate, np.ones(n)])
    cov = np.linalg.inv(A.T @ (A * w[:, None]))
    coef = cov @ (A.T @ (w * log_value))
    resid = log_value - A @ coef
    dof = n - 2
    chi2_red = float(np.sum(w * resid ** 2) / dof) if dof > 0 else float("nan")
    if weighted:
        scale = max(1.0, chi2_red) if dof > 0 else 1.0
    else:
        scale = chi2_red if dof > 0 else float("nan")
    return float(coef[0]), float(math.sqrt(cov[0, 0] * scale)), chi2_red


class RateExponents:
    """Outcome of :func:`rate_exponents`.

    Attributes
    ----------
    per_phi : pandas.DataFrame
        One row per packing fraction: ``phi``, ``n_rates``, ``rate_min``,
        ``rate_max``, ``slope`` (d ln value / d ln rate), ``slope_err`` (one
        sigma), ``chi2_red`` of the power law.
    slope, slope_err : float
        The slope interpolated linearly in phi to ``phi_J``, and its error
        (the two neighbours' errors and, where given, phi_J's own).
    phi_J, phi_J_err : float
        Where the slope was evaluated, and the error of that point used.
    neighbours : tuple of float
        The packing fractions it was interpolated between (one value when
        ``phi_J`` is on the grid).
    expected : float or None
        A reference slope to compare with (e.g. the paper's -nu/lambda).
    value_col : str
        The observable.
    settings : dict
        The rate window and the number of rows left out (NaN values).
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)

    @property
    def deviation(self):
        """(slope - expected) / slope_err, or None without a reference."""
        if self.expected is None or not self.slope_err > 0:
            return None
        return (self.slope - self.expected) / self.slope_err

    def to_dict(self):
        """JSON-ready summary (NaN -> None)."""
        return {"value_col": self.value_col, "phi_J": self.phi_J, "phi_J_err": self.phi_J_err,
                "slope": _clean(self.slope), "slope_err": _clean(self.slope_err),
                "neighbours": [float(p) for p in self.neighbours],
                "expected": None if self.expected is None else float(self.expected),
                "deviation": None if self.deviation is None else _clean(self.deviation),
                "settings": dict(self.settings),
                "per_phi": [{k: (_clean(v) if isinstance(v, float) else v) for k, v in row.items()}
                            for row in self.per_phi.to_dict("records")]}

    def report(self):
        """A few lines: the slope at phi_J, the reference, and the slope at every phi."""
        lines = [f"{self.value_col}: d ln / d ln rate at phi_J = {self.phi_J:g}: "
                 f"{self.slope:.4f} +- {self.slope_err:.4f}"
                 f" (between phi {', '.join(f'{p:g}' for p in self.neighbours)})"]
        if self.expected is not None:
            lines.append(f"  expected {self.expected:.4f}: {self.deviation:+.1f} errors")
        for row in self.per_phi.itertuples():
            lines.append(f"  phi {row.phi:g}: {row.slope:.4f} +- {row.slope_err:.4f} "
                         f"({row.n_rates} rates {row.rate_min:.3g}-{row.rate_max:.3g}, "
                         f"chi2_red {row.chi2_red:.2g})")
        return "\n".join(lines)

    def __repr__(self):
        return (f"<RateExponents {self.value_col}: {self.slope:.4f} +- {self.slope_err:.4f} "
                f"at phi_J {self.phi_J:g}>")

    def plot(self, ax=None):
        """The slope against phi with its error bars, phi_J and the reference marked."""
        import matplotlib.pyplot as plt
        if ax is None:
            _, ax = plt.subplots(figsize=(4.5, 3.4))
        t = self.per_phi
        ax.errorbar(t.phi, t.slope, yerr=t.slope_err, fmt="o", ms=4, capsize=2, label="per phi")
        ax.errorbar([self.phi_J], [self.slope], yerr=[self.slope_err], fmt="s", ms=6, capsize=3,
                    color="C3", label=f"at phi_J = {self.phi_J:g}")
        if self.expected is not None:
            ax.axhline(self.expected, color="0.4", ls="--", lw=1, label="expected")
        ax.axvline(self.phi_J, color="0.7", lw=0.8)
        ax.set_xlabel("phi")
        ax.set_ylabel(f"d ln {self.value_col} / d ln rate")
        ax.legend(fontsize=7)
        return ax


def rate_exponents(table, value_col, *, error_col=None, phi_col="phi", rate_col="rate",
                   phi_J=PHI_J_LITERATURE, phi_J_err=0.0, rate_min=None, rate_max=None,
                   expected=None):
    """Log-log slope of an observable against the rate at each phi, and at phi_J.

    Parameters
    ----------
    table : pandas.DataFrame or str
        Rows of (phi, rate, value[, error]); a path is read as CSV.
    value_col : str
        The observable (must be > 0: D/rate, xi, p, sigma).
    error_col : str, optional
        Its one-sigma error, same units; without it every rate of a phi is
        weighted alike and the error comes from the scatter about the power law.
    phi_col, rate_col : str
        Column names of the packing fraction and the shear rate (1/time).
    phi_J : float
        Where to evaluate the slope (default: the literature value the paper holds).
    phi_J_err : float
        Its error, propagated through the slope's change with phi (0: held).
    rate_min, rate_max : float, optional
        Rate window (inclusive), e.g. ``rate_max=1e-2`` to leave out the
        transient high rates.
    expected : float, optional
        A reference slope to report the deviation from (``-nu/lambda`` for
        D/rate and xi, ``kappa/mu`` for p and sigma).

    Returns
    -------
    RateExponents

    Raises
    ------
    CollapseInputError
        Missing columns, a non-positive value, fewer than 3 rates at the
        packing fractions next to phi_J, or phi_J outside the grid.
    """
    if isinstance(table, str):
        table = pd.read_csv(table)
    for col in (phi_col, rate_col, value_col) + ((error_col,) if error_col else ()):
        if col not in table.columns:
            raise CollapseInputError(f"table has no column {col!r} (columns: {', '.join(map(str, table.columns))})")
    t = table[[phi_col, rate_col, value_col] + ([error_col] if error_col else [])].astype(float)
    n_rows = len(t)
    t = t[np.isfinite(t[value_col]) & np.isfinite(t[rate_col])]
    n_nan = n_rows - len(t)
    if rate_min is not None:
        t = t[t[rate_col] >= rate_min]
    if rate_max is not None:
        t = t[t[rate_col] <= rate_max]
    if (t[value_col] <= 0).any() or (t[rate_col] <= 0).any():
        bad = t[(t[value_col] <= 0) | (t[rate_col] <= 0)].iloc[0]
        raise CollapseInputError(f"{value_col} and {rate_col} must be > 0 for a power law; "
                                 f"got {bad[value_col]:g} at phi {bad[phi_col]:g}, rate {bad[rate_col]:g}")
    rows = []
    for phi, g in t.groupby(phi_col):
        if g[rate_col].nunique() < 3:
            continue
        sigma = (g[error_col] / g[value_col]).to_numpy() if error_col else np.full(len(g), np.nan)
        slope, err, chi2_red = _power_law_fit(np.log(g[rate_col].to_numpy()), np.log(g[value_col].to_numpy()),
                                              sigma)
        rows.append({"phi": float(phi), "n_rates": int(g[rate_col].nunique()),
                     "rate_min": float(g[rate_col].min()), "rate_max": float(g[rate_col].max()),
                     "slope": slope, "slope_err": err, "chi2_red": chi2_red})
    per_phi = pd.DataFrame(rows, columns=["phi", "n_rates", "rate_min", "rate_max", "slope", "slope_err",
                                          "chi2_red"])
    if per_phi.empty:
        raise CollapseInputError(f"no packing fraction has 3 or more rates of {value_col} in the window")
    phis = per_phi.phi.to_numpy()
    below, above = phis[phis <= phi_J], phis[phis >= phi_J]
    if below.size == 0 or above.size == 0:
        raise CollapseInputError(f"phi_J = {phi_J:g} is outside the packing fractions with 3 or more rates "
                                 f"({phis.min():g}-{phis.max():g})")
    lo, hi = per_phi[per_phi.phi == below.max()].iloc[0], per_phi[per_phi.phi == above.min()].iloc[0]
    if lo.phi == hi.phi:
        slope, var, dslope, neighbours = lo.slope, lo.slope_err ** 2, 0.0, (lo.phi,)
        # phi_J on the grid: its own error still moves the slope by the local gradient
        others = per_phi[per_phi.phi != lo.phi]
        if phi_J_err > 0 and not others.empty:
            near = others.iloc[(others.phi - lo.phi).abs().argmin()]
            dslope = (near.slope - lo.slope) / (near.phi - lo.phi)
    else:
        w = (phi_J - lo.phi) / (hi.phi - lo.phi)
        slope = (1 - w) * lo.slope + w * hi.slope
        var = (1 - w) ** 2 * lo.slope_err ** 2 + w ** 2 * hi.slope_err ** 2
        dslope, neighbours = (hi.slope - lo.slope) / (hi.phi - lo.phi), (lo.phi, hi.phi)
    var += (dslope * phi_J_err) ** 2
    return RateExponents(per_phi=per_phi, slope=float(slope), slope_err=float(math.sqrt(var)),
                         phi_J=float(phi_J), phi_J_err=float(phi_J_err), neighbours=tuple(float(p) for p in neighbours),
                         expected=None if expected is None else float(expected), value_col=value_col,
                         settings={"rate_min": rate_min, "rate_max": rate_max, "error_col": error_col,
                                   "n_rows_nan": int(n_nan)})
