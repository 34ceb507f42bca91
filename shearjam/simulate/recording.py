"""Samples recorded inside the compiled step loop (:meth:`OverdampedShear.record`).

A :class:`Recorder` is one ``record(kind, interval, callback, batch=...)``
registration; the :class:`Recordings` of a driver owns the recorders, the
buffers the compiled loop writes into (:func:`._kernels.run_steps`) and the
rows waiting to be delivered.  Rows go to each recorder's callback as a
:class:`RecordBatch` when ``batch`` of them are there, and whenever the
driver flushes (before a Python observer runs, at the end of a run, in
``state_dict()``).
"""

import numbers

import numpy as np

from ..errors import InputError
from ..system import stress_from_virial
from . import _kernels as K

#: What ``OverdampedShear.record`` can sample, and the kernel's code for it.
RECORD_KINDS = {"stress": K.REC_STRESS, "nonaffine_displacement": K.REC_DISPLACEMENT}

#: At most this many bytes in the compiled loop's displacement buffer
#: (rows are N x 2 float64); larger batches are assembled in Python.
_DISPLACEMENT_BUFFER_BYTES = 1 << 25

#: Recorders per driver at most (each is one bit of a row's int64 mask).
_MAX_RECORDERS = 62


class RecordBatch:
    """A batch of samples handed to a recorder's callback.

    Attributes
    ----------
    kind : str
        ``"stress"`` or ``"nonaffine_displacement"``.
    steps : numpy.ndarray
        Driver steps of the samples, int64 (B,).
    strain : numpy.ndarray
        Accumulated shear strain at those steps (B,).
    time : numpy.ndarray
        Time since step 0, t0 (B,).
    pressure, shear_stress : numpy.ndarray
        ``kind == "stress"`` only: virial pressure p = (tau_xx + tau_yy)/2 and
        shear stress sigma = -tau_xy, k/d0 (B,), as ``frame()`` gives them.
    values : numpy.ndarray
        ``kind == "nonaffine_displacement"`` only: (B, N, 2), d0, rows in the
        atoms' order (as ``frame().nonaffine_displacement``).
    """

    def __init__(self, kind, steps, strain, time, **arrays):
        self.kind = kind
        self.steps = steps
        self.strain = strain
        self.time = time
        self._arrays = arrays
        for name, a in arrays.items():
            setattr(self, name, a)

    def __len__(self):
        return int(self.steps.shape[0])

    def to_dict(self):
        """Plain dict of the arrays (and ``kind``)."""
        return {"kind": self.kind, "steps": self.steps, "strain": self.strain, "time": self.time,
                **self._arrays}

    def __repr__(self):
        return f"RecordBatch({self.kind!r}, {len(self)} samples, steps {self.steps[:1]}..)"


