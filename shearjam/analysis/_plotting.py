"""Matplotlib helpers: Agg backend when there is no display, axes on demand."""

import os


def axes(ax=None):
    """Return ``ax`` or a new axes (Agg backend when no display is available)."""
    if ax is not None:
        return ax
    import matplotlib
    if not os.environ.get("DISPLAY") and matplotlib.get_backend().lower() not in ("agg", "pdf", "svg"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    _, ax = plt.subplots()
    return ax
