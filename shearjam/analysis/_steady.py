"""The strain axis of a frame stream and the steady-state cut, shared by the accumulators."""

import numpy as np

from ..errors import InputError


class StrainAxis:
    """Strain of each frame and whether it is past the transient.

    The frame's accumulated strain when it carries one (the driver's
    accumulated strain; a dump's tilt history, followed across flips), never
    recomputed from the time; else ``rate * time`` when a rate is given and
    frames carry times.  (The strain of a text dump is only as precise as its
    digits, ~1e-10 for LAMMPS's tilt: far inside the MSD's frame-to-frame
    spacing tolerance of 1e-3 of a spacing.)  The first ``discard_strain``
    (relative to the first frame seen) is transient.  Frames without a time
    get ``time = index * timestep`` when ``timestep`` (t0 between frames) is
    given.  When frames carry neither, and ``discard_strain`` is 0, the
    strain is NaN.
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
        if np.isfinite(strain):
            return float(strain)
        if self.rate is not None and np.isfinite(time):
            return self.rate * time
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
        if np.all(np.isfinite(strain)):
            self._seen += strain.size
            g = strain.copy()
        elif self.rate is not None and not np.any(np.isfinite(strain)) and np.all(np.isfinite(time)):
            self._seen += strain.size
            g = self.rate * time
        else:
            g = np.array([self._value(s, t) for s, t in zip(strain, time)])
        if self.start is None:
            self.start = float(g[0])
        with np.errstate(invalid="ignore"):
            mask = ~np.isfinite(g) | (g - self.start >= self.discard_strain - 1e-12)
        return mask, g
