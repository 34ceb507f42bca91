"""Fitting scaling collapses: global search, lmfit refinement, errors, bootstrap.

The optimiser works on the smooth objective of :mod:`.quality` (chi2 of
per-branch master polynomials whose coefficients are solved linearly for
every trial of the scaling parameters).

1. Global search over the bounded free parameters (scipy's differential
   evolution, seeded; or a seeded multi-start) on chi2 / dof, where the
   windows and branch assignment follow the trial phi_J.  chi2 / dof rather
   than chi2, because a trial phi_J that pushes points out of the |dphi|
   window would otherwise be rewarded for having fewer points.  A trial
   phi_J that leaves a branch with too few curves or points is infeasible,
   not an error: it costs 1e12 (1 + distance to the nearest phi_J where the
   collapse is defined, in units of the bound width), which leads the search
   back.  The error stays for tables where no admissible phi_J works.  On a
   table of more than ``search_rows`` rows the search sees an even subset of
   each curve (it only has to find the basin); every later step uses every
   row.
2. Local refinement with lmfit (method 'least_squares', scipy's bounded
   trust-region solver, on the residual vector; MINPACK's 'leastsq' maps
   bounds through a sine and was seen to stall at the mid-point of a bound
   interval), with the set of points and their branches frozen, so that the
   objective is smooth; repeated until the frozen set agrees with the
   refined phi_J.  phi_J is bounded here to the interval around the global
   optimum where the collapse is defined, so the result never sits in the
   penalised region; an optimum at that interval's edge is reported
   ``at_bound``.
3. Errors (in :mod:`.uncertainty`): the curvature covariance
   cov = (J^T J)^-1 of the residual vector of the profiled
   (variable-projection) problem, scaled by max(1, chi2/dof) when the
   table had errors (by chi2/dof without them); linear propagation to the
   derived exponents; an optional parametric bootstrap (fitted master
   curves + Gaussian noise with the scaled errors, refitted from the
   optimum).
"""

import dataclasses
import itertools
import math
import re
from dataclasses import dataclass, field

import lmfit
import numpy as np
import pandas as pd
from scipy import optimize
from scipy.stats import qmc
from threadpoolctl import threadpool_limits

from . import uncertainty
from .data import prepare_data
from .errors import CollapseInputError
from .forms import BranchFreeForm, TwoBranchForm, get_form, internal_name, public_name
from .quality import fit_master
from .result import CollapseResult

#: the |dphi| below which two-branch points are dropped by default (singular there)
DEFAULT_DPHI_MIN = 1e-3
#: correction-to-scaling exponent omega: (initial, lower, upper); small omega mimics an
#: exponent change (|dphi|^omega ~ 1 + omega ln|dphi|), hence the lower bound
OMEGA_DEFAULT = (1.0, 0.3, 3.0)
#: degree='auto': global search at SEARCH_DEGREE, then the BIC picks a degree <= MAX_DEGREE
SEARCH_DEGREE = 8
MAX_DEGREE = 10
#: the global search sees at most about this many rows per observable (an even subset of each
#: curve, see CollapseData.spread_subset); smaller tables are searched whole
SEARCH_ROWS = 2000
_PENALTY = 1e12


@dataclass
class _Component:
    """One observable inside a (possibly joint) fit."""

    key: str
    form: object
    data: object
    pmap: dict            # local public name -> global public name
    degree: int
    meet: bool
    dphi_min: float
    dphi_max: float
    min_curves: int = 2
    auto_degree: bool = False
    correction: int = None  # degree of the correction polynomial Q, None: no correction

    def local(self, values):
        return {name: values[g] for name, g in self.pmap.items()}

    def master(self, values, u, v, sigma, branch, inc, degree=None):
        """The linear inner solve on the included points (with the correction term if any)."""
        corr = None
        if self.correction is not None:
            p = self.local(values)
            corr = np.abs(self.data.phi[inc] - p[self.form.center]) ** p["omega"]
        return fit_master(u[inc], v[inc], sigma[inc], branch[inc],
                          self.degree if degree is None else degree, self.meet,
                          corr=corr, corr_degree=self.correction or 0)

    def select(self, values):
        """Dynamic selection: (u, v, sigma, branch, included) at these parameter values."""
        p = self.local(values)
        u, v, sigma, branch = self.form.coordinates(p, self.data)
        dphi = np.abs(self.data.phi - p[self.form.center])
        inc = np.isfinite(u) & np.isfinite(v)
        if self.dphi_min is not None:
            inc &= dphi >= self.dphi_min
        if self.dphi_max is not None:
            inc &= dphi <= self.dphi_max
        return u, v, sigma, branch, inc

    def problem_with(self, branch, inc):
        """Why the selection cannot be fitted (a message), or None."""
        need = self.degree + 2
        labels = range(self.form.n_branches)
        for b in labels:
            sel = inc & (branch == b)
            n_curves = self.data.count_curves(sel)
            side = ("below" if b == 0 else "above") if self.form.n_branches == 2 else "in"
            if n_curves < self.min_curves or sel.sum() < need:
                return (f"{self.key}: {int(sel.sum())} point(s) on {n_curves} curve(s) {side} "
                        f"the critical point; need >= {need} points on >= {self.min_curves} curves")
        return None

    def solve(self, values, frozen=None):
        """Master fit; returns (MasterFit, branch, included) (frozen selection if given)."""
        u, v, sigma, branch, inc = self.select(values)
        if frozen is not None:
            branch, inc = frozen
            inc = inc & np.isfinite(u) & np.isfinite(v)
        return self.master(values, u, v, sigma, branch, inc), branch, inc


