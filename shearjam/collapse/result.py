"""The result of a collapse fit: parameters, errors, quality, master curves, plot, report."""

import math

import numpy as np
import pandas as pd

from .forms import internal_name, public_name
from .quality import houdayer_hartmann
from .uncertainty import bootstrap_errors, unidentifiable

_BRANCH_NAMES = {2: ("below", "above"), 1: ("all",)}


def _clean(x):
    """JSON-safe float (NaN/inf -> None)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


class CollapseResult:
    """Outcome of :func:`~shearjam.collapse.fit_collapse` or :func:`fit_joint_collapse`.

    Attributes
    ----------
    values, stderr : dict
        Public parameter name (``phi_J``, ``nu``, ``lambda``, ``kappa``, ``mu``,
        suffixed by the observable in joint fits) -> best value / one-sigma
        error from the curvature of the smooth objective (0 for fixed
        parameters).
    stderr_bootstrap : dict or None
        Standard deviation of the parametric-bootstrap estimates.
    vary : dict
        Which parameters were free.
    correlations : pandas.DataFrame
        Correlation matrix of the free parameters.
    covariance : pandas.DataFrame
        Covariance matrix of the free parameters (already scaled, see ``error_scale``).
    quality : dict
        ``chi2``, ``dof``, ``redchi`` of the smooth objective at the optimum,
        ``S`` (Houdayer-Hartmann, mean over all observables' points),
        ``error_scale`` (factor applied to the covariance).
    n_points : int
        Points used at the optimum (inside all windows).
    n_rows, n_duplicates_dropped : int
        Rows of the input table(s); exact copies left out (``duplicates='drop'``).
    derived : dict
        name -> (value, stderr): nu/lambda, 1-nu/lambda, kappa/mu, mu-kappa ...
    master_curves : pandas.DataFrame
        Columns observable, branch, X, Y (and u, v = collapse coordinates)
        on a grid over each branch's range.
    collapsed : pandas.DataFrame
        Every input row in collapse coordinates: observable, row, phi, rate,
        value, X, Y, Y_scaling (= Y with a fitted correction to scaling taken
        out; = Y without correction), Y_err (one-sigma, relative on log
        scales), branch, included.
    bootstrap : pandas.DataFrame or None
        One row per bootstrap refit.
    settings : dict
        The windows and options of the fit.
    at_bound : list of str
        Parameters that ended on a bound, or phi_J on the edge of the range
        where the collapse is defined.
    unidentifiable : list of str
        Free parameters the data cannot pin (see
        ``shearjam.collapse.uncertainty.unidentifiable``).
    warnings : list of str
        One sentence per reason not to trust the numbers: a parameter at a
        bound or unidentifiable, a table with a single rate, a refinement
        that did not converge.
    valid : bool
        True when there are no warnings.
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)

    # -- construction -------------------------------------------------------
    @classmethod
    def _from_fit(cls, problem, fit, samples, settings, errors):
        """Build the result of an optimisation; ``errors`` from :func:`.uncertainty.parameter_errors`."""
        params = problem.params
        values = dict(fit.values)
        stderr, covariance, correlations, derived = errors

        curves, collapsed, s_total, s_n, comp_quality = [], [], 0.0, 0, {}
        for comp, frozen in zip(problem.components, fit.frozen):
            p = comp.local(values)
            mfit, branch, inc = comp.solve(values, frozen)
            u, v, sigma, _, _ = comp.select(values)
            S, n_S = houdayer_hartmann(u[inc], v[inc], sigma[inc], branch[inc], comp.data.phi[inc])
            if n_S:
                s_total += S * n_S
                s_n += n_S
            comp_quality[comp.key] = {"chi2": mfit.chi2, "n_points": int(inc.sum()), "S": S}
            names = _BRANCH_NAMES[comp.form.n_branches]
            for b, curve in mfit.curves.items():
                grid = np.linspace(curve.lo, curve.hi, 200)
                vv = curve(grid)
                curves.append(pd.DataFrame({
                    "observable": comp.key, "branch": names[b], "u": grid, "v": vv,
                    "X": comp.form.plot_x(p, comp.data, grid),
                    "Y": np.exp(vv) if comp.form.log_y else vv}))
            v_scaling = v.copy()
            if mfit.corrections is not None:  # take the fitted correction out of the data
                corr = np.abs(comp.data.phi - p[comp.form.center]) ** p["omega"]
                for b, q in mfit.corrections.items():
                    sel = branch == b
                    v_scaling[sel] = v[sel] - corr[sel] * q(u[sel])
            to_y = np.exp if comp.form.log_y else (lambda a: a)
            collapsed.append(pd.DataFrame({
                "observable": comp.key, "row": comp.data.rows, "phi": comp.data.phi,
                "rate": np.exp(comp.data.log_x),
                "value": to_y(comp.data.obs),
                "X": comp.form.plot_x(p, comp.data, u),
                "Y": to_y(v), "Y_scaling": to_y(v_scaling),
                "Y_err": sigma, "branch": [names[b] for b in branch], "included": inc}))
        settings = {**settings, "degrees": {c.key: c.degree for c in problem.components},
                    # refinement bounds where narrower than the parameter bounds (see fit.py, step 2)
                    "admissible_range": {k: list(v) for k, v in fit.extras.get("admissible", {}).items()}}
        quality = {"chi2": fit.chi2, "dof": fit.dof,
                   "redchi": fit.chi2 / fit.dof if fit.dof > 0 else float("nan"),
                   "S": s_total / s_n if s_n else float("nan"),
                   "error_scale": fit.error_scale,
                   "objective": "chi2 of a degree-"
                                + "/".join(str(c.degree) for c in problem.components)
                                + " polynomial per branch, in collapse coordinates"}
        at_bound = [public_name(n) for n in problem.free
                    if np.isclose(values[public_name(n)], params[n].min, rtol=0, atol=1e-6 * (1 + abs(params[n].min)))
                    or np.isclose(values[public_name(n)], params[n].max, rtol=0, atol=1e-6 * (1 + abs(params[n].max)))]
        # the edge of the range where the collapse is defined (a branch keeps enough curves) is a bound too
        for name, (lo, hi) in fit.extras.get("admissible", {}).items():
            if name not in at_bound and np.any(np.isclose(values[name], (lo, hi), rtol=0,
                                                          atol=1e-6 * (1 + abs(values[name])))):
                at_bound.append(name)
        boot_err = bootstrap_errors(samples)
        init = fit.extras.get("init", {})
        unpinned = unidentifiable(problem, fit, stderr)
        warnings = _warnings(problem, fit, values, stderr, at_bound, unpinned)
        return cls(
            observables=[c.key for c in problem.components],
            forms={c.key: c.form.name for c in problem.components},
            labels={c.key: (c.form.x_label, c.form.y_label) for c in problem.components},
            values=values, stderr={k: float(v) for k, v in stderr.items()},
            stderr_bootstrap=boot_err, vary={public_name(n): bool(p.vary and not p.expr)
                                              for n, p in params.items()},
            bounds={public_name(n): (p.min, p.max) for n, p in params.items()},
            expressions={public_name(n): p.expr for n, p in params.items() if p.expr},
            correlations=correlations, covariance=covariance, quality=quality,
            component_quality=comp_quality, n_points=int(sum(q["n_points"] for q in comp_quality.values())),
            n_rows=int(sum(c.data.n_table_rows for c in problem.components)),
            n_duplicates_dropped=int(sum(c.data.n_duplicates_dropped for c in problem.components)),
            derived=derived, master_curves=pd.concat(curves, ignore_index=True),
            collapsed=pd.concat(collapsed, ignore_index=True), bootstrap=samples,
            n_bootstrap_failed=(settings.get("bootstrap", 0) - (0 if samples is None else len(samples))),
            settings=settings, at_bound=at_bound, unidentifiable=unpinned, warnings=warnings,
            valid=not warnings, success=bool(fit.minimizer.success),
            nfev=int(fit.minimizer.nfev), init_values=init)

    # -- output -------------------------------------------------------------
    def to_dict(self):
        """JSON-serialisable summary (``json.dumps(res.to_dict())`` works)."""
        params = {}
        for name, value in self.values.items():
            entry = {"value": _clean(value), "stderr": _clean(self.stderr.get(name)),
                     "vary": self.vary.get(name, False)}
            if self.stderr_bootstrap and name in self.stderr_bootstrap:
                entry["stderr_bootstrap"] = _clean(self.stderr_bootstrap[name])
            params[name] = entry
        corr = {a: {b: _clean(self.correlations.loc[a, b]) for b in self.correlations.columns}
                for a in self.correlations.index}
        return {
            "observables": list(self.observables), "forms": dict(self.forms),
            "params": params,
            "derived": {k: {"value": _clean(v), "stderr": _clean(e)} for k, (v, e) in self.derived.items()},
            "correlations": corr,
            "quality": {k: (_clean(v) if isinstance(v, (int, float)) else v) for k, v in self.quality.items()},
            "n_points": self.n_points, "n_rows": self.n_rows,
            "n_duplicates_dropped": self.n_duplicates_dropped,
            "valid": self.valid, "at_bound": list(self.at_bound),
            "unidentifiable": list(self.unidentifiable), "warnings": list(self.warnings),
            "success": self.success,
            "settings": _jsonable(self.settings),
        }

    @property
    def degrees(self):
        """Master-polynomial degree used for each observable."""
        return dict(self.settings.get("degrees", {}))

    def report(self, min_correl=0.1):
        """A fit report in the style of lmfit's ``fit_report``."""
        q = self.quality
        lines = [f"[[Collapse fit: {', '.join(self.forms.values())}]]",
                 f"    n_points           = {self.n_points} (of {self.n_rows} table rows; "
                 + (f"{self.n_duplicates_dropped} exact copies dropped, " if self.n_duplicates_dropped else "")
                 + "the rest outside the windows)",
                 f"    objective          = {q['objective']}",
                 f"    chi-square         = {q['chi2']:.6g}",
                 f"    degrees of freedom = {q['dof']}",
                 f"    reduced chi-square = {q['redchi']:.6g}",
                 f"    Houdayer-Hartmann S = {q['S']:.6g}",
                 f"    valid              = {self.valid}" + ("" if self.valid else " (see [[Warnings]])"),
                 f"    error scale        = {q['error_scale']:.4g} (covariance multiplied by max(1, redchi);"
                 " by redchi when the table had no errors)"]
        if len(self.observables) > 1:
            for key, cq in self.component_quality.items():
                lines.append(f"    [{key}] n_points = {cq['n_points']}, chi-square = {cq['chi2']:.6g}, S = {cq['S']:.4g}")
        lines.append("[[Variables]]")
        width = max(len(n) for n in self.values) + 1
        for name, value in self.values.items():
            err = self.stderr.get(name)
            if not self.vary.get(name) and name not in self.expressions:
                lines.append(f"    {name + ':':<{width}} {value:.6g} (fixed)")
                continue
            rel = f" ({abs(err / value) * 100:.2f}%)" if err and value else ""
            line = f"    {name + ':':<{width}} {value:.6g} +/- {err:.3g}{rel}"
            if self.stderr_bootstrap and name in self.stderr_bootstrap:
                line += f" [bootstrap +/- {self.stderr_bootstrap[name]:.3g}]"
            if name in self.expressions:
                line += f" == '{self.expressions[name]}'"
            else:
                line += f" (init = {self.init_values.get(name, value):.6g})"
            if name in self.at_bound:
                line += " AT BOUND"
            if name in self.unidentifiable:
                line += " UNIDENTIFIABLE"
            lines.append(line)
        if self.derived:
            lines.append("[[Derived exponents]]")
            width = max(len(n) for n in self.derived) + 1
            for name, (value, err) in self.derived.items():
                lines.append(f"    {name + ':':<{width}} {value:.6g} +/- {err:.3g}")
        pairs = []
        cols = list(self.correlations.columns)
        for i, a in enumerate(cols):
            for b in cols[i + 1:]:
                c = self.correlations.loc[a, b]
                if np.isfinite(c) and abs(c) >= min_correl:
                    pairs.append((abs(c), f"    C({a}, {b}) = {c:+.4f}"))
        if pairs:
            lines.append(f"[[Correlations]] (unreported correlations are < {min_correl:.3f})")
            lines.extend(p for _, p in sorted(pairs, reverse=True))
        if self.bootstrap is not None:
            lines.append(f"[[Bootstrap]] {len(self.bootstrap)} parametric refits"
                         + (f", {self.n_bootstrap_failed} failed" if self.n_bootstrap_failed else ""))
        if self.warnings:
            lines.append("[[Warnings]] the fit is NOT valid:")
            lines.extend(f"    - {w}" for w in self.warnings)
        return "\n".join(lines)

    def __repr__(self):
        vals = ", ".join(f"{k}={v:.5g}+/-{self.stderr.get(k, float('nan')):.2g}" for k, v in self.values.items())
        return f"<CollapseResult {'+'.join(self.observables)}: {vals}, redchi={self.quality['redchi']:.3g}>"

    def plot(self, ax=None, cmap="viridis", show_master=True):
        """The collapsed data, coloured by phi, with the master curves (as in the paper).

        Parameters
        ----------
        ax : matplotlib Axes or sequence of Axes, optional
            One axis per observable; a new figure when None.
        cmap : str
            Colour map over phi.
        show_master : bool
            Draw the fitted master curve of each branch (dashed).

        Returns
        -------
        matplotlib.axes.Axes or list of Axes
        """
        import matplotlib
        if ax is None:
            import matplotlib.pyplot as plt
            fig, axes = plt.subplots(1, len(self.observables), figsize=(5.2 * len(self.observables), 4.2),
                                     squeeze=False)
            axes = list(axes[0])
        else:
            axes = list(np.atleast_1d(ax))
        if len(axes) != len(self.observables):
            raise ValueError(f"need {len(self.observables)} axes, got {len(axes)}")
        colormap = matplotlib.colormaps[cmap]
        for axis, key in zip(axes, self.observables):
            d = self.collapsed[(self.collapsed.observable == key) & self.collapsed.included]
            phis = np.unique(d.phi)
            norm = matplotlib.colors.Normalize(phis.min(), phis.max())
            center = self.values.get("phi_J", self.values.get("rho_c"))
            for phi in phis:
                c = d[d.phi == phi].sort_values("X")
                above = phi > center if center is not None else True
                axis.plot(c.X, c.Y_scaling, "o-" if above else "s-", ms=4, lw=0.8,
                          color=colormap(norm(phi)), mfc=colormap(norm(phi)) if above else "none",
                          label=f"{phi:g}")
            if show_master:
                m = self.master_curves[self.master_curves.observable == key]
                for branch, g in m.groupby("branch"):
                    axis.plot(g.X, g.Y, "--", color="k", lw=1.2)
            xlabel, ylabel = self.labels.get(key, ("X", "Y"))
            if (d.Y_scaling > 0).all() and "finite" not in self.forms[key]:
                axis.set_yscale("log")
                if (d.X > 0).all():
                    axis.set_xscale("log")
                else:  # branch-free: the signed variable z
                    axis.set_xscale("symlog", linthresh=float(np.percentile(np.abs(d.X), 10)),
                                    linscale=0.3)
            axis.set_xlabel(xlabel)
            axis.set_ylabel(ylabel)
            cen = "phi_J" if "phi_J" in self.values else next(iter(self.values))
            axis.set_title(f"{key}: {cen} = {self.values[cen]:.5g}", fontsize=9)
            axis.legend(title="phi", fontsize=6, title_fontsize=7, ncol=2, loc="best")
        return axes[0] if len(axes) == 1 else axes


