"""Relations between per-scene observables: the paper's D/rate ~ xi, fitted with errors in both.

The diffusivity and the correlation length of each scene both carry
statistical errors, so D/rate against xi is a fit with errors in both
variables: orthogonal distance regression of a straight line (the
effective-variance form, exact for a line; :func:`fit_line_both_errors`) in
log-log coordinates, each point weighted by its relative errors
``dln(D/rate) = err_D / D`` and ``dln xi = err_xi / xi``.
"""

import numpy as np
from scipy.optimize import least_squares

from ..errors import InputError

#: a zero error bar (a scene whose error is unknown) must not take all the weight
_ERROR_FLOOR = 1e-3


def fit_line_both_errors(x, y, sx, sy, intercept0, slope0=1.0, fix_slope=False):
    """Straight line through points with errors in both coordinates.

    Orthogonal distance regression for a straight line: minimising
    ``sum[(y - a - b(x + dx))^2 / sy^2 + dx^2 / sx^2]`` over the line and the
    shifts ``dx`` is, with the shifts minimised out exactly, least squares of
    the residuals ``(y - a - b x) / sqrt(sy^2 + b^2 sx^2)`` (the effective
    variance), which is what is solved here.

    Parameters
    ----------
    x, y, sx, sy : array_like
        Coordinates and their one-sigma errors (sx, sy > 0).
    intercept0, slope0 : float
        Starting values.
    fix_slope : bool
        Hold the slope at ``slope0`` and fit only the intercept.

    Returns
    -------
    tuple
        ``(intercept, slope, covariance, chi2)``: covariance is the 2x2
        (Gauss-Newton) parameter covariance, zero in the row and column of a
        fixed slope, not scaled by chi2; ``chi2`` is the minimum sum of squares.
    """
    x, y, sx, sy = (np.asarray(v, float) for v in (x, y, sx, sy))

    def residuals(p):
        a, b = (p[0], slope0) if fix_slope else p
        return (y - a - b * x) / np.sqrt(sy ** 2 + b ** 2 * sx ** 2)

    start = [intercept0] if fix_slope else [intercept0, slope0]
    sol = least_squares(residuals, start, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    jac = sol.jac
    cov_free = np.linalg.pinv(jac.T @ jac)
    cov = np.zeros((2, 2))
    if fix_slope:
        cov[0, 0] = cov_free[0, 0]
        a, b = float(sol.x[0]), float(slope0)
    else:
        cov[:] = cov_free
        a, b = (float(v) for v in sol.x)
    return a, b, cov, float(np.sum(sol.fun ** 2))


def fit_diffusion_vs_xi(table, rate_max=None):
    """Fit the paper's central relation D/rate ~ xi (in units of d0).

    Two orthogonal-distance fits in log-log coordinates (errors in both
    variables, the relative errors of each point; a floor of 1e-3 keeps a
    zero error bar from taking all the weight):

    * the power law ``D/rate = A xi^s`` (``slope`` = s, expected 1);
    * the linear relation ``D/rate = c xi`` with s fixed at 1 (``c`` = D/(rate xi)).

    Parameters
    ----------
    table : pandas.DataFrame
        One row per scene (or per phi, rate after averaging seeds) with
        ``D_over_rate``, ``xi`` (d0) and, optionally, ``D_over_rate_err``,
        ``xi_err`` and ``rate`` (1/t0).
    rate_max : float, optional
        Use only rows with ``rate <= rate_max`` (the quasi-static branch).

    Returns
    -------
    dict
        ``slope``, ``slope_err``, ``log_prefactor`` (ln A), ``c``, ``c_err``,
        ``n_points``, ``chi2_red`` (of the power law).  Errors are the
        parameter covariance of the weighted fit, scaled by sqrt(chi2_red)
        when chi2_red > 1 (scatter beyond the error bars).

    Raises
    ------
    InputError
        With fewer than 3 points with D/rate > 0 and xi > 0.
    """
    t = table.dropna(subset=["D_over_rate", "xi"])
    if rate_max is not None:
        t = t[t.rate <= rate_max]
    t = t[(t.D_over_rate > 0) & (t.xi > 0)]
    if len(t) < 3:
        raise InputError(f"need at least 3 points with D/rate > 0 and xi > 0, got {len(t)}")
    x = np.log(t.xi.to_numpy(float))
    y = np.log(t.D_over_rate.to_numpy(float))
    ex = (t.xi_err / t.xi).to_numpy(float) if "xi_err" in t else np.zeros_like(x)
    ey = (t.D_over_rate_err / t.D_over_rate).to_numpy(float) if "D_over_rate_err" in t \
        else np.zeros_like(y)
    ex = np.hypot(np.nan_to_num(ex, nan=0.0), _ERROR_FLOOR)
    ey = np.hypot(np.nan_to_num(ey, nan=0.0), _ERROR_FLOOR)
    start = float(np.mean(y - x))
    lna, slope, cov, chi2 = fit_line_both_errors(x, y, ex, ey, start)
    dof = max(1, len(x) - 2)
    chi2_red = float(chi2 / dof)
    slope_err = float(np.sqrt(cov[1, 1] * max(1.0, chi2_red)))
    lnc, _, cov_c, chi2_c = fit_line_both_errors(x, y, ex, ey, start, fix_slope=True)
    chi2_c = chi2_c / max(1, len(x) - 1)
    lnc_err = float(np.sqrt(cov_c[0, 0] * max(1.0, chi2_c)))
    power_beta = (lna, slope)
    return {"slope": float(power_beta[1]), "slope_err": slope_err,
            "log_prefactor": float(power_beta[0]), "c": float(np.exp(lnc)),
            "c_err": float(np.exp(lnc) * lnc_err), "n_points": int(len(x)), "chi2_red": chi2_red}