class _Problem:
    """Parameters + components; the objective functions of the optimiser."""

    def __init__(self, components, params):
        self.components = components
        self.params = params
        self.free = [n for n, p in params.items() if p.vary and not p.expr]
        self.has_expr = any(p.expr for p in params.values())
        self._admissible = {}   # (name, degrees) -> admissible intervals of a critical point

    def values(self, params=None):
        params = self.params if params is None else params
        return {public_name(k): v for k, v in params.valuesdict().items()}

    def values_at(self, theta):
        for name, x in zip(self.free, theta):
            self.params[name].value = float(x)
        if self.has_expr:
            self.params.update_constraints()
        return self.values()

    def cost(self, theta):
        """chi2/dof with the selection following the trial (for the global search)."""
        values = self.values_at(theta)
        chi2, n, n_coef = 0.0, 0, 0
        for comp in self.components:
            u, v, sigma, branch, inc = comp.select(values)
            if comp.problem_with(branch, inc):
                return self.infeasible_cost(values)
            fit = comp.master(values, u, v, sigma, branch, inc)
            chi2 += fit.chi2
            n += int(inc.sum())
            n_coef += fit.n_coef
        dof = n - n_coef - len(self.free)
        return chi2 / dof if dof > 0 else _PENALTY

    def center_names(self):
        """Internal names of the free critical-point parameters (phi_J, rho_c) with finite bounds.

        Only these decide which points and branches a trial keeps, so only
        they can leave or re-enter the region where the collapse is defined.
        """
        names = []
        for comp in self.components:
            name = internal_name(comp.pmap[comp.form.center])
            par = self.params[name]
            if (name in self.free and name not in names
                    and math.isfinite(par.min) and math.isfinite(par.max)):
                names.append(name)
        return names

    def admissible_intervals(self, name, values):
        """Closed intervals of the critical point ``name`` where every collapse using it is defined.

        The other parameters are held at ``values``.  The selection (|dphi|
        window, branch by the sign of dphi) changes only at phi_i,
        phi_i +- dphi_min and phi_i +- dphi_max, so testing those points, a
        point just either side of each and the mid-points between them finds
        every interval (to 1e-9 of the bound width).
        """
        par = self.params[name]
        lo, hi = float(par.min), float(par.max)
        comps = [c for c in self.components if internal_name(c.pmap[c.form.center]) == name]
        edges = []
        for comp in comps:
            phis = np.unique(comp.data.phi)
            edges.append(phis)
            for d in (comp.dphi_min, comp.dphi_max):
                if d is not None:
                    edges += [phis - d, phis + d]
        edges = np.unique(np.concatenate(edges))
        edges = edges[(edges > lo) & (edges < hi)]
        eps = 1e-9 * (hi - lo)
        knots = np.concatenate([[lo, hi], edges, edges - eps, edges + eps])
        knots = np.unique(np.clip(knots, lo, hi))
        knots = np.unique(np.concatenate([knots, 0.5 * (knots[1:] + knots[:-1])]))
        public = public_name(name)
        ok = []
        for x in knots:
            trial = dict(values, **{public: float(x)})
            ok.append(all(c.problem_with(*c.select(trial)[3:]) is None for c in comps))
        intervals, start = [], None
        for i, good in enumerate(ok + [False]):
            if good and start is None:
                start = i
            elif not good and start is not None:
                intervals.append((float(knots[start]), float(knots[i - 1])))
                start = None
        return intervals

    def _cached_intervals(self, name, values):
        key = (name, tuple(c.degree for c in self.components))
        if key not in self._admissible:
            self._admissible[key] = self.admissible_intervals(name, values)
        return self._admissible[key]

    def infeasible_cost(self, values):
        """Objective of a trial where some collapse is undefined: _PENALTY (1 + distance).

        distance: how far (in units of their bound widths, summed) the
        critical-point parameters are from the nearest value at which the
        collapse is defined, so that the global search is led back; the
        admissible intervals are computed once per master-curve degree.
        """
        distance = 0.0
        for name in self.center_names():
            par = self.params[name]
            x = values[public_name(name)]
            intervals = self._cached_intervals(name, values)
            gaps = [max(a - x, x - b, 0.0) for a, b in intervals]
            distance += (min(gaps) if gaps else 1.0) / (par.max - par.min)
        return _PENALTY * (1.0 + distance)

    def move_into_admissible(self, search):
        """Check the start; move a free critical point that leaves a branch unfittable.

        With a global search the start need not be fittable: a free, bounded
        phi_J is moved to the middle of the nearest interval where the
        collapse is defined.  Raises CollapseInputError when there is none
        (e.g. one branch only for every admissible phi_J), or when the
        failing collapse has a fixed critical point or ``search='local'``.
        """
        values = self.values()
        movable = self.center_names() if search != "local" else []
        for comp in self.components:
            _, _, _, branch, inc = comp.select(values)
            msg = comp.problem_with(branch, inc)
            if not msg:
                continue
            name = internal_name(comp.pmap[comp.form.center])
            if name not in movable:
                raise CollapseInputError(msg)
            intervals = self.admissible_intervals(name, values)
            par = self.params[name]
            if not intervals:
                raise CollapseInputError(
                    f"{msg} at {public_name(name)} = {par.value:.6g}, and at every "
                    f"{public_name(name)} in its bounds [{par.min:.6g}, {par.max:.6g}]")
            x = values[public_name(name)]
            a, b = min(intervals, key=lambda ab: max(ab[0] - x, x - ab[1], 0.0))
            par.value = 0.5 * (a + b)
            if self.has_expr:
                self.params.update_constraints()
            values = self.values()
        self.selection(values)

    def refinement_params(self, values):
        """Parameters for the local refinement, each free critical point bounded to its admissible interval.

        The refinement freezes the selection, so on its own it could step to
        a phi_J where a branch keeps too few curves; bounding phi_J to the
        interval (containing the global optimum) where the collapse stays
        defined keeps every refined point fittable.  Returns (params,
        {public name: (min, max)} of the intervals narrower than the bounds).
        """
        self.selection(values)      # a clear error if the global optimum itself is undefined
        params = self.params.copy()
        narrowed = {}
        for name in self.center_names():
            x = values[public_name(name)]
            for a, b in self.admissible_intervals(name, values):
                if a <= x <= b:
                    if (a, b) != (params[name].min, params[name].max):
                        params[name].set(min=a, max=b)
                        narrowed[public_name(name)] = (a, b)
                    break
        return params, narrowed

    def with_components(self, components, params):
        """A problem of the same kind on other data (the search subset, the bootstrap's refits)."""
        return type(self)(components, params)

    def residual(self, params, frozen):
        values = self.values(params)
        return np.concatenate([c.solve(values, f)[0].residuals
                               for c, f in zip(self.components, frozen)])

    def selection(self, values):
        out = []
        for comp in self.components:
            _, _, _, branch, inc = comp.select(values)
            msg = comp.problem_with(branch, inc)
            if msg:
                raise CollapseInputError(msg)
            out.append((branch, inc))
        return out

    def refine(self, params, max_rounds=6):
        """lmfit refinement with a frozen selection, repeated until it is self-consistent."""
        frozen = self.selection(self.values(params))
        for _ in range(max_rounds):
            out = lmfit.minimize(self.residual, params, args=(frozen,), method="least_squares",
                                 scale_covar=False, nan_policy="raise")
            new = self.selection(self.values(out.params))
            if all(np.array_equal(a[0][a[1]], b[0][b[1]]) and np.array_equal(a[1], b[1])
                   for a, b in zip(frozen, new)):
                return out, frozen
            frozen, params = new, out.params
        return out, frozen