class Recorder:
    """One registration of ``record()``: kind, interval, callback and its pending rows."""

    def __init__(self, kind, interval, callback, batch, nsteps):
        self.kind = kind
        self.code = RECORD_KINDS[kind]
        self.interval = interval
        self.callback = callback
        self.batch = batch
        # same timing as ASE observers: step 0 of the first run, later the
        # next multiple of interval after the current step
        self.next = 0 if nsteps == 0 else (nsteps // interval + 1) * interval
        self.pending = []            # list of dicts of equally long arrays

    def add(self, rows, dt):
        """Append rows (dict of arrays with ``steps``); deliver every full batch."""
        self.pending.append(rows)
        while sum(len(r["steps"]) for r in self.pending) >= self.batch:
            self._deliver(self.batch, dt)

    def flush(self, dt):
        if self.pending:
            self._deliver(None, dt)

    def _deliver(self, size, dt):
        if len(self.pending) == 1:       # the usual case: no copy
            merged = self.pending[0]
        else:
            merged = {name: np.concatenate([r[name] for r in self.pending])
                      for name in self.pending[0]}
        if size is None:
            size = len(merged["steps"])
        rest = {name: a[size:] for name, a in merged.items()}
        self.pending = [rest] if len(rest["steps"]) else []
        out = {name: a[:size] for name, a in merged.items()}
        steps = out.pop("steps")
        strain = out.pop("strain")
        self.callback(RecordBatch(self.kind, steps, strain, steps * dt, **out))


def check_record_args(kind, interval, callback, batch):
    """Validated ``(kind, interval, batch)`` of ``record()``; raises InputError."""
    if kind not in RECORD_KINDS:
        raise InputError(f"record kind {kind!r} is not available; choose from {sorted(RECORD_KINDS)}")
    for name, v in (("interval", interval), ("batch", batch)):
        if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 1:
            raise InputError(f"record {name} must be a positive integer, got {v!r}")
    if not callable(callback):
        raise InputError(f"record callback must be callable, got {callback!r}")
    return kind, int(interval), int(batch)


class Recordings:
    """The recorders of one driver and the buffers of the compiled loop."""

    def __init__(self):
        self.recorders = []
        self._buffers = None
        self._shape = None

    def add(self, kind, interval, callback, batch, nsteps):
        if len(self.recorders) >= _MAX_RECORDERS:
            raise InputError(f"at most {_MAX_RECORDERS} recorders per driver")
        rec = Recorder(kind, interval, callback, batch, nsteps)
        self.recorders.append(rec)
        self._buffers = None
        return rec

    def __bool__(self):
        return bool(self.recorders)

    # ---------------------------------------------------------------- compiled path
    def kernel_arrays(self, n):
        """The ``rec_* .. rd_vals`` arguments of :func:`._kernels.run_steps` (buffers reused)."""
        rs_cap = max([r.batch for r in self.recorders if r.code == K.REC_STRESS], default=1)
        rd_cap = max([r.batch for r in self.recorders if r.code == K.REC_DISPLACEMENT], default=0)
        if rd_cap:
            rd_cap = max(1, min(rd_cap, _DISPLACEMENT_BUFFER_BYTES // (16 * max(n, 1))))
        shape = (len(self.recorders), rs_cap, rd_cap, n)
        if self._buffers is None or self._shape != shape:
            rd_rows = max(rd_cap, 1)
            self._buffers = [
                np.array([r.code for r in self.recorders], np.int64),
                np.array([r.interval for r in self.recorders], np.int64),
                np.zeros(len(self.recorders), np.int64),
                np.zeros(2, np.int64),
                np.empty(rs_cap, np.int64), np.empty(rs_cap, np.int64), np.empty((rs_cap, 4)),
                np.empty(rd_rows, np.int64), np.empty(rd_rows, np.int64), np.empty(rd_rows),
                np.empty((rd_rows, n if rd_cap else 0, 2)),
            ]
            self._shape = shape
        b = self._buffers
        b[2][:] = [r.next for r in self.recorders]
        b[3][:] = 0
        return b

    def drain(self, area, dt):
        """Hand the rows the compiled loop wrote to the recorders; reset the buffers."""
        (_, _, rec_next, fill, rs_steps, rs_mask, rs_vals, rd_steps, rd_mask, rd_strain,
         rd_vals) = self._buffers
        for r, nxt in zip(self.recorders, rec_next):
            r.next = int(nxt)
        m = int(fill[K.REC_STRESS])
        if m:
            # the one virial -> (p, sigma) rule, row by row (a batch is at most a few dozen)
            p, sigma = (np.array(v) for v in zip(*(
                stress_from_virial(row, area)[:2]
                for row in rs_vals[:m, [K.REC_TXX, K.REC_TYY, K.REC_TXY]])))
            self._dispatch(K.REC_STRESS, rs_steps[:m], rs_mask[:m], dt,
                           strain=rs_vals[:m, K.REC_STRAIN], pressure=p, shear_stress=sigma)
        m = int(fill[K.REC_DISPLACEMENT])
        if m:
            self._dispatch(K.REC_DISPLACEMENT, rd_steps[:m], rd_mask[:m], dt,
                           strain=rd_strain[:m], values=rd_vals[:m])
        fill[:] = 0

    def _dispatch(self, code, steps, mask, dt, **arrays):
        for bit, r in enumerate(self.recorders):
            if r.code != code:
                continue
            sel = (mask >> bit) & 1 == 1
            if sel.all():                  # the usual case: one contiguous copy
                r.add({name: a.copy() for name, a in dict(arrays, steps=steps).items()}, dt)
            elif sel.any():                # (boolean indexing copies)
                r.add({name: a[sel] for name, a in dict(arrays, steps=steps).items()}, dt)

    # ---------------------------------------------------------------- generic path
    def due(self, nsteps):
        """Recorders due at step ``nsteps`` (advanced past it)."""
        out = [r for r in self.recorders if r.next == nsteps]
        for r in out:
            r.next += r.interval
        return out

    def flush(self, dt):
        for r in self.recorders:
            r.flush(dt)
