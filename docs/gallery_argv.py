"""Command-line arguments sphinx-gallery gives each script of examples/.

A quick build (environment variable ``SHEARJAM_DOCS_QUICK=1``) runs every example in
its ``--quick`` form; outputs go under ``docs/_build/`` so the examples folder stays clean.
A module of its own (named in conf.py as a string) keeps the Sphinx configuration picklable.
"""

import os
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent


def quick_build():
    """True when ``SHEARJAM_DOCS_QUICK`` is set to anything but ``''`` or ``'0'``."""
    return os.environ.get("SHEARJAM_DOCS_QUICK", "") not in ("", "0")


def example_argv(gallery_conf, script_vars):
    """Arguments of one example: ``--out`` beside the build, ``--quick`` in a quick build."""
    name = Path(script_vars["src_file"]).stem
    out = DOCS / "_build" / ("gallery-out-quick" if quick_build() else "gallery-out") / name
    out.mkdir(parents=True, exist_ok=True)
    argv = ["--out", str(out)]
    if name == "tutorial":
        argv += ["--table", str(ROOT / "data" / "reference" / "results.csv")]
    return argv + (["--quick"] if quick_build() else [])