def _default_center(phis):
    u = np.unique(phis)
    if len(u) < 4:
        raise CollapseInputError(
            f"need at least 4 distinct phi values (2 curves per branch), got {len(u)}")
    k = len(u) // 2
    return 0.5 * (u[k - 1] + u[k]), float(u[1]), float(u[-2])


def _build_params(components, params, fix, share):
    """lmfit.Parameters with internal names, from form defaults and the user's settings."""
    out = lmfit.Parameters()
    all_phis = np.concatenate([c.data.phi for c in components])
    for comp in components:
        for name, gname in comp.pmap.items():
            iname = internal_name(gname)
            if iname in out:
                continue
            init, lo, hi = comp.form.defaults.get(name, OMEGA_DEFAULT if name == "omega" else None)
            if name == comp.form.center:
                c_init, c_lo, c_hi = _default_center(all_phis)
                init = c_init if init is None else init
                lo = c_lo if lo is None else lo
                hi = c_hi if hi is None else hi
            out.add(iname, value=init, min=lo, max=hi)
    known = sorted(public_name(n) for n in out)
    user = {}
    if isinstance(params, lmfit.Parameters):
        user = {public_name(n): {"value": p.value, "min": p.min, "max": p.max,
                                 "vary": p.vary, "expr": p.expr} for n, p in params.items()}
    elif params:
        user = dict(params)
    for name, spec in user.items():
        if internal_name(name) not in out:
            raise CollapseInputError(f"unknown parameter {name!r}; parameters are {known}")
        par = out[internal_name(name)]
        if isinstance(spec, dict):
            unknown = set(spec) - {"value", "min", "max", "vary", "expr"}
            if unknown:
                raise CollapseInputError(f"parameter {name!r}: unknown setting(s) {sorted(unknown)}")
            expr = spec.get("expr")
            if expr:  # the public name "lambda" is a Python keyword; lmfit sees "lam"
                expr = re.sub(r"\blambda(?=_|\b)", "lam", expr)
            par.set(value=spec.get("value"), min=spec.get("min", par.min),
                    max=spec.get("max", par.max), vary=spec.get("vary"), expr=expr)
        else:
            try:
                par.set(value=float(spec))
            except (TypeError, ValueError):
                raise CollapseInputError(
                    f"parameter {name!r}: give a number or a dict of value/min/max/vary/expr, "
                    f"not {spec!r}") from None
    for name, value in (fix or {}).items():
        if internal_name(name) not in out:
            raise CollapseInputError(f"cannot fix unknown parameter {name!r}; parameters are {known}")
        out[internal_name(name)].set(value=float(value), vary=False)
    for name, par in out.items():
        if par.vary and not par.expr and not (par.min <= par.value <= par.max):
            raise CollapseInputError(
                f"initial {public_name(name)} = {par.value} is outside its bounds [{par.min}, {par.max}]")
    return out


