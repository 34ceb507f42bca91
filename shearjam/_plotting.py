"""The one place that picks the matplotlib backend (every part of shearjam plots through it)."""

import os

#: Backends that draw into files only (never open a window).
_FILE_BACKENDS = ("agg", "pdf", "svg", "ps", "cairo", "pgf", "template")


def pyplot(files_only=False):
    """``matplotlib.pyplot``, with the Agg backend when no window can (or should) be opened.

    Parameters
    ----------
    files_only : bool
        The caller only saves figures to files (a command-line tool): use Agg
        even when a display is available.  Otherwise Agg is chosen only when
        there is no display (``DISPLAY`` unset), so interactive sessions keep
        their backend.  A file backend the user chose is always kept.
    """
    import matplotlib
    if ((files_only or not os.environ.get("DISPLAY"))
            and matplotlib.get_backend().lower() not in _FILE_BACKENDS):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt
