"""The ``shearjam`` command: a thin dispatcher to each part's own CLI.

Each sub-command lives with its part (``shearjam/<part>/cli.py``) and exposes
``add_arguments(parser)`` and ``run(args) -> int``.  Errors derived from
:class:`shearjam.errors.ShearjamError` (and ``ValueError`` raised on bad input)
become one line on stderr and exit status 2, never a traceback.  Warnings of
shearjam's own (:class:`shearjam.errors.ShearjamWarning`) are one line each
too, ``shearjam COMMAND: warning: ...``; other libraries' warnings keep
Python's format.
"""

import argparse
import importlib
import sys
import warnings

# sub-command -> (module, one-line help); imported only when used.
_COMMANDS = {
    "run": ("shearjam.sweep.cli_run", "run one scene (TOML) and write its results"),
    "sweep": ("shearjam.sweep.cli_sweep", "run a phi x rate grid of scenes in parallel, resumably"),
    "export-lammps": ("shearjam.sweep.cli_export", "write a LAMMPS deck that runs a scene"),
    "demo": ("shearjam.sweep.cli_demo", "the main job: small sweep, collapse fits and the paper's figures"),
    "analyze": ("shearjam.analysis.cli", "analyse a sheared trajectory (LAMMPS dump, extxyz, traj)"),
    "collapse": ("shearjam.collapse.cli", "fit a two-branch scaling collapse to a table"),
}


def _build_parser(command=None):
    from ._version import __version__
    parser = argparse.ArgumentParser(
        prog="shearjam",
        description="Soft athermal disks under shear near jamming: simulate, analyse, fit scaling collapses.")
    parser.add_argument("--version", action="version", version=f"shearjam {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_) in _COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name == command:
            importlib.import_module(module).add_arguments(p)
    return parser


def main(argv=None):
    """Entry point of the ``shearjam`` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    if command not in _COMMANDS:
        command = None
    parser = _build_parser(command)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    from .errors import ShearjamError, ShearjamWarning
    default_show = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, ShearjamWarning):
            print(f"shearjam {args.command}: warning: {message}", file=sys.stderr)
        else:
            default_show(message, category, filename, lineno, file, line)

    try:
        with warnings.catch_warnings():
            warnings.showwarning = show
            return int(importlib.import_module(_COMMANDS[args.command][0]).run(args) or 0)
    except (ShearjamError, ValueError, FileNotFoundError) as exc:
        print(f"shearjam {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"shearjam {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