def _make_component(key, table, observable, *, form="two-branch", phi_col="phi", rate_col="rate",
                    value_col="value", error_col=None, rate_min=None, rate_max=None,
                    dphi_window="auto", degree="auto", meet=False, error_floor=0.05, share=None,
                    correction=None, duplicates="refuse"):
    sform = get_form(observable, form)
    if correction is not None:
        if not isinstance(sform, (TwoBranchForm, BranchFreeForm)):
            raise CollapseInputError("correction needs a two-branch or branch-free rheology form")
        if int(correction) < 0:
            raise CollapseInputError(f"correction must be a degree >= 0, got {correction!r}")
        correction = int(correction)
    data = prepare_data(table, sform, phi_col=phi_col, rate_col=rate_col, value_col=value_col,
                        error_col=error_col, rate_min=rate_min, rate_max=rate_max,
                        error_floor=error_floor, duplicates=duplicates)
    if isinstance(dphi_window, str) and dphi_window == "auto":
        dphi_window = (DEFAULT_DPHI_MIN if isinstance(sform, TwoBranchForm) else None, None)
    elif dphi_window is None:
        dphi_window = (None, None)
    dmin, dmax = dphi_window
    if dmin is not None and dmax is not None and dmin >= dmax:
        raise CollapseInputError(f"empty |dphi| window [{dmin}, {dmax}]")
    auto_degree = isinstance(degree, str) and degree == "auto"
    if auto_degree:
        degree = 1
    elif int(degree) < 1:
        raise CollapseInputError(f"degree must be 'auto' or >= 1, got {degree!r}")
    if meet and sform.n_branches != 2:
        raise CollapseInputError("meet=True needs a two-branch form")
    names = sform.param_names + (("omega",) if correction is not None else ())
    pmap = {name: (name if share is None or name in share else f"{name}_{key}") for name in names}
    return _Component(key, sform, data, pmap, int(degree), bool(meet), dmin, dmax,
                      auto_degree=auto_degree, correction=correction)


def _largest_degree(comp, values):
    _, _, _, branch, inc = comp.select(values)
    return min(int((inc & (branch == b)).sum()) for b in range(comp.form.n_branches)) - 3


