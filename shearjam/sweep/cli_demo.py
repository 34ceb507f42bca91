"""``shearjam demo [--out demo-out] [--quick]``: the main job.

A small real sweep (N = 1024, 8 phi around phi_J, rates 1e-4 to 1e-1), the
collapse fits of D, xi, p and sigma printed beside the paper's values, the
D/rate ~ xi slope, and every figure of the paper in ``OUT/figures``.
Rerunning reuses finished scenes.
"""

from .demo import run_demo


def add_arguments(parser):
    """Add the options of ``shearjam demo`` to ``parser``."""
    parser.add_argument("--out", default="demo-out", help="output folder (default: demo-out)")
    parser.add_argument("--quick", action="store_true", help="a tiny sweep (under a minute), for tests")
    parser.add_argument("--workers", type=int, default=None, help="parallel scenes (default: min(2, CPUs))")
    parser.add_argument("--seed", type=int, default=0, help="seed of the collapse fits' global search")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    parser.add_argument("--from-sweep", metavar="DIR", default=None,
                        help="skip the demo sweep: fit and draw the figures of an existing sweep folder "
                             "(e.g. data/reference) into --out")


def run(args):
    """Run the demo; return the exit status."""
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.from_sweep:
        from .demo import analyse_sweep
        analyse_sweep(args.from_sweep, args.out, seed=args.seed)
        return 0
    run_demo(args.out, quick=args.quick, workers=args.workers, progress=not args.no_progress,
             seed=args.seed)
    return 0
