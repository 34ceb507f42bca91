"""shearjam.collapse: two-branch scaling-collapse fits of phi_J and critical exponents.

Bring a table (pandas or CSV) with columns phi, rate, value and optionally
its error; get phi_J, nu, lambda (or kappa, mu) with calibrated errors::

    from shearjam.collapse import fit_collapse
    res = fit_collapse(df, "diffusion", value_col="D_over_rate",
                       error_col="D_over_rate_err", rate_max=0.05)
    print(res.report()); res.plot()

This package imports nothing else of shearjam (no simulator, no analysis, no
numba), so it serves tables from experiments and other codes.  See
docs/collapse.md for the forms, the objective and the calibration of errors.
"""

from .compare import PHI_J_LITERATURE, CollapseComparison, fit_collapse_both, fit_joint_collapse_both
from .critical import RateExponents, rate_exponents
from .errors import CollapseInputError
from .fit import fit_collapse, fit_joint_collapse, scan_windows
from .forms import (FORMS, BranchFreeForm, FiniteSizeForm, ScalingForm, TwoBranchForm,
                    get_form)
from .quality import fit_master, houdayer_hartmann
from .result import CollapseResult
from .synthetic import scaling_function, synthetic_table

__all__ = [
    "CollapseInputError", "CollapseResult", "fit_collapse", "fit_joint_collapse", "scan_windows",
    "fit_collapse_both", "fit_joint_collapse_both", "CollapseComparison", "PHI_J_LITERATURE",
    "ScalingForm", "TwoBranchForm", "BranchFreeForm", "FiniteSizeForm", "FORMS", "get_form",
    "fit_master", "houdayer_hartmann", "synthetic_table", "scaling_function",
    "rate_exponents", "RateExponents",
]