def _global_search(problem, search, rng, n_starts, maxiter):
    """Best free-parameter vector from the global stage (or the initial guess)."""
    x0 = np.array([problem.params[n].value for n in problem.free])
    if search == "local" or not problem.free:
        return x0
    bounds = [(problem.params[n].min, problem.params[n].max) for n in problem.free]
    for n, (lo, hi) in zip(problem.free, bounds):
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise CollapseInputError(
                f"global search needs finite bounds for {public_name(n)}; give min/max or search='local'")
    seed = int(rng.integers(2 ** 31))
    if search == "de":
        res = optimize.differential_evolution(
            problem.cost, bounds, seed=seed, x0=x0, popsize=12, maxiter=maxiter, tol=1e-8,
            mutation=(0.5, 1.0), recombination=0.7, polish=False, init="sobol")
        best = res.x if res.fun < problem.cost(x0) else x0
        return _fittable(problem, best)
    if search == "multistart":
        sampler = qmc.Sobol(len(bounds), seed=seed)
        lo, hi = np.array(bounds).T
        starts = np.vstack([x0, lo + (hi - lo) * sampler.random(n_starts)])
        best, best_cost = x0, problem.cost(x0)
        for start in starts:
            r = optimize.minimize(problem.cost, start, method="Nelder-Mead",
                                  bounds=bounds, options={"xatol": 1e-6, "fatol": 1e-9})
            if r.fun < best_cost:
                best, best_cost = r.x, r.fun
        return _fittable(problem, best)
    raise CollapseInputError(f"unknown search {search!r}; choose 'de', 'multistart' or 'local'")


def _fittable(problem, theta):
    """theta, after checking that the global search did not end in the penalised region."""
    theta = np.asarray(theta, dtype=float)
    if problem.cost(theta) >= _PENALTY:
        values = problem.values_at(theta)
        problem.selection(values)   # raises the reason when a branch is unfittable
        raise CollapseInputError("the global search found no parameters with positive degrees "
                                 "of freedom; give more points or a lower degree")
    return theta


@dataclass
class _Fit:
    """Everything the result object needs from one optimisation."""

    problem: _Problem
    minimizer: object
    frozen: list
    values: dict
    covar: np.ndarray
    error_scale: float
    chi2: float
    dof: int
    extras: dict = field(default_factory=dict)


def _choose_degree(comp, values, max_degree=MAX_DEGREE):
    """Smallest-BIC master-polynomial degree at these parameters (chi2 + n_coef ln n)."""
    u, v, sigma, branch, inc = comp.select(values)
    counts = [int((inc & (branch == b)).sum()) for b in range(comp.form.n_branches)]
    top = min(max_degree, min(counts) - 3)
    best, best_bic = 1, np.inf
    for degree in range(1, top + 1):
        fit = comp.master(values, u, v, sigma, branch, inc, degree=degree)
        bic = fit.chi2 + fit.n_coef * np.log(inc.sum())
        if bic < best_bic:
            best, best_bic = degree, bic
    return best


def _optimise(problem, search, rng, n_starts=20, maxiter=200, search_rows=SEARCH_ROWS):
    init = problem.values()
    # the global stage only has to find the basin: on a large table it sees an even subset of
    # each curve, so its cost does not grow with the table; the refinement uses every row
    scout = problem.with_components(
        [dataclasses.replace(c, data=c.data.spread_subset(search_rows)) for c in problem.components],
        problem.params)
    auto = [c for c in scout.components if c.auto_degree]
    for comp in auto:  # a generous degree for the global stage, chosen again at its optimum
        comp.degree = min(SEARCH_DEGREE, max(1, _largest_degree(comp, scout.values())))
    best = _global_search(scout, search, rng, n_starts, maxiter)
    values = problem.values_at(best)
    auto = [c for c in problem.components if c.auto_degree]
    for comp in auto:
        comp.degree = _choose_degree(comp, values)
    start, admissible = problem.refinement_params(values)
    out, frozen = problem.refine(start)
    values = problem.values(out.params)
    for name in problem.free:
        problem.params[name].value = out.params[name].value
    if problem.has_expr:
        problem.params.update_constraints()
    chi2 = float(out.residual @ out.residual)
    n_coef = sum(c.solve(values, f)[0].n_coef for c, f in zip(problem.components, frozen))
    dof = len(out.residual) - n_coef - len(problem.free)
    redchi = chi2 / dof if dof > 0 else float("nan")
    scale = uncertainty.error_scale(redchi, all(c.data.errors_given for c in problem.components))
    covar = uncertainty.scaled_covariance(out.covar, scale)
    return _Fit(problem, out, frozen, values, covar, scale, chi2, dof,
                extras={"init": init, "admissible": admissible})


