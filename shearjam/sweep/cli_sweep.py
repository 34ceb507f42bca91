"""``shearjam sweep SWEEP.toml --out DIR [--workers N] [--scheduler ADDRESS|local]``.

Runs the phi x rate (x seed) grid of a sweep file (see :mod:`shearjam.sweep.sweep`),
skipping finished scenes and resuming partial ones, and writes ``DIR/results.csv``.
Ctrl-C (exit 130) or SIGTERM (exit 143) stops the workers at once, writes
``results.csv`` for the finished scenes and says how to resume.
"""

import json
import os
import signal
import sys

from ..errors import ShearjamError
from .sweep import Sweep, SweepInterrupted, run_sweep


def add_arguments(parser):
    """Add the options of ``shearjam sweep`` to ``parser``."""
    parser.add_argument("sweep", help="sweep file (TOML)")
    parser.add_argument("--out", required=True, help="output folder (a rerun skips finished scenes)")
    parser.add_argument("--workers", type=int, default=1,
                        help="scenes run at once (local processes, or LocalCluster workers)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS|local",
                        help="run on Dask: 'local' for a LocalCluster, or a scheduler address "
                             "(tcp://host:8786)")
    parser.add_argument("--estimate", action="store_true",
                        help="print the cost of each scene (steps, seconds at 20 ns/particle-step) and exit")
    parser.add_argument("--ns-per-particle-step", type=float, default=20.0,
                        help="simulator speed assumed by --estimate")
    parser.add_argument("--target-error", type=float, metavar="REL",
                        help="with --estimate: predict each scene's production strain and core-hours to "
                             "reach this relative error from the convergence.csv of pilot runs")
    parser.add_argument("--pilot", metavar="DIR",
                        help="folder of pilot scene runs for --target-error (default: --out)")
    parser.add_argument("--order", choices=("longest", "shortest"), default="longest",
                        help="start the longest scenes first (default: short tail) or the shortest "
                             "(most scenes finished per hour, for a campaign over several sessions)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def run(args):
    """Run the sweep; return the exit status."""
    sweep = Sweep.from_toml(args.sweep)
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.target_error is not None and not args.estimate:
        raise ValueError("--target-error needs --estimate (shearjam run --target-error stops one scene)")
    if args.estimate and (args.target_error is not None or (sweep.target_error and args.pilot)):
        return _estimate_target(sweep, args)
    if args.estimate:
        table = sweep.cost_table(args.ns_per_particle_step)
        print(table.to_string(index=False))
        print(f"total: {table.steps.sum():.4g} steps, {table.seconds_one_core.sum() / 3600:.3g} core-hours "
              f"at {args.ns_per_particle_step} ns per particle-step (every scene to its production_strain)")
        if sweep.target_error:
            print(f"[target_error] {_targets_text(sweep.target_error)}: add --pilot DIR (folder of pilot "
                  "runs) to plan each scene's strain from them")
        return 0
    from .runner import check_stability
    scenes = sweep.scenes()
    for scene in scenes:
        check_stability(scene)
    signals = []

    def on_sigterm(signum, frame):
        signals.append(signum)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # the first one is being handled
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        table = run_sweep(sweep, args.out, workers=args.workers, scheduler=args.scheduler,
                          progress=not args.no_progress, order=args.order)
    except SweepInterrupted as exc:
        how = "terminated (SIGTERM)" if signals else "interrupted"
        written = (f"results.csv not written ({exc.note})" if exc.note
                   else f"their results are in {exc.results_path}")
        print(f"shearjam sweep: {how}: {exc.finished} of {exc.total} scenes finished, {written}; run the "
              "same command again to resume", file=sys.stderr)
        return 128 + signal.SIGTERM if signals else 130
    except OSError as exc:
        if isinstance(exc, (ShearjamError, FileNotFoundError)):
            raise
        from .cli_run import as_output_error
        raise as_output_error(exc) from None
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(f"{len(table)} of {len(scenes)} scenes finished -> {os.path.join(args.out, 'results.csv')}")
    return 0


def _targets_text(targets):
    return ", ".join(f"{k} {100 * v:g}%" for k, v in targets.items())


def planned_strain(convergence, targets, scalars=None):
    """Steady strain at which each targeted scalar reaches its relative error, from a pilot's records.

    Parameters
    ----------
    convergence : pandas.DataFrame
        A pilot scene's ``convergence.csv``.
    targets : float or dict
        One relative error for every scalar, or ``{scalar: relative error}``.
    scalars : dict, optional
        The pilot's result scalars (``result.json`` ``observables``): their
        ``X_err`` and ``X_ci95`` give the degrees of freedom of each error and
        so the 68 % interval of each predicted strain (``strain_lo68``,
        ``strain_hi68``; :func:`shearjam.analysis.convergence.strain_interval`).

    Returns
    -------
    dict
        ``strain`` (the largest over the targeted scalars), ``limiting``,
        ``per_observable`` ({scalar: strain}) and ``seconds_per_strain``
        (:func:`shearjam.analysis.convergence.predict_strain`, whose
        ``rel_err = A / sqrt(strain)`` law gives strain = (A / target)^2).
    """
    from ..analysis.convergence import pilot_amplitudes, predict_strain
    dof = None
    if scalars is not None:
        dof = {name: law["dof"] for name, law in pilot_amplitudes(convergence, scalars).items()}
    return predict_strain(convergence, targets, dof=dof)


def _estimate_target(sweep, args):
    """Print each scene's planned production strain and core-hours to reach the target errors.

    Targets: ``--target-error`` (one for every scalar) or the sweep file's
    ``[target_error]`` table.  ``strain``/``core_hours``: the production
    needed, at the pilot's wall seconds per strain; ``planned_strain`` /
    ``planned_core_hours``: capped at the scene's ``production_strain``, with
    the warm-up counted (what the sweep will actually run).
    """
    import numpy as np
    import pandas as pd
    targets = args.target_error if args.target_error is not None else sweep.target_error
    if not isinstance(targets, dict) and not targets > 0:
        raise ValueError(f"--target-error must be positive, got {targets}")
    pilot = args.pilot or args.out
    rows = []
    for scene in sweep.scenes():
        path = os.path.join(pilot, scene.name, "convergence.csv")
        row = {"scene": scene.name, "phi": scene.phi, "rate": scene.rate, "seed": scene.seed}
        result_path = os.path.join(pilot, scene.name, "result.json")
        if os.path.exists(path):
            scalars = None
            if os.path.exists(result_path):
                with open(result_path) as fh:
                    scalars = json.load(fh).get("observables", {})
            pred = planned_strain(pd.read_csv(path), targets, scalars)
            planned = min(pred["strain"], scene.production_strain)
            per_strain = pred["seconds_per_strain"] / 3600
            lo, hi = pred.get("strain_lo68", np.nan), pred.get("strain_hi68", np.nan)
            row.update(strain=pred["strain"], strain_lo68=lo, strain_hi68=hi, limiting=pred["limiting"],
                       core_hours=pred["strain"] * per_strain, core_hours_lo68=lo * per_strain,
                       core_hours_hi68=hi * per_strain, planned_strain=planned,
                       planned_core_hours=(planned + scene.warmup_strain) * per_strain)
        else:
            row.update(strain=np.nan, strain_lo68=np.nan, strain_hi68=np.nan, limiting="no pilot",
                       core_hours=np.nan, core_hours_lo68=np.nan, core_hours_hi68=np.nan,
                       planned_strain=np.nan, planned_core_hours=np.nan)
        rows.append(row)
    table = pd.DataFrame(rows)
    print(table.to_string(index=False))
    missing = int(table.core_hours.isna().sum())
    what = (f"a relative error of {targets:g}" if not isinstance(targets, dict)
            else f"the target errors ({_targets_text(targets)})")
    print(f"total: {table.core_hours.sum():.3g} core-hours of production to reach {what} (pilot runs in "
          f"{pilot}; {missing} scene(s) without a pilot record); planned, with each scene's strain capped at "
          f"its production_strain and the warm-up counted: {table.planned_core_hours.sum():.3g} core-hours")
    with_interval = table.core_hours_lo68.notna()
    if with_interval.any():
        # summing the bounds treats the scenes' errors as fully correlated: wider than the truth
        print(f"68 % interval of the production total (pilots with a result.json, {int(with_interval.sum())} "
              f"scene(s); per-scene bounds summed, an upper bound on the spread): "
              f"{table.core_hours_lo68[with_interval].sum():.3g} - {table.core_hours_hi68[with_interval].sum():.3g} "
              f"core-hours, against {table.core_hours[with_interval].sum():.3g}")
    return 0
