"""``shearjam analyze FILE``: observables of a sheared trajectory file, in one pass.

Example::

    shearjam analyze dump.shear --rate 1e-3 --timestep 0.1 --observables msd,corr --json

prints one JSON object with ``D_over_rate``, ``D_over_rate_err``, ``xi``,
``xi_err``, ``n_frames``, ``n_particles`` (and ``pressure``... for ``stress``,
``mobile_fraction`` for ``mobile``).  Errors: one line on stderr, exit 2.
"""

import json
import math
import sys
import warnings

from ..errors import InputError

_OBSERVABLES = ("msd", "corr", "stress", "mobile")


def add_arguments(parser):
    """Arguments of ``shearjam analyze``."""
    parser.add_argument("file", help="trajectory file (LAMMPS text dump, HOOMD-blue GSD, extxyz, "
                                     "ASE .traj)")
    parser.add_argument("--rate", type=float, required=True, help="shear rate, 1/t0")
    parser.add_argument("--timestep", type=float, default=None,
                        help="time per LAMMPS step (LAMMPS dumps) or between frames (others), t0")
    parser.add_argument("--format", choices=("lammps-dump", "gsd", "extxyz", "traj"), default=None,
                        help="file format (default: from the file name)")
    parser.add_argument("--radii", default=None, metavar="TYPE=R,...",
                        help="disk radius per atom type, d0 (e.g. 1=0.4167,2=0.5833)")
    parser.add_argument("--data-file", default=None, metavar="FILE",
                        help="LAMMPS data file to take radii from (sphere diameters or "
                             "harmonic/cut Pair Coeffs)")
    parser.add_argument("--lammps-log", default=None, metavar="LOG",
                        help="LAMMPS log: p and sigma of each frame from its thermo row at the "
                             "frame's step")
    parser.add_argument("--log-columns", default=None, metavar="SPEC",
                        help="thermo columns of --lammps-log (default pressure=Press,"
                             "shear_stress=-Pxy; a leading - flips the sign)")
    parser.add_argument("--stress-columns", default=None, metavar="SPEC",
                        help="per-frame values holding p and sigma (GSD log entries, extxyz "
                             "keys, a dump column with one value per frame), same syntax")
    parser.add_argument("--observables", default="msd,corr",
                        help=f"comma-separated subset of {','.join(_OBSERVABLES)} (default msd,corr)")
    parser.add_argument("--velocities", choices=("total", "nonaffine"), default="total",
                        help="what the velocity columns hold (default total: u = rate*y is subtracted)")
    parser.add_argument("--discard-strain", type=float, default=1.0,
                        help="transient strain left out at the start (default 1)")
    parser.add_argument("--window", default="1,100",
                        help="strain window of the D/rate average, 'low,high' (default 1,100)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _accumulators(args, names):
    from .correlation import VelocityCorrelation
    from .mobile import MobileClusters
    from .msd import TransverseMSD
    from .stress import FlowCurve
    try:
        lo, hi = (float(v) for v in args.window.split(","))
    except ValueError:
        raise InputError(f"--window must be 'low,high', got {args.window!r}") from None
    common = dict(rate=args.rate, discard_strain=args.discard_strain)
    makers = {
        "msd": lambda: TransverseMSD(window=(lo, hi), **common),
        "corr": lambda: VelocityCorrelation(**common),
        "stress": lambda: FlowCurve(**common),
        "mobile": lambda: MobileClusters(**common),
    }
    return {name: makers[name]() for name in names}


def _one_line_warning(message, category, *_args, **_kwargs):
    print(f"shearjam analyze: warning: {message}", file=sys.stderr)


def run(args):
    """Run ``shearjam analyze``; returns the exit status."""
    from .reader_options import VelocityConventionWarning
    from .trajectory import accumulate, read_trajectory
    names = [n.strip() for n in args.observables.split(",") if n.strip()]
    unknown = sorted(set(names) - set(_OBSERVABLES))
    if unknown or not names:
        raise InputError(f"unknown observables {unknown}; choose from {','.join(_OBSERVABLES)}")
    if not args.rate > 0:
        raise InputError("--rate must be positive")
    accs = _accumulators(args, names)
    traj = read_trajectory(args.file, format=args.format, timestep=args.timestep, rate=args.rate,
                           velocities=args.velocities, radii=args.radii, data_file=args.data_file,
                           lammps_log=args.lammps_log, log_columns=args.log_columns,
                           stress_columns=args.stress_columns)
    with warnings.catch_warnings():
        # a warning is one line on stderr, like the errors
        warnings.simplefilter("always", VelocityConventionWarning)
        warnings.showwarning = _one_line_warning
        n_frames = accumulate(traj, *accs.values())
    n_particles = traj.n_particles
    if n_frames == 0:
        raise InputError(f"{args.file}: no frames")
    out = {"file": args.file, "rate": args.rate, "n_frames": n_frames, "n_particles": n_particles}
    for name, acc in accs.items():
        res = acc.result()
        out.update(res.scalars())
        if name == "msd":
            out["msd_window_used"] = list(res.window_used)
            out["msd_n_blocks"] = res.n_blocks
    out = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}
    if args.json:
        print(json.dumps(out))
    else:
        for key, value in out.items():
            print(f"{key:>22s}  {value}")
    return 0
