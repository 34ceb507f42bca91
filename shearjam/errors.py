"""Exceptions raised by shearjam.

Every error a user can cause by bad input derives from :class:`ShearjamError`,
so a command-line front end can turn it into a one-line message and exit
code 2 instead of a traceback.
"""


class ShearjamError(Exception):
    """Base class of all shearjam errors caused by input or numerics."""


class InputError(ShearjamError, ValueError):
    """An argument, table, scene file or parameter is impossible or missing."""


class TrajectoryError(ShearjamError):
    """A trajectory file is corrupt, truncated or inconsistent.

    Attributes
    ----------
    frame : int or None
        Index (0-based) of the frame at which reading failed, if known.
    """

    def __init__(self, message, frame=None):
        super().__init__(message)
        self.frame = frame


class NumericalInstabilityError(ShearjamError):
    """The integration became unstable (time step too large, NaN, runaway overlap).

    Attributes
    ----------
    step : int or None
        Driver step at which the instability was detected.
    cause : str
        Short description of what was detected.
    stable_dt : float or None
        A time step (units of t0 = eta/k) expected to be stable, if one can be given.
    """

    def __init__(self, message, step=None, cause="", stable_dt=None):
        super().__init__(message)
        self.step = step
        self.cause = cause
        self.stable_dt = stable_dt


class OutputError(ShearjamError, OSError):
    """A file cannot be written: read-only folder or file system, full disk, no permission."""


class ShearjamWarning(UserWarning):
    """Base class of the warnings shearjam issues about a run's accuracy or convergence."""


class AccuracyWarning(ShearjamWarning):
    """A run proceeds but its results may miss their stated accuracy.

    Issued by :class:`~shearjam.simulate.OverdampedShear` when the strain per
    step ``rate * dt`` or the largest non-affine displacement per step
    exceeds its accuracy limit, beyond which the mean pressure and shear
    stress are biased more than dt itself biases them (measured in
    ``docs/simulate.md``, "Time-step accuracy").
    """


class ConvergenceWarning(ShearjamWarning):
    """An iterative procedure (the relaxation of a packing) stopped at its step cap."""
