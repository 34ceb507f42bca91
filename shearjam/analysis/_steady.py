"""The strain axis of a frame stream and the steady-state cut, shared by the accumulators."""

import numpy as np

from ..errors import InputError


class StrainAxis:
    """Strain of each frame and whether it is past the transient.

    ``rate * time`` when a rate is given and frames carry times, else the
    frames' accumulated strain.  (Not the other way round: the strain a text
    dump's tilt history gives is only as precise as the dump's digits, which
    can break the MSD's equal-spacing check where ``rate * time`` is exact.)
    The first ``discard_strain`` (relative to the first frame seen) is
    transient.  Frames without a time get
    ``time = index * timestep`` when ``timestep`` (t0 between frames) is given.
    When frames carry neither, and ``discard_strain`` is 0, the strain is NaN.
    """

    def __init__(self, rate=None, discard_strain=1.0, timestep=None):
        if rate is not None and not rate > 0:
            raise InputError("rate must be positive")
        self.rate = rate
        self.discard_strain = float(discard_strain)
        self.start = None
        self.timestep = timestep
        self._seen = 0

    def value(self, frame):
        """Strain of ``frame`` (counts it as seen)."""
        return self._value(frame.strain, frame.time)

    def _value(self, strain, time):
        if not np.isfinite(time) and self.timestep is not None:
            time = self._seen * self.timestep
        self._seen += 1
        if self.rate is not None and np.isfinite(time):
            return self.rate * time
        if np.isfinite(strain):
            return float(strain)
        if self.discard_strain == 0:
            return float("nan")
        raise InputError("frames carry neither time (with rate=) nor accumulated strain; "
                         "give rate= and timestep=, or discard_strain=0")

    def steady(self, frame):
        """Return ``(is_steady, strain)`` for this frame."""
        return self._steady(self.value(frame))

    def _steady(self, g):
        if self.start is None:
            self.start = g
        if not np.isfinite(g):
            return True, g
        return g - self.start >= self.discard_strain - 1e-12, g

    def steady_many(self, strain, time):
        """Vectorised :meth:`steady` over samples: ``(mask, strain)`` arrays.

        ``strain`` and ``time`` are one value per sample (a batch recorded by
        the driver), in time order.
        """
        strain = np.asarray(strain, dtype=float)
        time = np.asarray(time, dtype=float)
        if strain.size == 0:
            return np.zeros(0, bool), strain
        if self.rate is not None and np.all(np.isfinite(time)):
            self._seen += strain.size
            g = self.rate * time
        elif self.rate is None and np.all(np.isfinite(strain)):
            self._seen += strain.size
            g = strain.copy()
        else:
            g = np.array([self._value(s, t) for s, t in zip(strain, time)])
        if self.start is None:
            self.start = float(g[0])
        with np.errstate(invalid="ignore"):
            mask = ~np.isfinite(g) | (g - self.start >= self.discard_strain - 1e-12)
        return mask, g
