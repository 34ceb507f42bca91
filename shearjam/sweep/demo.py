"""The main job: a small real sweep, the collapse fits and every figure of the paper.

:func:`run_demo` runs the sweep below (resumably, through :func:`run_sweep`),
fits the scaling collapses of D/rate, xi, p and sigma, fits the relation
D/rate ~ xi, prints the fitted parameters beside the paper's and writes the
figures, ``fits.json`` and ``summary.txt`` into the output folder.

Cost model (``shearjam sweep --estimate``): steps = strain / (rate dt);
at about 20 ns per particle-step, N = 1024 at rate 1e-4 is 1e5 steps (about 2 s)
per unit strain, so the lowest rates get the least strain.
"""

import os
import sys
import time

import numpy as np

from .atomic import atomic_write_json, atomic_write_text
from .scene import tomllib
from .figures import PAPER
from .sweep import Sweep, run_sweep

__all__ = ["run_demo", "analyse_sweep", "DEMO_SWEEP", "QUICK_SWEEP"]

#: The demo's sweep file (written to ``OUT/sweep/sweep.toml``).
DEMO_SWEEP = """\
# shearjam demo: N = 1024 bidisperse disks, 8 packing fractions around phi_J = 0.8433,
# 7 rates from 1e-4 to 1e-1.  Cost: steps = strain / (rate dt): about 2e10 particle-steps,
# about 4 minutes on 2 cores at 20 ns per particle-step.
[scene]
n = 1024
dt = 0.1
warmup_strain = 1.0
observables = ["msd", "corr", "stress", "mobile"]
msd_interval = 0.016
corr_interval = 0.2
stress_interval = 0.05
mobile_interval = 0.5
checkpoint_strain = 1.0

[grid]
phi = [0.80, 0.82, 0.83, 0.84, 0.85, 0.86, 0.88, 0.90]
rate = [1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1]
seed = [1]

[production_strain]
default = 30.0
"1e-4" = 12.0
"3e-4" = 15.0
"1e-3" = 20.0
"""

#: A tiny version for tests (< 60 s): N = 64, 6 phi, three rates.
QUICK_SWEEP = """\
# shearjam demo --quick: a tiny sweep that exercises every step of the demo.
[scene]
n = 64
dt = 0.1
warmup_strain = 0.5
observables = ["msd", "corr", "stress", "mobile"]
msd_interval = 0.016
corr_interval = 0.2
stress_interval = 0.05
mobile_interval = 0.5
checkpoint_strain = 2.0
relax_steps = 2000

[grid]
phi = [0.80, 0.82, 0.83, 0.86, 0.87, 0.88]
rate = [1e-2, 3e-2, 1e-1]
seed = [1]

[production_strain]
default = 7.0
"""

#: Observable -> (collapse form, value column, error column, paper parameter names, rate_max).
#: As in the paper, the highest rate (0.1) is left out of the D and xi collapses.
COLLAPSES = {
    "diffusion": ("diffusion", "D_over_rate", "D_over_rate_err", {"nu": "nu", "lambda": "lambda"}, 0.05),
    "length": ("length", "xi", "xi_err", {"nu": "nu", "lambda": "lambda"}, 0.05),
    "pressure": ("pressure", "pressure", "pressure_err", {"kappa": "kappa_p", "mu": "mu_p"}, None),
    "stress": ("stress", "shear_stress", "shear_stress_err", {"kappa": "kappa_sigma", "mu": "mu_sigma"}, None),
}


