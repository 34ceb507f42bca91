"""``shearjam sweep SWEEP.toml --out DIR [--workers N] [--scheduler ADDRESS|local]``.

Runs the phi x rate (x seed) grid of a sweep file (see :mod:`shearjam.sweep.sweep`),
skipping finished scenes and resuming partial ones, and writes ``DIR/results.csv``.
"""

import os

from .sweep import Sweep, run_sweep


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
    table = run_sweep(sweep, args.out, workers=args.workers, scheduler=args.scheduler,
                      progress=not args.no_progress)
    print(f"{len(table)} of {len(scenes)} scenes finished -> {os.path.join(args.out, 'results.csv')}")
    return 0
