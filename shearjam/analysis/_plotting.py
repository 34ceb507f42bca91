"""Matplotlib helpers: axes on demand (the backend is chosen by :mod:`shearjam._plotting`)."""


def axes(ax=None):
    """Return ``ax`` or a new axes (Agg backend when no display is available)."""
    if ax is not None:
        return ax
    from .._plotting import pyplot
    _, ax = pyplot().subplots()
    return ax