def run_demo(out_dir="demo-out", *, quick=False, workers=None, progress=True, seed=0, stream=None):
    """Run the demo; return a dict with the fits, the D-xi slope and the paths written.

    Parameters
    ----------
    out_dir : str
        Output folder: ``sweep/`` (the scenes, ``results.csv``), ``figures/``,
        ``fits.json``, ``summary.txt``.  A rerun reuses finished scenes.
    quick : bool
        Run ``QUICK_SWEEP`` instead of ``DEMO_SWEEP``.
    workers : int, optional
        Parallel scenes (default: min(2, number of CPUs)).
    progress : bool
        Progress bar on stderr.
    seed : int
        Seed of the collapse fits' global search.
    stream : file, optional
        Where the report is printed (default stdout).
    """
    stream = stream or sys.stdout
    t0 = time.perf_counter()
    text = QUICK_SWEEP if quick else DEMO_SWEEP
    sweep_dir = os.path.join(out_dir, "sweep")
    os.makedirs(sweep_dir, exist_ok=True)
    atomic_write_text(os.path.join(sweep_dir, "sweep.toml"), text)
    sweep = Sweep.from_dict(tomllib.loads(text), source="demo sweep")
    if workers is None:
        workers = max(1, min(2, os.cpu_count() or 1))
    scenes = sweep.scenes()
    print(f"shearjam demo: {len(scenes)} scenes (N={scenes[0].n}, {len(sweep.phi)} phi x "
          f"{len(sweep.rate)} rates) on {workers} worker(s) -> {out_dir}", file=stream, flush=True)
    table = run_sweep(sweep, sweep_dir, workers=workers, progress=progress)
    t_sweep = time.perf_counter() - t0
    out = analyse_sweep(sweep_dir, out_dir, table=table, seed=seed, stream=stream,
                        extra={"quick": quick, "sweep_wall_s": t_sweep}, t0=t0)
    return out


