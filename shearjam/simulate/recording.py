"""Samples recorded inside the compiled step loop (:meth:`OverdampedShear.record`).

A :class:`Recorder` is one ``record(kind, interval, callback, batch=...)``
registration; the :class:`Recordings` of a driver owns the recorders, the
buffers the compiled loop writes into (:func:`._kernels.run_steps`) and the
rows waiting to be delivered.  Rows go to each recorder's callback as a
:class:`RecordBatch` when ``batch`` of them are there, and whenever the
driver flushes (before a Python observer runs, at the end of a run, in
``state_dict()``).  Rows of the whole-configuration kinds
(:data:`FRAME_KINDS`: ``"velocity_grid"``, ``"mobile"``) are delivered as
soon as the loop returns, so that a recorder's ``offsets`` callable always
sees every earlier sample consumed.
"""

import numbers

import numpy as np

from ..errors import InputError
from ..system import stress_from_virial
from . import _kernels as K

#: What ``OverdampedShear.record`` can sample, and the kernel's code for it.
RECORD_KINDS = {"stress": K.REC_STRESS, "nonaffine_displacement": K.REC_DISPLACEMENT,
                "velocity_grid": K.REC_VGRID, "mobile": K.REC_MOBILE}

#: The kinds sampled from the whole configuration (only on the compiled path).
FRAME_KINDS = frozenset({"velocity_grid", "mobile"})

#: The options each kind needs (``record(kind, ..., **options)``).
KIND_OPTIONS = {"stress": (), "nonaffine_displacement": (), "velocity_grid": ("grid", "offsets"),
                "mobile": ("speed",)}

#: Options a kind may take, with their defaults.
KIND_DEFAULTS = {"nonaffine_displacement": {"components": "xy"}, "velocity_grid": {"pair_sums": False}}

#: What ``components`` of a displacement recorder may say, and which rows of the loop's buffer it reads.
DISPLACEMENT_COMPONENTS = ("xy", "y")

#: The buffers of the whole-configuration samplers, in the order
#: :func:`._kernels.sample_frames` unpacks them.
FRAME_BUFFERS = ("geom", "offsets", "cursor", "vg_steps", "vg_rec", "vg_strain", "vg_sumsq", "vg_grid",
                 "vg_pairs", "vg_scratch", "vg_pending", "pair_ext64", "pair_ext32", "pair_total", "speed", "mb_steps", "mb_rec", "mb_strain", "mb_xy", "mb_count", "mb_hist",
                 "mb_labels", "mb_pos", "wrapped", "scratch", "inv_stamp")

#: At most this many bytes in each of the compiled loop's row buffers
#: (displacement rows are N x 2 float64); larger batches are assembled in Python.
_DISPLACEMENT_BUFFER_BYTES = 1 << 25

