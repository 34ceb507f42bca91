"""``shearjam collapse DATA.csv``: fit a two-branch scaling collapse to a table.

Examples
--------
::

    shearjam collapse flow.csv --observable pressure --value-col pressure \\
        --error-col pressure_err --rate-max 0.05 --bootstrap 200 --seed 1 \\
        --plot pressure_collapse.png --json

With ``--json`` the last line of stdout is one JSON object: each parameter as
``{"value": v, "stderr": e}`` under its name (phi_J, nu, lambda, or phi_J,
kappa, mu), plus ``quality``, ``n_points``, ``derived`` and the flags
``valid`` (false when any warning applies), ``at_bound``,
``unidentifiable`` and ``warnings`` (one sentence each).  With
``--phi-j-held [PHI_J]`` the fit is made a second time with phi_J held at
PHI_J (default 0.8433, the paper's value), both are printed, and the JSON
object carries the held fit under ``phi_J_held`` (same keys).
"""

import json
import os
import sys

from .errors import CollapseInputError
from .forms import FORMS

#: column names used by shearjam's own sweep tables, tried when --value-col is not given
_SWEEP_VALUE_COLUMNS = {"diffusion": "D_over_rate", "length": "xi", "pressure": "pressure",
                        "stress": "shear_stress"}


def add_arguments(parser):
    """Add the ``collapse`` options to an argparse parser."""
    parser.add_argument("data", metavar="DATA.csv", help="table: one row per (phi, rate) point")
    parser.add_argument("--observable", required=True, choices=sorted(FORMS),
                        help="scaling form: diffusion/length (phi_J, nu, lambda), "
                             "pressure/stress (phi_J, kappa, mu), two-branch (phi_J, a, b), "
                             "finite-size (rho_c, nu, zeta)")
    parser.add_argument("--form", default="two-branch", choices=["two-branch", "branch-free"],
                        help="two-branch form or its equivalent branch-free form (default two-branch)")
    parser.add_argument("--phi-col", default="phi", help="packing-fraction column (default phi)")
    parser.add_argument("--rate-col", default="rate", help="shear-rate column, 1/t0 (default rate)")
    parser.add_argument("--value-col", default=None,
                        help="value column (default: 'value', else the sweep table's name: "
                             "D_over_rate, xi, pressure, shear_stress)")
    parser.add_argument("--error-col", default=None,
                        help="one-sigma error column (default: VALUE_COL_err if present, else none)")
    parser.add_argument("--fix", nargs="+", action="extend", default=[], metavar="NAME=VALUE",
                        help="hold parameters fixed, e.g. --fix nu=1.0 lambda=4.0")
    parser.add_argument("--rate-max", type=float, default=None, help="largest rate used (inclusive)")
    parser.add_argument("--rate-min", type=float, default=None, help="smallest rate used (inclusive)")
    parser.add_argument("--dphi-min", type=float, default=None,
                        help="drop points with |phi - phi_J| below this (default 1e-3 for two-branch forms)")
    parser.add_argument("--dphi-max", type=float, default=None, help="drop points with |phi - phi_J| above this")
    parser.add_argument("--degree", default="auto", help="master-polynomial degree per branch (default auto)")
    parser.add_argument("--meet", action="store_true", help="demand that the branches meet at large X")
    parser.add_argument("--correction", type=int, default=None, metavar="K",
                        help="add a correction to scaling |dphi|^omega Q(ln X), Q of degree K per branch "
                             "(new parameter omega; e.g. --fix omega=1)")
    parser.add_argument("--bootstrap", type=int, default=0, metavar="N", help="parametric-bootstrap refits")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the global search and bootstrap (default 0: every run gives the same numbers)")
    parser.add_argument("--duplicates", choices=["refuse", "drop"], default="refuse",
                        help="rows repeating another row exactly: refuse (default) or drop the copies; "
                             "rows with the same (phi, rate) and different values are always refused")
    parser.add_argument("--phi-j-held", nargs="?", type=float, const=0.8433, default=None, metavar="PHI_J",
                        help="also fit with phi_J held at PHI_J (default 0.8433, the literature value the "
                             "paper holds) and print both fits; with --json the held fit is under 'phi_J_held'")
    parser.add_argument("--plot", metavar="OUT.png", default=None, help="write the collapse figure")
    parser.add_argument("--json", action="store_true", help="last stdout line: a JSON object of the results")


def _parse_fix(items):
    fix = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise CollapseInputError(f"--fix expects NAME=VALUE, got {item!r}")
        try:
            fix[name.strip()] = float(value)
        except ValueError:
            raise CollapseInputError(f"--fix {name}: {value!r} is not a number") from None
    return fix