def analyse_sweep(sweep_dir, out_dir, *, table=None, seed=0, stream=None, extra=None, t0=None,
                  phi_J=None):
    """Fit the collapses and the D-xi relation of a finished sweep and draw every figure.

    Works on any sweep folder (the demo's, the reference data's, yours):
    ``shearjam demo --from-sweep DIR --out OUT``.  Every collapse is fitted
    twice, with phi_J free and with phi_J held at ``phi_J`` (the paper's
    0.8433); D/rate and xi also with phi_J held at the flow curves' joint
    value.  The printed summary shows only the fits the data pin (valid:
    no parameter on a search bound, none unidentifiable) and says in one
    line which were left out and why; ``fits.json`` has every fit.

    Parameters
    ----------
    sweep_dir : str
        The sweep's output folder (``results.csv`` and the scene folders).
    out_dir : str
        Where ``figures/``, ``fits.json``, ``summary.txt`` and
        ``diffusion_vs_xi.csv`` go.
    table : pandas.DataFrame, optional
        The per-scene table (default: ``sweep_dir/results.csv``).
    seed : int
        Seed of the fits' global search (same seed, same numbers).
    phi_J : float, optional
        The value phi_J is held at (default
        :data:`shearjam.collapse.PHI_J_LITERATURE`, 0.8433).
    """
    import pandas as pd
    from ..collapse import PHI_J_LITERATURE
    from .figures import PAPER, REGIME, XI_BOX_FRACTION, XI_FLOOR, aggregate_seeds, diffusion_xi_slopes, xi_cut
    from .figures import write_figures
    stream = stream or sys.stdout
    t0 = time.perf_counter() if t0 is None else t0
    phi_J = PHI_J_LITERATURE if phi_J is None else float(phi_J)
    if table is None:
        path = os.path.join(sweep_dir, "results.csv")
        if not os.path.exists(path):
            raise FileNotFoundError(f"{path} not found: is {sweep_dir} a sweep folder?")
        table = pd.read_csv(path)
    os.makedirs(out_dir, exist_ok=True)
    agg = aggregate_seeds(table)
    agg["xi_cut"] = xi_cut(agg)
    window = phi_j_window(agg)
    fits, errors = {}, {}          # key -> CollapseResult; key -> why the fit failed
    for obs in COLLAPSES:
        try:
            both = fit_collapse_both_table(agg, obs, phi_J=phi_J, seed=seed, window=window)
        except Exception as exc:  # a failed fit is reported, the other figures are still drawn
            errors[obs] = f"{type(exc).__name__}: {exc}"
            continue
        fits[obs], fits[f"{obs} | phi_J held"] = both.fitted, both.held
    for name, spec in JOINT_FITS.items():
        try:
            both = fit_joint_table(agg, spec, seed=seed, phi_J=phi_J, window=window)
        except Exception as exc:
            errors[f"joint {name}"] = f"{type(exc).__name__}: {exc}"
            continue
        fits[f"joint {name}"], fits[f"joint {name} | phi_J held"] = both.fitted, both.held
    # phi_J from the flow curves, where it is best fixed: D and xi refitted with it held there
    if "joint p+sigma" in fits:
        phi_flow = float(fits["joint p+sigma"].values["phi_J"])
        for obs in ("diffusion", "length"):
            key = f"{obs} | phi_J(p+sigma)"
            try:
                fits[key] = fit_collapse_table(agg, obs, seed=seed, fix={"phi_J": phi_flow})
            except Exception as exc:
                errors[key] = f"{type(exc).__name__}: {exc}"
    exponents = rate_exponent_fits(agg, phi_J, errors)
    slopes = diffusion_xi_slopes(agg, rate_max=0.05)
    overall = slopes[(slopes.regime == "all") & (slopes.points == "all")].iloc[0]
    slope = None if not np.isfinite(overall.slope) else {k: overall[k] for k in overall.index}
    figures = write_figures(sweep_dir, os.path.join(out_dir, "figures"), table=table,
                            fits=figure_fits(fits), slope=slope, slopes=slopes)

    lines = pinned_lines(fits, PAPER, phi_J, errors)
    lines.append(f"(phi_J fitted in [{window['min']:.4g}, {window['max']:.4g}] or held at {phi_J:g}; D and xi "
                 f"fits use rate <= 0.05; xi fits leave out xi < {XI_FLOOR:g} d0 (nearest-neighbour "
                 f"anticorrelation, {int((agg.xi_cut == 'floor').sum())} points) and xi > L/{1 / XI_BOX_FRACTION:g} "
                 f"(box-limited, {int((agg.xi_cut == 'box').sum())} points))")
    lines.append("")
    lines += rate_exponent_lines(exponents, phi_J)
    lines.append("")
    lines += slope_lines(slopes, REGIME)
    wall = time.perf_counter() - t0
    lines.append("")
    lines.append(f"{len(table)} scenes; total {wall:.0f} s wall; figures in {os.path.join(out_dir, 'figures')}")
    report = "\n".join(lines)
    print(report, file=stream, flush=True)
    summary = {"fits": {k: f.to_dict() for k, f in fits.items()}, "fit_errors": errors,
               "pinned": [k for k, f in fits.items() if f.valid],
               "left_out": {k: f.warnings for k, f in fits.items() if not f.valid},
               "phi_J_held": phi_J, "D_vs_xi": slope,
               "rate_exponents": {k: r.to_dict() for k, r in exponents.items()},
               "D_vs_xi_by_regime": json_records(slopes), "regime": REGIME,
               "xi_cut": {"floor_d0": XI_FLOOR, "box_fraction_of_L": XI_BOX_FRACTION,
                          "points": {k: int(v) for k, v in agg.xi_cut.replace("", "kept").value_counts().items()}},
               "paper": PAPER, "wall_s": wall, "n_scenes": int(len(table)),
               "figures": [os.path.basename(f) for f in figures], **(extra or {})}
    atomic_write_json(os.path.join(out_dir, "fits.json"), summary)
    atomic_write_text(os.path.join(out_dir, "summary.txt"), report + "\n")
    atomic_write_text(os.path.join(out_dir, "diffusion_vs_xi.csv"), slopes.to_csv(index=False))
    return {"fits": fits, "slope": slope, "slopes": slopes, "figures": figures, "errors": errors,
            "wall_s": wall, "table": table, "aggregated": agg, "rate_exponents": exponents}