def _refuse_single_rate(problem):
    """Refuse free exponents of a component whose rows all have one rate.

    With one rate x0 the collapse coordinates of every point are
    u = ln x0 - b ln|dphi|, v = ln y - a ln|dphi|, and a master polynomial
    of degree K in u is a polynomial of degree K in ln|dphi| for every
    (a, b): chi2 does not depend on the exponents at all (likewise for the
    branch-free and finite-size forms, where a single x only rescales the
    axes).  The optimiser would return whatever point it stopped at.
    """
    for comp in problem.components:
        rates = np.unique(comp.data.log_x)
        if len(rates) > 1:
            continue
        free = [name for name, g in comp.pmap.items()
                if name != comp.form.center and internal_name(g) in problem.free]
        if free:
            fixes = " ".join(f"{comp.pmap[n]}=VALUE" for n in free)
            raise CollapseInputError(
                f"{comp.key}: all {len(comp.data)} rows used have one rate ({math.exp(rates[0]):g}), "
                f"which cannot pin {', '.join(free)} (every value collapses the curves equally "
                f"well); give several rates per phi, or fix them (fix=, CLI --fix {fixes})")


def _run(components, **kw):
    # The fit makes thousands of small dense solves (rows x <= 22 columns); a threaded BLAS
    # gains nothing on them and, on a loaded machine, loses a factor 5 to 100 to its threads
    # waiting for each other (measured: see docs/collapse.md, Speed).  One BLAS thread inside
    # the fit, restored afterwards.
    with threadpool_limits(limits=1, user_api="blas"):
        return _run_fit(components, **kw)


def _run_fit(components, *, params, fix, share, search, seed, bootstrap, n_starts, maxiter,
             search_rows, settings):
    # seed None is seed 0: the same table gives the same numbers in every run
    rng = np.random.default_rng(0 if seed is None else seed)
    lm_params = _build_params(components, params, fix, share)
    problem = _Problem(components, lm_params)
    _refuse_single_rate(problem)
    problem.move_into_admissible(search)  # clear message when no start can be fitted
    fit = _optimise(problem, search, rng, n_starts=n_starts, maxiter=maxiter,
                    search_rows=search_rows)
    samples = uncertainty.bootstrap(problem, fit, bootstrap, rng) if bootstrap else None
    problem.values_at([fit.values[public_name(n)] for n in problem.free])
    return CollapseResult._from_fit(problem, fit, samples, settings,
                                    uncertainty.parameter_errors(problem, fit))