#: Velocity grids of pair-sum recorders binned before their row pair sums are made, at most
#: (a burst of sums costs less a sample than one sum between steps: at N = 1024, rate 0.1, a
#: C(x) scene's loop took ~2 ms less), and within this many bytes (~L2-resident; N = 8192: 1).
_PAIR_SUM_SLOTS = 8
_PAIR_SUM_SLOT_BYTES = 1 << 18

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
        atoms' order (as ``frame().nonaffine_displacement``); (B, N, 1), the y
        component only, for a recorder of ``components="y"`` (``meta["components"]``
        names them).  A view of the loop's buffer (component-major) for a
        recorder with ``borrow=True``.
    grid, sumsq, offsets : numpy.ndarray
        ``kind == "velocity_grid"`` only: ``grid[b, 0]`` the sum of the
        transverse velocities v_y = F_y/eta (d0/t0) and ``grid[b, 1]`` the
        number of particles in each cell (row, column) of the (ny, nx) grid,
        (B, 2, ny, nx); ``sumsq`` sum v_y^2 (B,); ``offsets`` the grid shifts
        used, as fractions of a cell (B, 2).  With ``pair_sums=True`` no
        ``grid``: ``pair_sums`` (B, 2, nx // 2 + 1), the grid's folded row
        pair sums of the v_y field (``[:, 0]``) and of the count field
        (``[:, 1]``), self pairs included: for separation k = 0 .. nx // 2
        cells along a row, sum over rows and cells c of f[c] f[(c + k) mod nx],
        doubled for 0 < k < nx / 2 (k and nx - k folded); what
        ``shearjam.analysis.correlation.binned_pair_sums`` sums from
        ``grid`` before it removes the self pairs (``sumsq`` and
        ``meta["particles"]`` at k = 0).
    count, hist, labels, positions, tilt : numpy.ndarray
        ``kind == "mobile"`` only: number of mobile particles (B,); histogram
        of cluster sizes (B, N + 1); cluster label of each particle, -1 if not
        mobile (B, N); wrapped positions (B, N, 2) in the cell of tilt
        ``tilt`` (B,).
    meta : dict
        Per-recorder constants: ``box`` (Lx, Ly) for the frame kinds, ``radii``
        (N,) for ``mobile``, ``particles`` (N) for ``velocity_grid``,
        ``components`` for ``nonaffine_displacement``.
    """

    def __init__(self, kind, steps, strain, time, meta=None, **arrays):
        self.kind = kind
        self.steps = steps
        self.strain = strain
        self.time = time
        self.meta = dict(meta or {})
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

    def __init__(self, kind, interval, callback, batch, nsteps, options=None, borrow=False):
        self.kind = kind
        self.code = RECORD_KINDS[kind]
        self.interval = interval
        self.callback = callback
        self.batch = batch
        self.options = dict(options or {})
        # borrow: the callback reads the loop's buffers during the call and keeps nothing,
        # so its rows are handed over as views, without a copy, at every drain
        self.borrow = bool(borrow)
        self.meta = {"components": self.options["components"]} if kind == "nonaffine_displacement" else {}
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

    def lend(self, rows, dt):
        """Deliver ``rows`` (views of the loop's buffers) now, in batches of at most ``batch``."""
        total = len(rows["steps"])
        for lo in range(0, total, self.batch):
            part = rows if total <= self.batch else {name: a[lo:lo + self.batch] for name, a in rows.items()}
            out = dict(part)
            steps = out.pop("steps")
            strain = out.pop("strain")
            self.callback(RecordBatch(self.kind, steps, strain, steps * dt, meta=self.meta, **out))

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
        self.callback(RecordBatch(self.kind, steps, strain, steps * dt, meta=self.meta, **out))


def check_record_args(kind, interval, callback, batch, options=None):
    """Validated ``(kind, interval, batch, options)`` of ``record()``; raises InputError."""
    if kind not in RECORD_KINDS:
        raise InputError(f"record kind {kind!r} is not available; choose from {sorted(RECORD_KINDS)}")
    for name, v in (("interval", interval), ("batch", batch)):
        if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 1:
            raise InputError(f"record {name} must be a positive integer, got {v!r}")
    if not callable(callback):
        raise InputError(f"record callback must be callable, got {callback!r}")
    options = dict(options or {})
    wanted = KIND_OPTIONS[kind]
    defaults = KIND_DEFAULTS.get(kind, {})
    if not set(wanted) <= set(options) <= set(wanted) | set(defaults):
        optional = f" (optional: {sorted(defaults)})" if defaults else ""
        raise InputError(f"record kind {kind!r} takes the options {list(wanted) or 'none'}{optional}, "
                         f"got {sorted(options) or 'none'}")
    options = {**defaults, **options}
    if kind == "nonaffine_displacement" and options["components"] not in DISPLACEMENT_COMPONENTS:
        raise InputError(f"record components must be one of {list(DISPLACEMENT_COMPONENTS)}, "
                         f"got {options['components']!r}")
    if kind == "velocity_grid":
        grid = options["grid"]
        if (len(grid) != 2 or any(isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 1
                                  for v in grid)):
            raise InputError(f"record grid must be two positive integers (nx, ny), got {grid!r}")
        options["grid"] = (int(grid[0]), int(grid[1]))
        if not callable(options["offsets"]):
            raise InputError("record offsets must be callable: offsets(k) -> (k, 2) fractions of a cell")
        if not isinstance(options["pair_sums"], (bool, np.bool_)):
            raise InputError(f"record pair_sums must be True or False, got {options['pair_sums']!r}")
        options["pair_sums"] = bool(options["pair_sums"])
    if kind == "mobile":
        speed = options["speed"]
        if isinstance(speed, bool) or not isinstance(speed, numbers.Real) or not speed >= 0:
            raise InputError(f"record speed must be a non-negative number (d0/t0), got {speed!r}")
        options["speed"] = float(speed)
    return kind, int(interval), int(batch), options


def _rows_of(owners, idx, borrow):
    """The rows of recorder ``idx`` in a frame buffer (``owners``: recorder of each row).

    A slice (a view, for a recorder that borrows) when they are consecutive,
    as they are when one recorder of the kind is due; else an index array.
    """
    sel = np.flatnonzero(owners == idx)
    if borrow and sel.size and sel[-1] - sel[0] + 1 == sel.size:
        return slice(int(sel[0]), int(sel[-1]) + 1)
    return sel


def _row_capacity(recorders, row_bytes):
    """Rows of one kind's buffer: a batch of each recorder's samples, within the byte cap."""
    if not recorders:
        return 1
    per = max(r.batch for r in recorders)
    per = max(1, min(per, _DISPLACEMENT_BUFFER_BYTES // max(1, row_bytes * len(recorders))))
    return per * len(recorders)


class Recordings:
    """The recorders of one driver and the buffers of the compiled loop."""

    def __init__(self):
        self.recorders = []
        self._buffers = None
        self._shape = None

    def add(self, kind, interval, callback, batch, nsteps, options=None, borrow=False):
        if len(self.recorders) >= _MAX_RECORDERS:
            raise InputError(f"at most {_MAX_RECORDERS} recorders per driver")
        rec = Recorder(kind, interval, callback, batch, nsteps, options, borrow)
        self.recorders.append(rec)
        self._buffers = None
        return rec

    def has_frame_kinds(self):
        """Whether any recorder samples the whole configuration (velocity grid, mobile)."""
        return any(r.kind in FRAME_KINDS for r in self.recorders)

    def __bool__(self):
        return bool(self.recorders)

    # ---------------------------------------------------------------- compiled path
    def kernel_arrays(self, n, box=None, radii=None):
        """The ``rec_* .. frames`` arguments of :func:`._kernels.run_steps` (buffers reused).

        ``box`` (Lx, Ly) and ``radii`` (N,, the atoms' order) are needed only
        by the whole-configuration kinds (grid cell sizes; the snapshot radii).
        """
        rs_cap = max([r.batch for r in self.recorders if r.code == K.REC_STRESS], default=1)
        displacements = [r for r in self.recorders if r.code == K.REC_DISPLACEMENT]
        rd_cap = max([r.batch for r in displacements], default=0)
        # the loop writes x only when some recorder reads it
        rd_comp = 2 if any(r.options["components"] == "xy" for r in displacements) else 1
        if rd_cap:
            rd_cap = max(1, min(rd_cap, _DISPLACEMENT_BUFFER_BYTES // (8 * rd_comp * max(n, 1))))
        grids = [r for r in self.recorders if r.code == K.REC_VGRID]
        mobiles = [r for r in self.recorders if r.code == K.REC_MOBILE]
        # a recorder of pair sums bins into one scratch grid and keeps 2 (nx // 2 + 1) numbers
        summed = [r.options["grid"] for r in grids if r.options["pair_sums"]]
        cells = max([nx * ny for r in grids if not r.options["pair_sums"]
                     for nx, ny in [r.options["grid"]]], default=0)
        scratch_cells = max([nx * ny for nx, ny in summed], default=0)
        widths = [K.pair_sum_widths(nx) for nx, _ in summed] or [(0, 0, 0)]
        lags, width, sums = (max(w[q] for w in widths) for q in range(3))
        vg_cap = _row_capacity(grids, 16 * (cells + lags))
        slots = max(1, min(_PAIR_SUM_SLOTS, _PAIR_SUM_SLOT_BYTES // max(1, 16 * scratch_cells)))
        mb_cap = _row_capacity(mobiles, 40 * n)
        shape = (len(self.recorders), rs_cap, rd_cap, rd_comp, n, vg_cap, cells, lags,
                 scratch_cells, slots, width, sums, mb_cap, len(mobiles))
        if self._buffers is None or self._shape != shape:
            rd_rows = max(rd_cap, 1)
            nr = len(self.recorders)
            whole = n if (grids or mobiles or displacements) else 0
            mb_n = n if mobiles else 0
            frames = (np.zeros((nr, 5)), np.zeros((nr, vg_cap, 2)), np.zeros(nr, np.int64),
                      np.empty(vg_cap, np.int64), np.empty(vg_cap, np.int64), np.empty(vg_cap),
                      np.empty(vg_cap), np.empty((vg_cap if cells else 1, 2, cells)),
                      np.empty((vg_cap if lags else 1, 2, lags)),
                      np.empty((slots, 2, scratch_cells)), np.zeros(slots + 1, np.int64),
                      np.empty((2, width)), np.empty((2, width), np.float32), np.empty(sums),
                      np.zeros(nr), np.empty(mb_cap, np.int64), np.empty(mb_cap, np.int64),
                      np.empty(mb_cap), np.empty(mb_cap), np.empty(mb_cap, np.int64),
                      np.empty((mb_cap, mb_n + 1), np.int64), np.empty((mb_cap, mb_n), np.int64),
                      np.empty((mb_cap, mb_n, 2)),
                      np.empty((whole, 2)), np.empty((4, whole), np.int64),
                      np.full(1, -1, np.int64))
            self._buffers = [
                np.array([r.code for r in self.recorders], np.int64),
                np.array([r.interval for r in self.recorders], np.int64),
                np.zeros(len(self.recorders), np.int64),
                np.zeros(len(RECORD_KINDS), np.int64),
                np.empty(rs_cap, np.int64), np.empty(rs_cap, np.int64), np.empty((rs_cap, 4)),
                np.empty(rd_rows, np.int64), np.empty(rd_rows, np.int64), np.empty(rd_rows),
                np.empty((rd_rows, rd_comp, n if rd_cap else 0)),
                frames,
            ]
            self._shape = shape
        b = self._buffers
        b[2][:] = [r.next for r in self.recorders]
        b[3][:] = 0
        frames = b[11]
        frames[-1][0] = -1         # the inverse order is made again (the loop state may be new)
        frames[FRAME_BUFFERS.index("vg_pending")][0] = 0      # (drain() summed any)
        geom, speed = frames[0], frames[FRAME_BUFFERS.index("speed")]
        for idx, r in enumerate(self.recorders):
            if r.code == K.REC_VGRID:
                nx, ny = r.options["grid"]
                geom[idx] = (nx, ny, box[0] / nx, box[1] / ny, float(r.options["pair_sums"]))
                r.meta = {"box": (float(box[0]), float(box[1])), "particles": n}
            elif r.code == K.REC_MOBILE:
                speed[idx] = r.options["speed"]
                r.meta = {"box": (float(box[0]), float(box[1])), "radii": radii}
        self._refill_offsets()
        return b

    def _refill_offsets(self):
        """Offsets of every velocity-grid recorder's next samples (its callable: nothing consumed yet)."""
        frames = self._buffers[11]
        offsets, cursor = frames[1], frames[2]
        for idx, r in enumerate(self.recorders):
            if r.code == K.REC_VGRID:
                offsets[idx] = np.asarray(r.options["offsets"](offsets.shape[1]), dtype=float)
                cursor[idx] = 0

    def drain(self, area, dt):
        """Hand the rows the compiled loop wrote to the recorders; reset the buffers."""
        (_, _, rec_next, fill, rs_steps, rs_mask, rs_vals, rd_steps, rd_mask, rd_strain,
         rd_vals, frames) = self._buffers
        for r, nxt in zip(self.recorders, rec_next):
            r.next = int(nxt)
        m = int(fill[K.REC_STRESS])
        if m:
            # the one virial -> (p, sigma) rule, for the batch at once
            p, sigma, _ = stress_from_virial(rs_vals[:m, [K.REC_TXX, K.REC_TYY, K.REC_TXY]], area)
            self._dispatch(K.REC_STRESS, rs_steps[:m], rs_mask[:m], dt,
                           strain=rs_vals[:m, K.REC_STRAIN], pressure=p, shear_stress=sigma)
        m = int(fill[K.REC_DISPLACEMENT])
        if m:
            # (B, N, components) views of the component-major rows
            both = rd_vals[:m].transpose(0, 2, 1)
            values = {"xy": both, "y": both[:, :, -1:]}
            self._dispatch(K.REC_DISPLACEMENT, rd_steps[:m], rd_mask[:m], dt, strain=rd_strain[:m],
                           values=lambda r: values[r.options["components"]])
        m_grid, m_mobile = int(fill[K.REC_VGRID]), int(fill[K.REC_MOBILE])
        if m_grid:
            f = dict(zip(FRAME_BUFFERS, frames))
            K.flush_pair_sums(f["geom"], f["vg_rec"], f["vg_pairs"], f["vg_scratch"], f["vg_pending"],
                              f["pair_ext64"], f["pair_ext32"], f["pair_total"])
        if m_grid or m_mobile:
            self._drain_frames(frames, m_grid, m_mobile, dt)
        fill[:] = 0

    def _drain_frames(self, frames, m_grid, m_mobile, dt):
        """Deliver the rows of the whole-configuration recorders (each recorder its own rows)."""
        f = dict(zip(FRAME_BUFFERS, frames))
        for idx, r in enumerate(self.recorders):
            if r.code == K.REC_VGRID and m_grid:
                sel = _rows_of(f["vg_rec"][:m_grid], idx, r.borrow)
                k = len(f["vg_steps"][sel])
                if k:
                    nx, ny = r.options["grid"]
                    if r.options["pair_sums"]:
                        sums = {"pair_sums": f["vg_pairs"][sel, :, :nx // 2 + 1]}
                    else:
                        sums = {"grid": f["vg_grid"][sel, :, :nx * ny].reshape(k, 2, ny, nx)}
                    self._hand(r, dt, {"steps": f["vg_steps"][sel], "strain": f["vg_strain"][sel],
                                       **sums, "sumsq": f["vg_sumsq"][sel],
                                       "offsets": f["offsets"][idx, :k].copy()})
            elif r.code == K.REC_MOBILE and m_mobile:
                sel = _rows_of(f["mb_rec"][:m_mobile], idx, r.borrow)
                if len(f["mb_steps"][sel]):
                    self._hand(r, dt, {"steps": f["mb_steps"][sel], "strain": f["mb_strain"][sel],
                                       "count": f["mb_count"][sel], "hist": f["mb_hist"][sel],
                                       "labels": f["mb_labels"][sel], "positions": f["mb_pos"][sel],
                                       "tilt": f["mb_xy"][sel]})
        if m_grid:
            self._refill_offsets()

    @staticmethod
    def _hand(r, dt, rows):
        """Deliver a frame recorder's rows now: lent as they are, or copied (fancy indexing did)."""
        if r.borrow:
            r.lend(rows, dt)
        else:
            r.add(rows, dt)
            r.flush(dt)

    def _dispatch(self, code, steps, mask, dt, **arrays):
        """Hand each recorder of kind ``code`` its rows (an array may be ``f(recorder) -> array``)."""
        for bit, r in enumerate(self.recorders):
            if r.code != code:
                continue
            sel = (mask >> bit) & 1 == 1
            rows = {name: a(r) if callable(a) else a for name, a in dict(arrays, steps=steps).items()}
            if sel.all():                  # the usual case: the rows as they are, or one copy
                if r.borrow:
                    r.lend(rows, dt)
                else:
                    r.add({name: np.array(a) for name, a in rows.items()}, dt)
            elif sel.any():                # (boolean indexing copies)
                picked = {name: a[sel] for name, a in rows.items()}
                r.lend(picked, dt) if r.borrow else r.add(picked, dt)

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
