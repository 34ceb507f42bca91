"""``shearjam sweep SWEEP.toml --out DIR [--workers N] [--scheduler ADDRESS|local]``.

Runs the phi x rate (x seed) grid of a sweep file (see :mod:`shearjam.sweep.sweep`),
skipping finished scenes and resuming partial ones, and writes ``DIR/results.csv``.
Ctrl-C (exit 130) or SIGTERM (exit 143) stops the workers at once, writes
``results.csv`` for the finished scenes and says how to resume.
"""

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
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def run(args):
    """Run the sweep; return the exit status."""
    sweep = Sweep.from_toml(args.sweep)
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.estimate:
        table = sweep.cost_table(args.ns_per_particle_step)
        print(table.to_string(index=False))
        print(f"total: {table.steps.sum():.4g} steps, {table.seconds_one_core.sum() / 3600:.3g} core-hours "
              f"at {args.ns_per_particle_step} ns per particle-step")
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
                          progress=not args.no_progress)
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
