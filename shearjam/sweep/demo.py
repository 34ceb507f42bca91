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

from .atomic import atomic_write_json, atomic_write_text
from .scene import tomllib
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


def analyse_sweep(sweep_dir, out_dir, *, table=None, seed=0, stream=None, extra=None, t0=None):
    """Fit the collapses and the D-xi relation of a finished sweep and draw every figure.

    Works on any sweep folder (the demo's, the reference data's, yours):
    ``shearjam demo --from-sweep DIR --out OUT``.

    Parameters
    ----------
    sweep_dir : str
        The sweep's output folder (``results.csv`` and the scene folders).
    out_dir : str
        Where ``figures/``, ``fits.json`` and ``summary.txt`` go.
    table : pandas.DataFrame, optional
        The per-scene table (default: ``sweep_dir/results.csv``).
    seed : int
        Seed of the fits' global search (same seed, same numbers).
    """
    import pandas as pd
    from .figures import PAPER, aggregate_seeds, fit_diffusion_vs_xi, write_figures
    stream = stream or sys.stdout
    t0 = time.perf_counter() if t0 is None else t0
    if table is None:
        path = os.path.join(sweep_dir, "results.csv")
        if not os.path.exists(path):
            raise FileNotFoundError(f"{path} not found: is {sweep_dir} a sweep folder?")
        table = pd.read_csv(path)
    os.makedirs(out_dir, exist_ok=True)
    agg = aggregate_seeds(table)
    fits, fit_dicts, errors = {}, {}, {}
    for obs, (form, value, err, _names, rate_max) in COLLAPSES.items():
        try:
            fits[obs] = fit_collapse_table(agg, form, value, err, rate_max=rate_max, seed=seed)
            fit_dicts[obs] = fits[obs].to_dict()
        except Exception as exc:  # a failed fit is reported, the other figures are still drawn
            fits[obs] = None
            errors[obs] = f"{type(exc).__name__}: {exc}"
    joint = {}
    for name, spec in JOINT_FITS.items():
        try:
            joint[name] = fit_joint_table(agg, spec, seed=seed)
            fit_dicts[name] = joint[name].to_dict()
        except Exception as exc:
            errors[name] = f"{type(exc).__name__}: {exc}"
    # phi_J is best fixed by the flow curves: refit D and xi with it held there
    conditional = {}
    if "p+sigma" in joint:
        phi_j = float(joint["p+sigma"].values["phi_J"])
        for obs in ("diffusion", "length"):
            form, value, err, _names, rate_max = COLLAPSES[obs]
            key = f"{obs} | phi_J(p+sigma)"
            try:
                conditional[key] = fit_collapse_table(agg, form, value, err, rate_max=rate_max, seed=seed,
                                                      fix={"phi_J": phi_j})
                fit_dicts[key] = conditional[key].to_dict()
            except Exception as exc:
                errors[key] = f"{type(exc).__name__}: {exc}"
    try:
        slope = fit_diffusion_vs_xi(agg, rate_max=0.05)
    except ValueError as exc:
        slope, errors["D_vs_xi"] = None, str(exc)
    figures = write_figures(sweep_dir, os.path.join(out_dir, "figures"), table=table, fits=fits, slope=slope)

    window = phi_j_window(agg)
    lines = comparison_lines(fits, PAPER) + joint_lines(joint, PAPER)
    for key, fit in conditional.items():
        lines.append(f"{key}: " + ", ".join(
            f"{p} = {_fmt_value(fit, p)} (paper {PAPER[p]:.4g})"
            for p in ("phi_J", "nu", "lambda") if p in fit.values))
    lines.append(f"(phi_J searched in [{window['min']:.4g}, {window['max']:.4g}]; D and xi fits use rate <= 0.05)")
    if slope is not None:
        lines.append("")
        lines.append("D/rate against xi (rate <= 0.05), log-log fit D/rate = A xi^s:")
        lines.append(f"  slope s = {slope['slope']:.3f} +- {slope['slope_err']:.3f}   (paper: 1, D ~ d0 xi rate)")
        lines.append(f"  with s = 1: D/rate = c xi, c = {slope['c']:.4g} +- {slope['c_err']:.2g} d0"
                     f"   ({slope['n_points']} points, chi2_red of the power law {slope['chi2_red']:.2g})")
    for obs, msg in errors.items():
        lines.append(f"fit of {obs} failed: {msg}")
    wall = time.perf_counter() - t0
    lines.append("")
    lines.append(f"{len(table)} scenes; total {wall:.0f} s wall; figures in {os.path.join(out_dir, 'figures')}")
    report = "\n".join(lines)
    print(report, file=stream, flush=True)
    summary = {"fits": fit_dicts, "fit_errors": errors, "D_vs_xi": slope, "paper": PAPER,
               "wall_s": wall, "n_scenes": int(len(table)),
               "figures": [os.path.basename(f) for f in figures], **(extra or {})}
    atomic_write_json(os.path.join(out_dir, "fits.json"), summary)
    atomic_write_text(os.path.join(out_dir, "summary.txt"), report + "\n")
    return {"fits": fits, "joint": joint, "slope": slope, "figures": figures, "errors": errors,
            "wall_s": wall, "table": table}


