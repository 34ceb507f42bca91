"""``shearjam run SCENE.toml --out DIR``: run one scene, resumably.

Parameters may come from a scene file, from flags, or both (flags win)::

    shearjam run scene.toml --out runs/phi0.84
    shearjam run --n 512 --phi 0.84 --rate 1e-3 --production-strain 5 --out runs/x
    shearjam run scene.toml --out runs/y --target-error 0.03   # stop at 3 % relative errors
    shearjam run scene.toml --out runs/z --target-error D_over_rate=0.03,pressure=0.01
    shearjam run scene.toml --out runs/w --target-error 0.01 --pilot runs/pilot   # pooled with a pilot
"""

import sys
from dataclasses import fields

from ..errors import OutputError, ShearjamError
from .scene import Scene, load_toml


def add_arguments(parser):
    """Add the options of ``shearjam run`` to ``parser``."""
    parser.add_argument("scene", nargs="?", help="scene file (TOML); flags override its values")
    parser.add_argument("--out", required=True, help="output folder (created; a rerun resumes)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    parser.add_argument("--target-error", metavar="REL",
                        help="end production once every error-carrying scalar's relative error is at most "
                             "REL, or per scalar: NAME=REL,NAME=REL (e.g. D_over_rate=0.03,pressure=0.01); "
                             "checked at checkpoints; at most production_strain")
    parser.add_argument("--pilot", metavar="DIR", nargs="+",
                        help="with --target-error: finished pilot run(s) of the same state point; the stop "
                             "uses the error law pooled over pilots and run (the one their prediction uses)")
    add_scene_flags(parser)


def parse_target_error(text):
    """``'0.03'`` -> 0.03; ``'D_over_rate=0.03,pressure=0.01'`` -> ``{name: 0.03, ...}``.

    Raises
    ------
    ValueError
        One line naming the bad part (the CLI prints it and exits with 2).
    """
    import math

    def number(value, what):
        try:
            rel = float(value)
        except ValueError:
            rel = float("nan")
        if not (math.isfinite(rel) and rel > 0):
            raise ValueError(f"{what} must be a positive relative error, got {value!r}")
        return rel

    text = text.strip()
    if "=" not in text:
        return number(text, "--target-error")
    out = {}
    for part in text.split(","):
        name, sep, value = part.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"--target-error wants NAME=REL pairs separated by commas, got {part!r}")
        if name in out:
            raise ValueError(f"--target-error names {name} twice")
        out[name] = number(value.strip(), f"--target-error {name}")
    return out


def add_scene_flags(parser):
    """One ``--flag`` per :class:`Scene` parameter (e.g. ``--production-strain``)."""
    group = parser.add_argument_group("scene parameters (override the file)")
    for f in fields(Scene):
        flag = "--" + f.name.replace("_", "-")
        if f.name == "observables":
            group.add_argument(flag, dest=f"scene_{f.name}", metavar="LIST",
                               help="comma-separated registered observables (built in: msd,corr,stress,mobile)")
        else:
            kind = f.type if f.type in (int, float) else float
            group.add_argument(flag, dest=f"scene_{f.name}", type=kind, metavar=kind.__name__.upper())


def scene_from_args(args):
    """The scene described by ``args.scene`` (a TOML file) and the scene flags."""
    data = dict(load_toml(args.scene)) if args.scene else {}
    for f in fields(Scene):
        value = getattr(args, f"scene_{f.name}", None)
        if value is not None:
            data[f.name] = value
    return Scene.from_dict(data, source=args.scene or "command line")


def run(args):
    """Run the scene; return the exit status (130 after Ctrl-C, with how to resume)."""
    from .runner import run_scene, check_stability
    target = getattr(args, "target_error", None)
    target = parse_target_error(target) if target is not None else None
    scene = scene_from_args(args)
    check_stability(scene)
    try:
        result = run_scene(scene, args.out, progress=not args.no_progress, target_error=target,
                           pilot=getattr(args, "pilot", None))
    except KeyboardInterrupt:
        print(f"shearjam run: interrupted; run the same command again to resume {args.out} from its "
              "last checkpoint", file=sys.stderr)
        return 130
    except OSError as exc:
        if isinstance(exc, (ShearjamError, FileNotFoundError)):
            raise
        raise as_output_error(exc) from None
    obs = result.get("observables", {})
    summary = ", ".join(f"{k}={v:.4g}" for k, v in obs.items() if isinstance(v, float))
    print(f"{scene.name}: {summary or 'done'} -> {args.out}")
    return 0


def as_output_error(exc):
    """An OSError the file helpers did not already turn into one line, as an OutputError."""
    where = f"{exc.filename}: " if exc.filename else ""
    return OutputError(f"{where}{exc.strerror or exc}")
