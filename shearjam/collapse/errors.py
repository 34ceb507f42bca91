"""The one exception type of :mod:`shearjam.collapse`.

The collapse library imports nothing else of shearjam (users bring tables
from experiments or other codes), so it defines its own error.  It derives
from :class:`ValueError`, which the ``shearjam`` command turns into a one-line
message and exit status 2.
"""


class CollapseInputError(ValueError):
    """A table, column, window or parameter given to a collapse fit is unusable."""
