"""Relations between per-scene observables: the paper's D/rate ~ xi, fitted with errors in both.

The diffusivity and the correlation length of each scene both carry
statistical errors, so D/rate against xi is a fit with errors in both
variables: orthogonal distance regression (:mod:`scipy.odr`, ODRPACK) in
log-log coordinates, each point weighted by its relative errors
``dln(D/rate) = err_D / D`` and ``dln xi = err_xi / xi``.
"""

import warnings

import numpy as np

from ..errors import InputError

#: a zero error bar (a scene whose error is unknown) must not take all the weight
_ERROR_FLOOR = 1e-3


def _odr():
    # scipy 1.17 deprecates scipy.odr (its successor is the odrpack package); the
    # ODRPACK code it wraps is unchanged, so the warning carries no information here
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        from scipy import odr
    return odr


def _linear(beta, x):
    return beta[0] + beta[1] * x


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
    odr = _odr()
    data = odr.RealData(x, y, sx=ex, sy=ey)
    model = odr.Model(_linear)
    start = [float(np.mean(y - x)), 1.0]
    power = odr.ODR(data, model, beta0=start).run()
    dof = max(1, len(x) - 2)
    chi2_red = float(power.sum_square / dof)
    slope_err = float(np.sqrt(power.cov_beta[1, 1] * max(1.0, chi2_red)))
    linear = odr.ODR(data, model, beta0=start, ifixb=[1, 0]).run()
    chi2_c = float(linear.sum_square / max(1, len(x) - 1))
    lnc = float(linear.beta[0])
    lnc_err = float(np.sqrt(linear.cov_beta[0, 0] * max(1.0, chi2_c)))
    return {"slope": float(power.beta[1]), "slope_err": slope_err,
            "log_prefactor": float(power.beta[0]), "c": float(np.exp(lnc)),
            "c_err": float(np.exp(lnc) * lnc_err), "n_points": int(len(x)), "chi2_red": chi2_red}