#: Rates of the slopes at phi_J: plastic flow there (rate >> |dphi|^lambda near phi_J), and
#: below the transient rates >= 3e-2 and the high-rate floor of xi
RATE_EXPONENT_MAX = 1e-3

#: observable -> (column, the paper's slope at phi_J from its exponents, that slope's name)
RATE_EXPONENTS = {
    "D/rate": ("D_over_rate", lambda paper: -paper["nu"] / paper["lambda"], "-nu/lambda"),
    "xi": ("xi", lambda paper: -paper["nu"] / paper["lambda"], "-nu/lambda"),
    "p": ("pressure", lambda paper: paper["kappa_p"] / paper["mu_p"], "kappa_p/mu_p"),
    "sigma": ("shear_stress", lambda paper: paper["kappa_sigma"] / paper["mu_sigma"], "kappa_sigma/mu_sigma"),
}


def rate_exponent_fits(agg, phi_J, errors):
    """d ln X / d ln rate at phi_J for D/rate, xi (its cut points left out), p and sigma.

    A grid that does not bracket phi_J with 3 rates <= ``RATE_EXPONENT_MAX``
    on each side gets an entry in ``errors`` instead.
    """
    from ..collapse import rate_exponents
    from .figures import PAPER
    out = {}
    for name, (col, paper_slope, _label) in RATE_EXPONENTS.items():
        data = agg[agg.xi_cut == ""] if col == "xi" else agg
        try:
            out[name] = rate_exponents(data, col, error_col=f"{col}_err" if f"{col}_err" in data else None,
                                       phi_J=phi_J, rate_max=RATE_EXPONENT_MAX, expected=paper_slope(PAPER))
        except ValueError as exc:
            errors[f"rate exponent {name}"] = f"{type(exc).__name__}: {exc}"
    return out


def rate_exponent_lines(exponents, phi_J):
    """Report lines of the slopes at phi_J beside the paper's exponent ratios."""
    lines = [f"Rate exponents at phi_J = {phi_J:g} (d ln X / d ln rate, rate <= {RATE_EXPONENT_MAX:g}, "
             "interpolated between the two phi around it; no master curve):"]
    for name, res in exponents.items():
        lines.append(f"  {name:7s} {res.slope:+.4f} +- {res.slope_err:.4f}   paper {RATE_EXPONENTS[name][2]} = "
                     f"{res.expected:+.4f} ({res.deviation:+.1f} errors)")
    if not exponents:
        lines.append("  none: the grid does not bracket phi_J with 3 rates on each side")
    return lines


#: Joint fits: the paper uses one (nu, lambda) for D and xi, and one phi_J for everything.
JOINT_FITS = {
    "D+xi": {"share": ("phi_J", "nu", "lambda"), "observables": ("diffusion", "length")},
    "p+sigma": {"share": ("phi_J",), "observables": ("pressure", "stress")},
}


def json_records(frame):
    """A table as JSON-ready records (NaN -> None)."""
    import json
    return json.loads(frame.to_json(orient="records"))


def _obs_table(table, obs):
    """The rows an observable's collapse uses: finite positive values; xi without the cut points."""
    _form, value, err, _names, _rmax = COLLAPSES[obs]
    if obs == "length" and "xi_cut" in table:
        table = table[table.xi_cut == ""]
    return _clean_table(table, value, err)