def _warnings(problem, fit, values, stderr, at_bound, unpinned):
    """One sentence per reason not to trust the fit's numbers (empty: the fit is valid)."""
    out = []
    for name in at_bound:
        par = problem.params[internal_name(name)]
        lo, hi = fit.extras.get("admissible", {}).get(name, (par.min, par.max))
        out.append(f"{name} = {values[name]:.6g} is on the edge of its range [{lo:.6g}, {hi:.6g}]: "
                   "the best value may lie outside, and its error is not meaningful")
    for name in unpinned:
        par = problem.params[internal_name(name)]
        out.append(f"{name} is not pinned by the data (error {stderr.get(name, float('nan')):.3g} "
                   f"for a range of width {par.max - par.min:.3g}, or no covariance): its value "
                   "reflects the bounds and the start, not the data")
    for comp in problem.components:
        if len(np.unique(comp.data.log_x)) == 1:
            out.append(f"{comp.key}: every row has the same rate, so only the shape of the master "
                       f"polynomial in ln|dphi| decides {comp.pmap[comp.form.center]}")
        elif (np.unique(comp.data.phi, return_counts=True)[1] == 1).all():
            out.append(f"{comp.key}: every phi has a single rate (one point per curve), so no "
                       "two curves overlap and only the form of the master polynomial ties "
                       "them together")
    if not fit.minimizer.success:
        out.append(f"the local refinement did not converge: {fit.minimizer.message}")
    return out


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (bool, str)) or obj is None:
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _clean(obj)
    return repr(obj)
