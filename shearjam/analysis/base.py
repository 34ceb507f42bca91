"""The base class of the on-the-fly accumulators (in the spirit of MDAnalysis's AnalysisBase).

Every accumulator of :mod:`shearjam.analysis` consumes :class:`~shearjam.frame.Frame`
objects one at a time (``update``) and, when the observable is cheap and
frequent, batches of samples recorded inside the driver's compiled loop
(``update_batch``).  What they all repeat lives here:

- the strain of each frame (:class:`~shearjam.analysis._steady.StrainAxis`:
  ``frame.strain``, taken from the frame, never recomputed as rate * time;
  ``rate * time`` only for frames that carry no strain);
- the steady-state cut (the first ``discard_strain`` is left out);
- the check that the frame carries the fields the observable reads
  (``requires``), with a one-line error naming the missing field.

A subclass sets ``requires`` (frame field names), implements
``_consume(frame, strain)`` and ``result()``, and, to take driver-recorded
batches, sets ``record_kind`` (and, for a kind with options, ``record_options(box)``)
and implements ``_consume_batch(batch, mask, strain)``.
"""

import numpy as np

from ..errors import InputError
from . import convergence
from ._steady import StrainAxis

__all__ = ["Accumulator"]


class Accumulator:
    """Base of the accumulators: strain axis, steady-state cut, field checks.

    Parameters
    ----------
    rate : float, optional
        Shear rate, 1/t0 (strain = rate * time for frames that carry a time
        but no strain).
    discard_strain : float
        Strain at the start (relative to the first frame seen) left out as
        transient, default 1.
    timestep : float, optional
        Time between frames (t0), for frames that carry no time.

    Attributes
    ----------
    requires : frozenset of str
        The optional frame fields :meth:`update` reads; a source fills only these.
    record_kind : str or None
        The driver's compiled record (``OverdampedShear.record(kind, ...)``)
        whose batches :meth:`update_batch` takes, or None when the observable
        needs whole frames.
    """

    requires = frozenset()
    record_kind = None

    def __init__(self, rate=None, *, discard_strain=1.0, timestep=None):
        self.rate = rate
        self._axis = StrainAxis(rate, discard_strain, timestep)
        self._convergence = convergence.new_log()

    def record_options(self, box):
        """Options of the driver's ``record(record_kind, ...)`` for a cell ``box`` (Lx, Ly, xy); none here."""
        return {}

    def update(self, frame):
        """Consume one frame (frames in increasing time)."""
        steady, g = self._axis.steady(frame)
        if not steady:
            return
        self._check_fields(frame)
        self._consume(frame, g)
        self._log_convergence(g)

    def update_batch(self, batch):
        """Consume a batch of samples recorded by the driver (``batch.steps``, ``.strain``, ``.time``, ...).

        Equivalent to :meth:`update` on the frames at those steps, without
        building them.
        """
        if self.record_kind is None:
            raise InputError(f"{type(self).__name__} takes whole frames, not recorded batches")
        mask, g = self._axis.steady_many(batch.strain, batch.time)
        rows = np.flatnonzero(mask)
        g = np.asarray(g, dtype=float)
        log = self.__dict__.setdefault("_convergence", convergence.new_log())
        if rows.size and log["start"] is None:
            log["start"] = float(g[rows[0]])     # the first steady sample, as update() has it
        lo = 0
        split = True
        while lo < rows.size:
            # up to the sample at which a convergence record is due, as update() frame by frame
            # takes it, so that the records do not depend on how the samples were batched
            due = self._record_due(g[rows[lo:]]) if split else None
            hi = rows.size if due is None else lo + due + 1
            if lo == 0 and hi == rows.size:
                part = mask
            else:
                part = np.zeros_like(mask)
                part[rows[lo:hi]] = True
            before = log["next"]
            self._consume_batch(batch, part, g)
            self._log_convergence(float(np.max(g[rows[lo:hi]])))
            # a record too early for a result is tried again at the next call, not per sample
            split = log["next"] != before
            lo = hi

    def _record_due(self, g):
        """Index into the steady strains ``g`` of the first sample at which a record is due, or None."""
        log = self._convergence
        if g.size == 0 or log["start"] is None:
            return None
        start = log["start"]
        with np.errstate(invalid="ignore"):
            due = np.flatnonzero(np.isfinite(g) & (g - start >= log["next"] - 1e-12))
        return int(due[0]) if due.size else None

    def _log_convergence(self, strain):
        """Record (strain, wall seconds, estimates, errors, n_eff) at doubling steady strains."""
        log = self.__dict__.setdefault("_convergence", convergence.new_log())
        if convergence.tick(log, strain):
            # a record stores only the scalars: skip building the result's own convergence table
            self._recording = True
            try:
                scalars = self._record_scalars()
            except InputError:          # too early for a result (e.g. one frame)
                return
            finally:
                self._recording = False
            convergence.record(log, strain, scalars)

    def _record_scalars(self):
        """The scalars a convergence record stores (``X``, ``X_err``, ``X_n_eff``), equal to the result's.

        ``result().scalars()`` here; a subclass whose full result costs much
        more than those scalars computes just them.
        """
        return self.result().scalars()

    def _with_convergence(self, res):
        """Attach the convergence table (records plus the current result) to ``res``."""
        if not self.__dict__.get("_recording", False):
            res.convergence = convergence.table(self.__dict__.get("_convergence"), res.scalars())
        return res

    def _check_fields(self, frame):
        for name in sorted(self.requires):
            if getattr(frame, name) is None:
                raise InputError(f"{type(self).__name__} needs frame {name}: {self._missing_hint(name)}")

    def _missing_hint(self, name):
        """How to get the missing field ``name`` (one clause, for the error)."""
        return "pass frames through read_trajectory() or a driver that fills it"

    def _consume(self, frame, strain):  # pragma: no cover - abstract
        raise NotImplementedError

    def _consume_batch(self, batch, mask, strain):  # pragma: no cover - abstract
        raise NotImplementedError

