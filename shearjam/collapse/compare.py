"""Every collapse twice: with phi_J fitted and with phi_J held at a reference value.

phi_J and the exponents are strongly correlated in a collapse fit (a phi_J
off by 0.003 moves nu by 0.3 on an N = 1024 grid), so a fitted exponent
means little without the phi_J it goes with.  The paper holds phi_J at the
literature value 0.8433; :func:`fit_collapse_both` and
:func:`fit_joint_collapse_both` make both fits, so that every exponent can be
quoted beside the paper's at the same phi_J::

    from shearjam.collapse import fit_collapse_both
    both = fit_collapse_both(df, "diffusion", value_col="D_over_rate",
                             error_col="D_over_rate_err", rate_max=0.05)
    both.fitted.values, both.held.values    # two CollapseResult
    print(both.report())                    # the two side by side
    both.to_frame()                         # tidy: one row per (fit, parameter)
"""

from .errors import CollapseInputError
from .fit import fit_collapse, fit_joint_collapse

__all__ = ["PHI_J_LITERATURE", "CollapseComparison", "fit_collapse_both", "fit_joint_collapse_both"]

#: phi_J of sheared bidisperse harmonic disks (Olsson and Teitel 2007), the value the paper holds
PHI_J_LITERATURE = 0.8433


class CollapseComparison:
    """The same collapse with phi_J fitted and with phi_J held.

    Attributes
    ----------
    fitted, held : CollapseResult
        phi_J free (within its bounds) / held at ``phi_J``.
    phi_J : float
        The value phi_J was held at.
    """

    def __init__(self, fitted, held, phi_J):
        self.fitted, self.held, self.phi_J = fitted, held, float(phi_J)

    def __iter__(self):
        yield from (("fitted", self.fitted), ("held", self.held))

    def to_frame(self):
        """Tidy table: one row per (fit, parameter): value, stderr, vary, valid, redchi."""
        import pandas as pd
        rows = []
        for mode, res in self:
            for name, value in res.values.items():
                rows.append({"fit": mode, "parameter": name, "value": float(value),
                             "stderr": float(res.stderr.get(name, float("nan"))),
                             "vary": bool(res.vary.get(name, False)),
                             "at_bound": name in res.at_bound, "valid": bool(res.valid),
                             "redchi": float(res.quality["redchi"])})
        return pd.DataFrame(rows)

    def to_dict(self):
        """JSON-ready: ``{"phi_J_held": value, "fitted": {...}, "held": {...}}``."""
        return {"phi_J_held": self.phi_J, "fitted": self.fitted.to_dict(), "held": self.held.to_dict()}

    def report(self):
        """The two fits' parameters side by side, with validity."""
        names = list(self.fitted.values)
        lines = [f"{'parameter':12s} {'phi_J fitted':>24s} {f'phi_J held at {self.phi_J:g}':>26s}"]
        for name in names:
            cells = []
            for _, res in self:
                v, e = res.values[name], res.stderr.get(name, float("nan"))
                if not res.vary.get(name, True):
                    cells.append(f"{v:.4f} (held)")
                else:
                    cells.append(f"{v:.4f} +- {e:.2g}" + (" [bound]" if name in res.at_bound else ""))
            lines.append(f"{name:12s} {cells[0]:>24s} {cells[1]:>26s}")
        lines.append(f"{'redchi':12s} {self.fitted.quality['redchi']:>24.3g} {self.held.quality['redchi']:>26.3g}")
        lines.append(f"{'valid':12s} {str(self.fitted.valid):>24s} {str(self.held.valid):>26s}")
        return "\n".join(lines)

    def __repr__(self):
        return f"<CollapseComparison phi_J held at {self.phi_J:g}: fitted={self.fitted!r}, held={self.held!r}>"


def _held_fix(fix, phi_J):
    fix = dict(fix or {})
    if "phi_J" in fix:
        raise CollapseInputError("fit_*_both fits phi_J once free and once held: do not also fix it in fix=")
    return {**fix, "phi_J": float(phi_J)}


def fit_collapse_both(table, observable, *, phi_J=PHI_J_LITERATURE, fix=None, params=None, **kwargs):
    """:func:`fit_collapse` with phi_J fitted, and again with phi_J held at ``phi_J``.

    Parameters
    ----------
    table, observable, fix, params, **kwargs :
        As in :func:`fit_collapse` (``fix`` must not hold phi_J; a phi_J
        entry of ``params`` applies to the free fit only).
    phi_J : float
        The value held in the second fit (default 0.8433, the paper's).

    Returns
    -------
    CollapseComparison
    """
    fitted = fit_collapse(table, observable, fix=fix, params=params, **kwargs)
    held_params = {k: v for k, v in (params or {}).items() if k != "phi_J"} or None
    held = fit_collapse(table, observable, fix=_held_fix(fix, phi_J), params=held_params, **kwargs)
    return CollapseComparison(fitted, held, phi_J)


def fit_joint_collapse_both(observables, *, phi_J=PHI_J_LITERATURE, fix=None, params=None, **kwargs):
    """:func:`fit_joint_collapse` (phi_J shared) fitted, and with phi_J held at ``phi_J``.

    Returns
    -------
    CollapseComparison
    """
    share = kwargs.get("share", ("phi_J",))
    if "phi_J" not in share:
        raise CollapseInputError("fit_joint_collapse_both needs phi_J among the shared parameters")
    fitted = fit_joint_collapse(observables, fix=fix, params=params, **kwargs)
    held_params = {k: v for k, v in (params or {}).items() if k != "phi_J"} or None
    held = fit_joint_collapse(observables, fix=_held_fix(fix, phi_J), params=held_params, **kwargs)
    return CollapseComparison(fitted, held, phi_J)
