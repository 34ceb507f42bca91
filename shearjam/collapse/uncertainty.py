"""Errors of a collapse fit: curvature covariance, propagation, parametric bootstrap.

Everything here works on an optimisation that is already done (the
``problem`` and ``fit`` of :mod:`.fit`) and returns numbers for
:class:`~shearjam.collapse.result.CollapseResult`; it imports neither of
those modules, so :mod:`.fit` -> :mod:`.uncertainty` and :mod:`.fit` ->
:mod:`.result` are the only directions.

- Curvature: cov = (J^T J)^-1 of the residual vector of the profiled
  (variable-projection) problem, as lmfit's ``least_squares`` returns it,
  times ``error_scale``: max(1, chi2/dof) when the table had errors (an
  excess chi2 inflates the errors, a deficit never shrinks them), chi2/dof
  when it had none (the error floor is arbitrary).
- Propagation: derived exponents and ``expr`` parameters get
  sqrt(g^T cov g) with g a central-difference gradient.
- Parametric bootstrap: the fitted master curves plus Gaussian noise with
  the scaled errors, each table refitted locally from the optimum.
"""

import dataclasses
import math

import numpy as np
import pandas as pd

from .errors import CollapseInputError
from .forms import internal_name, public_name


def error_scale(redchi, errors_given):
    """Factor applied to (J^T J)^-1: max(1, redchi) with table errors, redchi without.

    Parameters
    ----------
    redchi : float
        chi2 / dof at the optimum (dimensionless).
    errors_given : bool
        Whether every observable's table had an error column.
    """
    return max(1.0, redchi) if errors_given else redchi


def scaled_covariance(covar, scale):
    """The curvature covariance times ``scale``, or None when lmfit could not invert J^T J."""
    return None if covar is None else np.asarray(covar) * scale


def curvature_errors(free, covar):
    """Standard errors, covariance and correlation tables of the free parameters.

    Parameters
    ----------
    free : list of str
        Public names of the free parameters, in the covariance's order.
    covar : ndarray or None
        Scaled covariance (parameter units squared).

    Returns
    -------
    stderr : dict
        name -> one-sigma error (empty when ``covar`` is None).
    covariance, correlations : pandas.DataFrame
        Indexed by ``free`` (all NaN when ``covar`` is None).
    """
    stderr = {}
    if covar is not None:
        diag = np.sqrt(np.clip(np.diag(covar), 0, None))
        stderr.update(dict(zip(free, diag)))
    if covar is not None and free:
        d = np.sqrt(np.diag(covar))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = covar / np.outer(d, d)
        correlations = pd.DataFrame(corr, index=free, columns=free)
        covariance = pd.DataFrame(covar, index=free, columns=free)
    else:
        correlations = covariance = pd.DataFrame(index=free, columns=free, dtype=float)
    return stderr, covariance, correlations


def propagate(problem, fit, func):
    """Values and errors of func(values) -> dict, by linear propagation with the covariance.

    Parameters
    ----------
    problem : the fit's problem (parameters are set through ``values_at``
        and restored to the optimum before returning).
    fit : the optimisation (``values``, ``covar``).
    func : callable
        dict of public parameter values -> dict of named quantities.

    Returns
    -------
    dict
        name -> (value, one-sigma error); the error is NaN when the
        covariance is unknown and 0 when no parameter is free.
    """
    theta = np.array([fit.values[public_name(n)] for n in problem.free])
    base = func(problem.values_at(theta))
    if fit.covar is None or not problem.free:
        problem.values_at(theta)
        return {k: (v, float("nan") if problem.free else 0.0) for k, v in base.items()}
    grads = {k: np.zeros(len(theta)) for k in base}
    for i in range(len(theta)):
        h = 1e-6 * max(1.0, abs(theta[i]))
        tp, tm = theta.copy(), theta.copy()
        tp[i] += h
        tm[i] -= h
        fp, fm = func(problem.values_at(tp)), func(problem.values_at(tm))
        for k in base:
            grads[k][i] = (fp[k] - fm[k]) / (2 * h)
    problem.values_at(theta)
    return {k: (base[k], float(np.sqrt(max(grads[k] @ fit.covar @ grads[k], 0.0)))) for k in base}


def derived_function(problem):
    """values -> every form's derived exponents (suffixed ``' [key]'`` in joint fits)."""
    def func(values):
        out = {}
        joint = len(problem.components) > 1
        for comp in problem.components:
            for name, val in comp.form.derived(comp.local(values)).items():
                out[f"{name} [{comp.key}]" if joint else name] = val
        return out
    return func


