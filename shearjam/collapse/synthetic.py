"""Synthetic flow-curve tables with a known two-branch scaling collapse.

Used by the tests, the calibration study and the docs: the truth (phi_J and
the exponents) is known exactly, so a fit can be judged against it.

The scaling functions are smooth crossovers between two power laws in
X = rate / |dphi|^b,

    F_pm(X) = A (X/X0)^s_pm (1 + X/X0)^(z - s_pm),

so that F_pm ~ X^s_pm for X << X0 and both branches meet, F_pm ~ A (X/X0)^z,
for X >> X0 (plastic flow).  The large-X slope z is fixed by the demand that
the plastic-flow law does not depend on |dphi|: z = a/b with a, b the
exponents of Y = y |dphi|^-a (diffusion, length: a = -nu, b = lambda;
pressure, stress: a = kappa, b = mu).
"""

import numpy as np
import pandas as pd

from .errors import CollapseInputError

#: observable -> (true exponents, small-X slopes (below, above) of F_pm)
_DEFAULTS = {
    "diffusion": ({"nu": 1.0, "lambda": 4.0}, (0.0, -0.5)),
    "length": ({"nu": 1.0, "lambda": 4.0}, (0.0, -0.4)),
    "pressure": ({"kappa": 1.1, "mu": 3.5}, (1.0, 0.0)),
    "stress": ({"kappa": 1.2, "mu": 3.3}, (1.0, 0.0)),
}

#: packing fractions below and above phi_J ~ 0.8433 (11 curves, like a small sweep)
DEFAULT_PHIS = (0.80, 0.81, 0.82, 0.83, 0.835, 0.85, 0.855, 0.86, 0.87, 0.88, 0.90)


def _split_exponents(observable, exponents):
    if observable in ("diffusion", "length"):
        return -exponents["nu"], exponents["lambda"]
    return exponents["kappa"], exponents["mu"]


def scaling_function(X, branch, *, z, slopes, crossover=100.0, amplitude=1.0):
    """The two-branch master curve F_pm(X) used by :func:`synthetic_table`.

    Parameters
    ----------
    X : array_like
        Scaling variable ``rate / |dphi|^b`` (> 0).
    branch : array_like of bool
        True above jamming (dphi > 0).
    z : float
        Common large-X slope (plastic flow).
    slopes : (float, float)
        Small-X slopes below and above jamming.
    crossover : float
        X0, where the crossover happens.
    amplitude : float
        A, the large-X amplitude.
    """
    X = np.asarray(X, dtype=float)
    s = np.where(np.asarray(branch, dtype=bool), slopes[1], slopes[0])
    t = X / crossover
    return amplitude * t ** s * (1.0 + t) ** (z - s)


def synthetic_table(observable="diffusion", *, phi_J=0.8433, exponents=None,
                    phis=DEFAULT_PHIS, n_points=130, rate_range=(1e-7, 1e-2),
                    noise=0.03, slopes=None, crossover=100.0, amplitude=1.0,
                    ragged=True, correction=None, seed=None, noise_seed=None):
    """A table of a scaling observable on a (ragged) phi x rate grid.

    Parameters
    ----------
    observable : {'diffusion', 'length', 'pressure', 'stress'}
        Which form: y = D/rate or xi (``Y = |dphi|^nu y``, ``X = rate/|dphi|^lambda``),
        or p, sigma (``Y = y / |dphi|^kappa``, ``X = rate / |dphi|^mu``).
    phi_J : float
        True jamming packing fraction.
    exponents : dict, optional
        True exponents, {'nu', 'lambda'} or {'kappa', 'mu'}; paper values by default.
    phis : sequence of float
        Packing fractions, one curve each.
    n_points : int
        Total number of rows, shared as evenly as possible among the curves.
    rate_range : (float, float)
        Shear rates (units 1/t0) are drawn log-uniformly in this range when
        ``ragged`` (different rates for each phi), else log-spaced.
    noise : float
        Relative (multiplicative, log-normal) noise: log y gets N(0, noise^2).
    slopes : (float, float), optional
        Small-X slopes of the scaling function below / above jamming.
    crossover, amplitude : float
        X0 and A of :func:`scaling_function`.
    ragged : bool
        Draw different rates for each curve.
    correction : (float, float), optional
        (c, omega): multiply y by a correction to scaling ``(1 + c |dphi|^omega)``,
        which the scaling form does not describe (tests of misspecification).
    seed : int or numpy.random.Generator, optional
        Makes the table reproducible.
    noise_seed : int, optional
        A separate seed for the noise only: the same grid (from ``seed``) with
        a new noise draw, as a calibration study needs.

    Returns
    -------
    pandas.DataFrame
        Columns ``phi``, ``rate``, ``value``, ``value_err`` (= noise * value,
        the one-sigma error a measurement would report) and ``value_true``.
        The truth is in ``df.attrs['truth']``.

    Examples
    --------
    >>> df = synthetic_table("pressure", n_points=60, seed=1)
    >>> sorted(df.attrs["truth"])
    ['kappa', 'mu', 'phi_J']
    """
    if observable not in _DEFAULTS:
        raise CollapseInputError(f"unknown observable {observable!r}; choose one of {sorted(_DEFAULTS)}")
    true_exp, default_slopes = _DEFAULTS[observable]
    exponents = dict(true_exp if exponents is None else exponents)
    slopes = default_slopes if slopes is None else tuple(slopes)
    a, b = _split_exponents(observable, exponents)
    rng = np.random.default_rng(seed)
    phis = np.asarray(phis, dtype=float)
    counts = np.full(len(phis), n_points // len(phis))
    counts[: n_points % len(phis)] += 1
    lo, hi = np.log10(rate_range[0]), np.log10(rate_range[1])
    rows_phi, rows_rate = [], []
    for phi, count in zip(phis, counts):
        if ragged:
            log_rates = np.sort(rng.uniform(lo, hi, size=count))
        else:
            log_rates = np.linspace(lo, hi, count)
        rows_phi.append(np.full(count, phi))
        rows_rate.append(10.0 ** log_rates)
    phi = np.concatenate(rows_phi)
    rate = np.concatenate(rows_rate)
    dphi = phi - phi_J
    X = rate / np.abs(dphi) ** b
    Y = scaling_function(X, dphi > 0, z=a / b, slopes=slopes,
                         crossover=crossover, amplitude=amplitude)
    y_true = Y * np.abs(dphi) ** a
    if correction is not None:
        y_true = y_true * (1.0 + correction[0] * np.abs(dphi) ** correction[1])
    noise_rng = rng if noise_seed is None else np.random.default_rng(noise_seed)
    value = y_true * np.exp(noise * noise_rng.standard_normal(len(phi)))
    df = pd.DataFrame({"phi": phi, "rate": rate, "value": value,
                       "value_err": noise * value, "value_true": y_true})
    df.attrs["truth"] = {"phi_J": phi_J, **exponents}
    return df