def fit_collapse(table, observable, *, phi_col="phi", rate_col="rate", value_col="value",
                 error_col=None, params=None, fix=None, rate_max=None, rate_min=None,
                 dphi_window="auto", form="two-branch", degree="auto", meet=False,
                 correction=None, search="de", bootstrap=0, seed=0, error_floor=0.05,
                 n_starts=20, maxiter=200, duplicates="refuse", search_rows=SEARCH_ROWS):
    """Fit a scaling collapse to a table and return phi_J and the exponents with errors.

    Parameters
    ----------
    table : pandas.DataFrame or path
        One row per (phi, rate) point, ragged grids allowed.
    observable : str or ScalingForm
        ``'diffusion'`` (value = D/rate; params phi_J, nu, lambda),
        ``'length'`` (xi; phi_J, nu, lambda), ``'pressure'``, ``'stress'``
        (phi_J, kappa, mu), ``'two-branch'`` (phi_J, a, b: ``Y = y|dphi|^-a``,
        ``X = rate|dphi|^-b``), ``'finite-size'`` (rho_c, nu, zeta; phi_col = rho,
        rate_col = L), or a :class:`~shearjam.collapse.forms.ScalingForm`.
    phi_col, rate_col, value_col, error_col : str
        Column names.  ``error_col`` is the one-sigma error of the value;
        without it every point gets the relative error ``error_floor`` and
        the errors are scaled by the reduced chi2.
    params : dict or lmfit.Parameters, optional
        Initial values and settings: ``{'nu': 1.1}`` or
        ``{'lambda': {'value': 4, 'min': 2, 'max': 6, 'vary': True, 'expr': None}}``.
        Default bounds: phi_J between the second-lowest and second-highest
        phi of the table; exponents in broad physical ranges (see
        ``shearjam.collapse.forms.FORMS``).
    fix : dict, optional
        Parameters held fixed, e.g. ``{'nu': 1.0, 'lambda': 4.0}``.
    rate_min, rate_max : float, optional
        Rate window, inclusive (the paper leaves out rate = 0.1 / t0).
    dphi_window : (float or None, float or None) or 'auto'
        Keep points with ``min <= |phi - phi_J| <= max``, following phi_J.
        'auto': (1e-3, None) for two-branch forms, where points at phi_J are
        singular (X -> infinity); no window for the other forms.
    form : {'two-branch', 'branch-free'}
        Fit the two-branch form or its exactly equivalent branch-free form
        y = rate^(a/b) H(dphi / rate^(1/b)) (same parameters).
    degree : int or 'auto'
        Degree of the master polynomial per branch (of ln Y in ln X).  'auto':
        the global search uses degree 8, then the degree <= 10 with the
        smallest BIC (chi2 + n_coef ln n) at its optimum is used for the
        refinement and the errors.
    meet : bool
        Demand that the two master curves meet at the large-X end of their
        common range (plastic flow).
    correction : int, optional
        Add a correction to scaling, ``ln Y = ln F_pm(X) + |dphi|^omega Q_pm(ln X)``,
        with Q a polynomial of this degree per branch (0: a constant per
        branch) and a new parameter ``omega`` (default 1 in [0.3, 3]).
    search : {'de', 'multistart', 'local'}
        Global stage: differential evolution, multi-start Nelder-Mead, or
        none (refine from the initial values only).
    bootstrap : int
        Number of parametric-bootstrap refits (0: none).
    seed : int
        Seeds the global search and the bootstrap: same seed, same result
        (None also means 0), so repeated runs agree bit for bit; refit with
        other seeds to see that the global search does not depend on it.
    error_floor : float
        Relative error used when ``error_col`` is None.
    n_starts, maxiter : int
        Multi-start points; differential-evolution generations.
    duplicates : {'refuse', 'drop'}
        Rows that repeat another row exactly are refused (each row counts as
        an independent point), or dropped with 'drop'; rows with the same
        (phi, rate) and different values or errors are always refused.
    search_rows : int or None
        The global search sees at most about this many rows of the table
        (an even subset of each curve's rates); the refinement, the errors
        and the bootstrap use every row.  None: search on every row.  Tables
        up to this size are searched whole, so their results do not depend
        on it.

    Returns
    -------
    CollapseResult

    Raises
    ------
    CollapseInputError
        Bad table (missing columns, NaN, non-positive values on a log scale,
        one branch only or too few points per branch for a fixed phi_J or for
        every phi_J in its bounds) or bad settings.  A trial phi_J of the
        search that leaves a branch short is infeasible, not an error; the
        result's phi_J always leaves both branches fittable (an optimum at
        the edge of that range is listed in ``at_bound``).

    Examples
    --------
    >>> from shearjam.collapse import fit_collapse, synthetic_table
    >>> df = synthetic_table("pressure", n_points=120, noise=0.02, seed=3)
    >>> res = fit_collapse(df, "pressure", error_col="value_err", seed=0)
    >>> abs(res.values["phi_J"] - 0.8433) < 3e-3
    True
    """
    comp = _make_component(observable if isinstance(observable, str) else "observable", table,
                           observable, form=form, phi_col=phi_col, rate_col=rate_col,
                           value_col=value_col, error_col=error_col, rate_min=rate_min,
                           rate_max=rate_max, dphi_window=dphi_window, degree=degree, meet=meet,
                           error_floor=error_floor, correction=correction, duplicates=duplicates)
    settings = {"rate_min": rate_min, "rate_max": rate_max, "duplicates": duplicates,
                "dphi_window": [comp.dphi_min, comp.dphi_max], "form": form, "degree": degree,
                "meet": meet, "correction": correction, "search": search,
                "seed": 0 if seed is None else seed,
                "bootstrap": bootstrap,
                "columns": {"phi": phi_col, "rate": rate_col, "value": value_col, "error": error_col}}
    settings["search_rows"] = search_rows
    return _run([comp], params=params, fix=fix, share=None, search=search, seed=seed,
                bootstrap=bootstrap, n_starts=n_starts, maxiter=maxiter, search_rows=search_rows,
                settings=settings)