def parameter_errors(problem, fit):
    """Curvature errors of every parameter and the derived exponents.

    Returns
    -------
    stderr : dict
        Public name -> one-sigma error: from the covariance for free
        parameters, by propagation for ``expr`` parameters, 0 for fixed ones
        (NaN for free ones when the covariance is unknown).
    covariance, correlations : pandas.DataFrame
    derived : dict
        name -> (value, one-sigma error).
    """
    free = [public_name(n) for n in problem.free]
    stderr, covariance, correlations = curvature_errors(free, fit.covar)
    exprs = [public_name(n) for n, p in problem.params.items() if p.expr]
    if exprs:
        prop = propagate(problem, fit, lambda v: {k: v[k] for k in exprs})
        stderr.update({k: e for k, (_, e) in prop.items()})
    for name in fit.values:
        stderr.setdefault(name, float("nan") if name in free else 0.0)
    derived = propagate(problem, fit, derived_function(problem))
    return stderr, covariance, correlations, derived


def bootstrap(problem, fit, n, rng):
    """Parametric bootstrap: refit n synthetic tables drawn around the optimum.

    Parameters
    ----------
    problem, fit :
        The optimisation; the refits use ``problem.with_components``.
    n : int
        Number of synthetic tables.
    rng : numpy.random.Generator
        Source of the noise (the fit's seeded generator).

    Returns
    -------
    pandas.DataFrame
        One row of public parameter values per refit that succeeded.
    """
    noise = math.sqrt(fit.error_scale)
    models = []
    for comp, frozen in zip(problem.components, fit.frozen):
        mfit, branch, inc = comp.solve(fit.values, frozen)
        u, v, sigma, _, _ = comp.select(fit.values)
        v_model = v.copy()  # outside the selection the data stand in for the model
        v_model[inc] = v[inc] - mfit.residuals * sigma[inc]
        models.append((v_model, sigma, inc))
    rows = []
    start = problem.params.copy()
    for name, (lo, hi) in fit.extras.get("admissible", {}).items():
        start[internal_name(name)].set(min=lo, max=hi)
    for _ in range(int(n)):
        comps = []
        for comp, (v_model, sigma, inc) in zip(problem.components, models):
            v_new = v_model + noise * sigma * rng.standard_normal(len(v_model))
            obs = comp.data.obs.copy()
            obs[inc] = comp.form.observed(comp.local(fit.values), comp.data, v_new)[inc]
            comps.append(dataclasses.replace(comp, data=comp.data.with_obs(obs), auto_degree=False))
        sub = problem.with_components(comps, start.copy())
        try:
            out, _ = sub.refine(sub.params)
        except (CollapseInputError, ValueError, np.linalg.LinAlgError):
            continue
        rows.append(sub.values(out.params))
    return pd.DataFrame(rows)


def bootstrap_errors(samples):
    """Standard deviation (ddof 1) of each parameter over the bootstrap refits, None if < 2."""
    if samples is None or len(samples) < 2:
        return None
    return {k: float(samples[k].std(ddof=1)) for k in samples.columns}


#: a free parameter whose one-sigma error exceeds this fraction of its bound interval is
#: not pinned by the data: its +-2 sigma interval spans the whole range the bounds allow
UNPINNED_FRACTION = 0.25


def unidentifiable(problem, fit, stderr):
    """Free parameters that the data cannot pin.

    A parameter is unidentifiable when the curvature covariance could not be
    computed (J^T J singular: some combination of parameters leaves chi2
    unchanged), when its error is not finite, or when its one-sigma error
    exceeds ``UNPINNED_FRACTION`` of its bound interval (then the bounds,
    not the data, decide where it ends).

    Parameters
    ----------
    problem, fit :
        The optimisation.
    stderr : dict
        Public name -> one-sigma error (:func:`parameter_errors`).

    Returns
    -------
    list of str
        Public names, in the order of the free parameters.
    """
    out = []
    for name in problem.free:
        public = public_name(name)
        par = problem.params[name]
        err = stderr.get(public, float("nan"))
        width = par.max - par.min
        if (fit.covar is None or not math.isfinite(err)
                or (math.isfinite(width) and err > UNPINNED_FRACTION * width)):
            out.append(public)
    return out