#: Joint fits: the paper uses one (nu, lambda) for D and xi, and one phi_J for everything.
JOINT_FITS = {
    "D+xi": {"share": ("phi_J", "nu", "lambda"), "observables": ("diffusion", "length")},
    "p+sigma": {"share": ("phi_J",), "observables": ("pressure", "stress")},
}


def fit_joint_table(table, spec, seed=0):
    """Joint collapse of several observables of an aggregated sweep table (shared parameters in ``spec``)."""
    from ..collapse import fit_joint_collapse
    observables = {}
    for obs in spec["observables"]:
        form, value, err, _names, rate_max = COLLAPSES[obs]
        data = _clean_table(table, value, err)
        observables[obs] = {"table": data, "observable": form, "value_col": value,
                            "error_col": err if err in data else None, "rate_max": rate_max}
    return fit_joint_collapse(observables, share=spec["share"], seed=seed,
                              params={"phi_J": phi_j_window(table)})


def joint_lines(joint, paper):
    """Report lines of the joint fits, each shared parameter beside the paper's value."""
    lines = []
    for name, fit in joint.items():
        lines.append(f"joint {name}: " + ", ".join(
            f"{p} = {_fmt_value(fit, p)} (paper {paper[p]:.4g})"
            for p in JOINT_FITS[name]["share"] if p in fit.values))
    return lines


def _fmt_err(err):
    return f"{err:.2g}" if err is not None and err == err else "?"


def _fmt_value(fit, name):
    """``value +- error``, or ``value (fixed)`` for a parameter the fit held fixed."""
    if not fit.vary.get(name, True):
        return f"{fit.values[name]:.4f} (fixed)"
    text = f"{fit.values[name]:.4f} +- {_fmt_err(fit.stderr.get(name))}"
    # an optimum on a bound has no meaningful curvature error: say so beside it
    return text + " [at bound]" if name in getattr(fit, "at_bound", ()) else text


def _clean_table(table, value_col, error_col):
    cols = ["phi", "rate", value_col] + ([error_col] if error_col in table else [])
    data = table[cols].dropna()
    return data[data[value_col] > 0]


def fit_collapse_table(table, form, value_col, error_col, rate_max=None, seed=0, fix=None):
    """Fit one collapse to an aggregated sweep table (thin wrapper of :func:`shearjam.collapse.fit_collapse`)."""
    from ..collapse import fit_collapse
    data = _clean_table(table, value_col, error_col)
    params = None if fix and "phi_J" in fix else {"phi_J": phi_j_window(table)}
    return fit_collapse(data, form, value_col=value_col,
                        error_col=error_col if error_col in data else None,
                        rate_max=rate_max, seed=seed, params=params, fix=fix)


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


def _param(fit, name):
    """(value, stderr) of a fitted parameter of a CollapseResult (None if it has no such parameter)."""
    if name not in fit.values:
        return None, None
    return float(fit.values[name]), fit.stderr.get(name)


def comparison_lines(fits, paper):
    """Table lines: each fitted parameter with its error beside the paper's value."""
    lines = ["collapse fits (ours +- 1 s.e.)            paper",
             "----------------------------------------------"]
    for obs, (form, _v, _e, names, _rmax) in COLLAPSES.items():
        fit = fits.get(obs)
        if fit is None:
            lines.append(f"{obs:10s}  (no fit)")
            continue
        for ours, theirs in [("phi_J", "phi_J")] + list(names.items()):
            value, err = _param(fit, ours)
            if value is None:
                continue
            err_text = _fmt_err(err)
            flag = "  (at a bound)" if ours in getattr(fit, "at_bound", ()) else ""
            lines.append(f"{obs:10s} {theirs:12s} {value:8.4f} +- {err_text:8s}  {paper[theirs]:.4g}{flag}")
    return lines