def fit_joint_collapse(observables, *, share=("phi_J",), params=None, fix=None, search="de",
                       bootstrap=0, seed=0, n_starts=20, maxiter=200, search_rows=SEARCH_ROWS,
                       **common):
    """Fit several observables at once, sharing phi_J (and optionally more).

    Parameters
    ----------
    observables : dict
        key -> dict of :func:`fit_collapse` arguments for that observable,
        which must include ``table`` and may include ``observable`` (default:
        the key), ``value_col``, ``error_col``, windows, ``degree``, ``meet``.
        Example: ``{'pressure': {'table': df, 'value_col': 'pressure',
        'error_col': 'pressure_err'}, 'diffusion': {...}}``.
    share : sequence of str
        Parameters common to all observables (``phi_J``; add ``nu`` and
        ``lambda`` to share them between diffusion and length).  Other
        parameters get the key as suffix: ``kappa_pressure``, ``mu_stress``.
    params, fix : dict, optional
        As in :func:`fit_collapse`, with the suffixed names.
    search, bootstrap, seed, n_starts, maxiter, search_rows :
        As in :func:`fit_collapse` (``search_rows`` per observable).
    common : dict
        Arguments applied to every observable unless it overrides them.

    Returns
    -------
    CollapseResult
        Derived exponents are named ``'kappa/mu [pressure]'`` etc.
    """
    if not observables:
        raise CollapseInputError("fit_joint_collapse needs at least one observable")
    components, settings = [], {"share": list(share), "observables": {}}
    allowed = {"table", "observable", "form", "phi_col", "rate_col", "value_col", "error_col",
               "rate_min", "rate_max", "dphi_window", "degree", "meet", "error_floor", "correction",
               "duplicates"}
    for key, spec in observables.items():
        spec = {**common, **spec}
        unknown = set(spec) - allowed
        if unknown:
            raise CollapseInputError(f"observable {key!r}: unknown argument(s) {sorted(unknown)}")
        if "table" not in spec:
            raise CollapseInputError(f"observable {key!r}: no 'table' given")
        kind = spec.pop("observable", key)
        table = spec.pop("table")
        components.append(_make_component(key, table, kind, share=tuple(share), **spec))
        settings["observables"][key] = {k: v for k, v in spec.items()}
    settings.update(search=search, seed=0 if seed is None else seed, bootstrap=bootstrap,
                    search_rows=search_rows)
    return _run(components, params=params, fix=fix, share=tuple(share), search=search, seed=seed,
                bootstrap=bootstrap, n_starts=n_starts, maxiter=maxiter, search_rows=search_rows,
                settings=settings)


def scan_windows(table, observable, *, rate_max=(None,), rate_min=(None,), dphi_min=("auto",),
                 dphi_max=(None,), **fit_kwargs):
    """Window-stability scan: refit over every combination of windows.

    Parameters
    ----------
    table, observable :
        As in :func:`fit_collapse`.
    rate_max, rate_min, dphi_min, dphi_max : sequence
        Values to try (``None``: no limit; ``'auto'`` for dphi_min: the
        default 1e-3 of two-branch forms).
    fit_kwargs :
        Passed to :func:`fit_collapse` (e.g. ``value_col``, ``error_col``, ``seed``).

    Returns
    -------
    pandas.DataFrame
        One row per window: the window, ``n_points``, ``redchi``, ``S``,
        each parameter and ``<name>_err``, and ``<name>_shift`` = (value -
        value in the first row) / error in the first row, which shows how
        far the estimate moves in units of its error as the window changes.
        Windows that cannot be fitted get a row with an ``error`` message.
    """
    rows = []
    for rmax, rmin, dmin, dmax in itertools.product(rate_max, rate_min, dphi_min, dphi_max):
        row = {"rate_min": rmin, "rate_max": rmax, "dphi_min": dmin, "dphi_max": dmax}
        if dmin == "auto":
            dmin = DEFAULT_DPHI_MIN if isinstance(get_form(observable, fit_kwargs.get("form")),
                                                   TwoBranchForm) else None
            row["dphi_min"] = dmin
        try:
            res = fit_collapse(table, observable, rate_max=rmax, rate_min=rmin,
                               dphi_window=(dmin, dmax), **fit_kwargs)
        except CollapseInputError as exc:
            row["error"] = str(exc)
            rows.append(row)
            continue
        row.update(n_points=res.n_points, redchi=res.quality["redchi"], S=res.quality["S"])
        for name in res.values:
            row[name] = res.values[name]
            row[f"{name}_err"] = res.stderr[name]
        rows.append(row)
    out = pd.DataFrame(rows)
    if len(out) and "n_points" in out and pd.notna(out["n_points"].iloc[0]):
        for name in [c[:-4] for c in out.columns if c.endswith("_err")]:
            base, err = out[name].iloc[0], out[f"{name}_err"].iloc[0]
            out[f"{name}_shift"] = (out[name] - base) / err if err and err > 0 else np.nan
    return out