def fit_joint_table(table, spec, seed=0, phi_J=None, window=None):
    """Joint collapse of several observables of an aggregated sweep table (shared parameters in ``spec``).

    With ``phi_J`` given: a :class:`~shearjam.collapse.CollapseComparison`
    (phi_J fitted and held there); otherwise the free fit only.
    """
    from ..collapse import fit_joint_collapse, fit_joint_collapse_both
    observables = {}
    for obs in spec["observables"]:
        form, value, err, _names, rate_max = COLLAPSES[obs]
        data = _obs_table(table, obs)
        observables[obs] = {"table": data, "observable": form, "value_col": value,
                            "error_col": err if err in data else None, "rate_max": rate_max}
    params = {"phi_J": window or phi_j_window(table)}
    if phi_J is None:
        return fit_joint_collapse(observables, share=spec["share"], seed=seed, params=params)
    return fit_joint_collapse_both(observables, share=spec["share"], seed=seed, params=params, phi_J=phi_J)


def _fmt_err(err):
    return f"{err:.2g}" if err is not None and err == err else "?"


def _fmt_value(fit, name):
    """``value +- error``, or ``value (held)`` for a parameter the fit held fixed."""
    if not fit.vary.get(name, True):
        return f"{fit.values[name]:.4f} (held)"
    text = f"{fit.values[name]:.4f} +- {_fmt_err(fit.stderr.get(name))}"
    # an optimum on a bound has no meaningful curvature error: say so beside it
    return text + " [at bound]" if name in getattr(fit, "at_bound", ()) else text


def _clean_table(table, value_col, error_col):
    cols = ["phi", "rate", value_col] + ([error_col] if error_col in table else [])
    data = table[cols].dropna()
    return data[data[value_col] > 0]


def fit_collapse_table(table, obs, seed=0, fix=None, window=None):
    """Fit one collapse (a key of :data:`COLLAPSES`) to an aggregated sweep table."""
    from ..collapse import fit_collapse
    form, value, err, _names, rate_max = COLLAPSES[obs]
    data = _obs_table(table, obs)
    params = None if fix and "phi_J" in fix else {"phi_J": window or phi_j_window(table)}
    return fit_collapse(data, form, value_col=value, error_col=err if err in data else None,
                        rate_max=rate_max, seed=seed, params=params, fix=fix)


def fit_collapse_both_table(table, obs, phi_J, seed=0, window=None):
    """One collapse with phi_J fitted (in the demo's window) and held at ``phi_J``."""
    from ..collapse import fit_collapse_both
    form, value, err, _names, rate_max = COLLAPSES[obs]
    data = _obs_table(table, obs)
    return fit_collapse_both(data, form, value_col=value, error_col=err if err in data else None,
                             rate_max=rate_max, seed=seed, params={"phi_J": window or phi_j_window(table)},
                             phi_J=phi_J)


def phi_j_window(table):
    """Search window of phi_J: between the third-lowest and the third-highest phi of the grid.

    (Second-lowest to second-highest, the library's default, for fewer than
    6 phi.)  A trial phi_J that leaves a branch with fewer than two curves
    is already infeasible in :func:`shearjam.collapse.fit_collapse`, so the
    default bounds would never fail; the narrower window is a choice of the
    demo: phi_J stays at least one grid point inside the range where both
    branches keep two curves.  It matters for the free D/rate fit of the
    reference data, which in the default bounds runs to phi_J = 0.879,
    nu = 1.85 (the edge of that range) instead of 0.860, nu = 1.34; the p
    and sigma fits are the same either way.  The window depends only on
    the grid, never on the values.
    """
    phis = sorted(set(float(p) for p in table["phi"]))
    if len(phis) < 6:
        lo, hi = phis[1], phis[-2]
    else:
        lo, hi = phis[2], phis[-3]
    return {"value": 0.5 * (lo + hi), "min": lo, "max": hi}


def figure_fits(fits):
    """The fit each collapse figure shows: phi_J fitted if that fit is valid, else phi_J held."""
    out = {}
    for obs in COLLAPSES:
        free, held = fits.get(obs), fits.get(f"{obs} | phi_J held")
        out[obs] = free if free is not None and (free.valid or held is None or not held.valid) else held
    return out