def _columns(path, args):
    import pandas as pd
    if not os.path.exists(path):
        raise CollapseInputError(f"no such file: {path}")
    try:
        table = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise CollapseInputError(f"cannot read {path} as CSV: {str(exc).splitlines()[0]}") from None
    value_col = args.value_col
    if value_col is None:
        candidates = [c for c in ("value", _SWEEP_VALUE_COLUMNS.get(args.observable)) if c]
        value_col = next((c for c in candidates if c in table.columns), None)
        if value_col is None:
            raise CollapseInputError(
                f"no value column (tried {', '.join(map(repr, candidates))}); give --value-col "
                f"(columns: {', '.join(map(str, table.columns))})")
    error_col = args.error_col
    if error_col is None and f"{value_col}_err" in table.columns:
        error_col = f"{value_col}_err"
    return table, value_col, error_col


def _save_plot(result, path):
    from .._plotting import pyplot
    plt = pyplot(files_only=True)
    ax = result.plot()
    fig = (ax[0] if isinstance(ax, list) else ax).figure
    fig.tight_layout()
    from .._atomic import atomic_open  # standard library only: collapse stays self-contained
    fmt = (os.path.splitext(path)[1] or ".png").lstrip(".")
    try:
        with atomic_open(path, "wb") as fh:  # never a half-written figure
            fig.savefig(fh, format=fmt, dpi=150)
    finally:
        plt.close(fig)


def run(args):
    """Run the fit described by parsed arguments; returns the exit status."""
    from .fit import fit_collapse
    try:
        table, value_col, error_col = _columns(args.data, args)
        degree = args.degree if args.degree == "auto" else int(args.degree)
        dphi_window = "auto" if args.dphi_min is None and args.dphi_max is None else (
            args.dphi_min, args.dphi_max)
        if args.bootstrap < 0:
            raise CollapseInputError("--bootstrap must be >= 0")
        result = fit_collapse(table, args.observable, phi_col=args.phi_col, rate_col=args.rate_col,
                              value_col=value_col, error_col=error_col, fix=_parse_fix(args.fix),
                              rate_min=args.rate_min, rate_max=args.rate_max,
                              dphi_window=dphi_window, form=args.form, degree=degree,
                              meet=args.meet, correction=args.correction,
                              bootstrap=args.bootstrap, seed=args.seed,
                              duplicates=args.duplicates)
        held = None
        if args.phi_j_held is not None:
            fix = _parse_fix(args.fix)
            if "phi_J" in fix:
                raise CollapseInputError("--phi-j-held fits phi_J held besides the free fit: drop --fix phi_J")
            if args.observable == "finite-size":
                raise CollapseInputError("--phi-j-held: the finite-size form has no phi_J (its critical point is rho_c)")
            held = fit_collapse(table, args.observable, phi_col=args.phi_col, rate_col=args.rate_col,
                                value_col=value_col, error_col=error_col,
                                fix={**fix, "phi_J": args.phi_j_held},
                                rate_min=args.rate_min, rate_max=args.rate_max,
                                dphi_window=dphi_window, form=args.form, degree=degree,
                                meet=args.meet, correction=args.correction,
                                bootstrap=args.bootstrap, seed=args.seed,
                                duplicates=args.duplicates)
        if args.plot:
            _save_plot(result, args.plot)
    except (CollapseInputError, ValueError, OSError) as exc:
        print(f"shearjam collapse: error: {exc}", file=sys.stderr)
        return 2
    errors = repr(error_col) if error_col else "none (floor; errors scaled by the reduced chi2)"
    print(f"table {args.data}: value {value_col!r}, error {errors}")
    print(result.report())
    if held is not None:
        from .compare import CollapseComparison
        print(f"[[phi_J held at {args.phi_j_held:g}]]")
        print(held.report())
        print("[[Side by side]]")
        print(CollapseComparison(result, held, args.phi_j_held).report())
    if args.plot:
        print(f"figure written to {args.plot}")
    if args.json:
        d = result.to_dict()
        out = {name: {k: v for k, v in entry.items() if k != "vary"} for name, entry in d["params"].items()}
        out.update(quality=d["quality"], n_points=d["n_points"], derived=d["derived"],
                   observable=args.observable, form=args.form, valid=d["valid"],
                   at_bound=d["at_bound"], unidentifiable=d["unidentifiable"],
                   warnings=d["warnings"])
        if held is not None:
            h = held.to_dict()
            out["phi_J_held"] = {**{name: {k: v for k, v in entry.items() if k != "vary"}
                                    for name, entry in h["params"].items()},
                                 "quality": h["quality"], "n_points": h["n_points"], "derived": h["derived"],
                                 "valid": h["valid"], "at_bound": h["at_bound"],
                                 "unidentifiable": h["unidentifiable"], "warnings": h["warnings"]}
        print(json.dumps(out))
    return 0
