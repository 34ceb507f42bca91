"""Which code made a result: the git commit of the checkout this package runs from."""

import functools
import os
import subprocess

__all__ = ["code_revision"]


@functools.lru_cache(maxsize=None)
def code_revision():
    """Short git commit of the checkout holding this package, with '+dirty' if its code has edits.

    Returns ``"unknown"`` when the package does not run from a git checkout
    (an installed copy: then the version number is the provenance) or git is
    missing.  Cached: the code of a running process does not change.
    """
    package = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(package)
    try:
        top = subprocess.run(["git", "-C", root, "rev-parse", "--show-toplevel"], capture_output=True,
                             text=True, check=True).stdout.strip()
        # an installed copy inside some other repository (a venv in a clone) is not that repository's code
        if os.path.realpath(top) != os.path.realpath(root):
            return "unknown"
        head = subprocess.run(["git", "-C", root, "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", root, "status", "--porcelain", "--", "shearjam"],
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")