def _paper_name(key, param):
    """The paper's name of a fitted parameter (kappa of the pressure is kappa_p, ...)."""
    if param in PAPER_NAMES:
        return param
    for obs, (_f, _v, _e, names, _r) in COLLAPSES.items():
        if key.split(" | ")[0] == obs and param in names:
            return names[param]
        suffix = f"_{obs}"
        if param.endswith(suffix) and param[:-len(suffix)] in names:
            return names[param[:-len(suffix)]]
    return None


#: parameter names the paper's table uses directly
PAPER_NAMES = ("phi_J", "nu", "lambda")


def _reason(fit):
    """A few words: why a fit is not pinned."""
    parts = []
    if fit.at_bound:
        parts.append(f"{', '.join(fit.at_bound)} on a bound")
    if fit.unidentifiable:
        parts.append(f"{', '.join(fit.unidentifiable)} unidentifiable")
    return "; ".join(parts) or "see fits.json"


def pinned_lines(fits, paper, phi_J, errors=None):
    """Report lines: the valid fits, each parameter beside the paper's, then one line on the others.

    The others: fits with a parameter on its search bound or unidentifiable,
    and fits that could not be made at all (``errors``: key -> message).
    """
    lines = ["collapse fits these data pin (ours +- 1 s.e.; [paper])",
             "-------------------------------------------------------"]
    left = []
    for key, fit in fits.items():
        if not fit.valid:
            left.append(f"{key} ({_reason(fit)})")
            continue
        mode = key.split(" | ")[1] if " | " in key else "phi_J fitted"
        if mode == "phi_J held":
            mode = f"phi_J held at {phi_J:g}"
        cells = []
        for name in fit.values:
            theirs = _paper_name(key, name)
            ref = f" [{paper[theirs]:.4g}]" if theirs in paper else ""
            cells.append(f"{theirs or name} = {_fmt_value(fit, name)}{ref}")
        lines.append(f"{key.split(' | ')[0]:16s} {mode:22s} " + ", ".join(cells)
                     + f"  (chi2_red {fit.quality['redchi']:.2g})")
    for key, msg in (errors or {}).items():
        short = msg.split(": ", 1)[-1]
        left.append(f"{key} (not fitted: {short[:90]}{'...' if len(short) > 90 else ''})")
    if left:
        lines.append(f"left out, not pinned by these data (a parameter on its search bound or "
                     f"unidentifiable, or too few points to fit; details in fits.json): {'; '.join(left)}")
    return lines


def slope_lines(slopes, regime):
    """Report lines of the D/rate-against-xi slopes, overall and per regime."""
    lines = ["D/rate against xi (rate <= 0.05), log-log fit D/rate = A xi^s (paper: s = 1, D ~ d0 xi rate):",
             f"  {'regime':20s} {'all points':>26s} {'xi cut':>26s}"]
    for name, grp in slopes.groupby("regime", sort=False):
        cells = []
        for points in ("all", "xi cut"):
            row = grp[grp.points == points].iloc[0]
            cells.append("too few points" if not np.isfinite(row.slope) else
                         f"s = {row.slope:.3f} +- {row.slope_err:.3f} ({int(row.n_points)})")
        lines.append(f"  {name:20s} {cells[0]:>26s} {cells[1]:>26s}")
    overall = slopes[(slopes.regime == "all") & (slopes.points == "all")].iloc[0]
    if np.isfinite(overall.slope):
        lines.append(f"  slope s = {overall.slope:.3f} +- {overall.slope_err:.3f} over all points; with s = 1: "
                     f"D/rate = c xi, c = {overall.c:.4g} +- {overall.c_err:.2g} d0 (chi2_red of the power "
                     f"law {overall.chi2_red:.2g})")
    lines.append(f"  (plastic: rate >= {regime['x_c']:g} |phi - {regime['phi_J']:g}|^{regime['lambda']:g}, the "
                 "paper's crossover; quasi-static below/above by the sign of phi - phi_J; (n) points)")
    return lines
