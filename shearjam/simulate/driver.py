"""The :class:`OverdampedShear` driver: athermal overdamped disks under simple shear."""

import math
import numbers
import os
import warnings

import numpy as np
from ase import Atoms
from ase.md.md import MolecularDynamics

from ..errors import AccuracyWarning, InputError, NumericalInstabilityError
from ..frame import OPTIONAL_FIELDS, Frame
from ..system import RADIUS_ARRAY_KEY, RADIUS_TABLE_KEY, STRAIN_KEY, get_box, get_radii, get_shear_strain, \
    check_finite_positions, stress_from_virial
from . import _kernels as K
from .calculator import SoftDisks
from .pairs import PairList, auto_skin, empty_band_starts, empty_pair_arrays, evaluate_contacts, \
    pair_capacity, pair_list
from .recording import FRAME_KINDS, RECORD_KINDS, Recordings, check_record_args
from .stability import MAX_DISPLACEMENT_PER_STEP, MAX_STEPS, MAX_STRAIN_PER_STEP, auto_time_step, \
    check_step_count, check_time_step, contact_pairs, euler_limit, instability

# check_time_step lives in .stability; it is still importable from here, where it was first.
__all__ = ["OverdampedShear", "check_time_step"]

#: Frame fields this driver can fill.
FRAME_FIELDS = OPTIONAL_FIELDS - {"image"}

#: Steps x particles per compiled call at most, so that Ctrl-C is honoured
#: within about a second.
_CHUNK_WORK = 20_000_000

_STATE_VERSION = 1

#: Steps between two checks of the non-affine displacement per step on the compiled path.
_DISPLACEMENT_CHECK_STEPS = 1000

#: List builds between two verifications of a failed Gershgorin bound.
_CHECK_SKIP = 20

#: From this many disks one thread takes a step as one sweep (each cell row's pairs, then
#: its move: the same bits as the pair pass and the move); below, two passes.  The sweep is
#: the cheaper one at every N measured since the later sweep rounds (ninth round, the rest
#: of the loop: the whole one-thread loop, run(3000), 8.01 -> 7.29 ns per particle-step at
#: N = 1024, 7.14 -> 6.94 at 4096, 7.01 -> 6.85 at 8192, 16.7 -> 9.8 at 128), so every
#: list with cell rows is swept (a brute-force list of a small box has none: two passes).
#: Threads always sweep.
_SWEEP_MIN_DISKS = 0

#: Fewer disks than this per thread: the fixed cost of a parallel region
#: (microseconds) outweighs the work, so fewer threads are used.
_MIN_DISKS_PER_THREAD = 4096


def _threads_for(requested, n, load=None, cores=None, own=0):
    """Threads the compiled loop uses for ``requested`` threads and n disks.

    At most one per ``_MIN_DISKS_PER_THREAD`` disks and at most numba's
    pool; and one unless the machine has a free core for each: the 1-minute
    load average less ``own`` (the threads this driver ran on last, part of
    that average) plus the threads must not exceed the cores (a parallel
    region waits for its slowest, descheduled thread: 190 ns per
    particle-step measured at N = 65536 with two threads beside a load of
    1.8 on two cores).  The trajectory does not depend on the choice.
    """
    t = max(1, min(int(requested), K.numba.config.NUMBA_NUM_THREADS, n // _MIN_DISKS_PER_THREAD))
    if t > 1:
        load = os.getloadavg()[0] if load is None else load
        cores = (os.cpu_count() or 1) if cores is None else cores
        if max(0.0, load - own) + t > cores + 0.5:
            t = 1
    return t


def _radius_source(atoms):
    """What the radii of ``atoms`` are made of (cheap to compare, unlike get_radii)."""
    arr = atoms.arrays.get(RADIUS_ARRAY_KEY)
    return (atoms.info.get(RADIUS_TABLE_KEY), None if arr is None else arr.copy(),
            atoms.numbers.copy())


def _same_radius_source(atoms, source):
    table, arr, numbers = source
    now = atoms.arrays.get(RADIUS_ARRAY_KEY)
    return (atoms.info.get(RADIUS_TABLE_KEY) == table and np.array_equal(atoms.numbers, numbers)
            and ((now is None and arr is None)
                 or (now is not None and arr is not None and np.array_equal(now, arr))))


def _positions_to_float64(atoms):
    """Store the positions of ``atoms`` as float64 (a float32 array would round every step)."""
    if atoms.arrays["positions"].dtype != np.float64:
        atoms.arrays["positions"] = atoms.arrays["positions"].astype(np.float64)


class _FastState:
    """Arrays of the compiled loop (rows in cell order, ``perm`` = original ids)."""

    def __init__(self, pos, nad, radii, Lx, Ly, xy, strain, threads, skin):
        n = len(pos)
        # two buffers each of the positions, the non-affine displacement at the last list build,
        # the radii and the original ids: a build writes the state in its new order into the
        # other one (istate[PARITY] says which holds it), reading the old once, no copy back
        self.pos_buf = np.empty((2, n, 2))
        self.base_buf = np.empty((2, n, 2))
        self.radii_buf = np.empty((2, n))
        self.perm_buf = np.empty((2, n), np.int64)
        self.istate = np.zeros(K.ISTATE_SIZE, dtype=np.int64)
        self.pos[:] = pos
        # the non-affine displacement is base (its value at the last list build) + du (since
        # then): the move and the Verlet test stream du alone
        self.base[:] = nad
        self.du = np.zeros((n, 2))
        self.radii[:] = radii
        self.perm[:] = np.arange(n)
        self.forces = np.zeros((n, 2))
        self.iscr = np.empty(n, np.int64)
        rcut = 2.0 * float(self.radii.max()) + skin
        self.cell_start = np.empty(int(Lx / rcut + 2) * int(Ly / rcut + 2) + 1, np.int64)
        # (pairs, disks) of each cell row of the list, for the one-sweep step
        self.rows = np.zeros((int(Ly / rcut) + 2, 4), np.int64)
        self.set_pair_capacity(pair_capacity(n, skin))
        self.band_pairs = empty_band_starts()
        self.shift = np.zeros(2 * K.MAX_CODES)
        self.vir = np.zeros((K.MAX_BANDS, 3))
        self.fstate = np.array([xy, strain, strain])
        self.istate[K.NEED_REBUILD] = 1
        self.counts = None
        self.set_threads(threads)

    # the state's rows (views of the buffer that holds it)
    pos = property(lambda self: self.pos_buf[self.istate[K.PARITY]],
                   doc="Positions of the rows, (N, 2) (cell order).")
    base = property(lambda self: self.base_buf[self.istate[K.PARITY]],
                    doc="Non-affine displacement of the rows at the last list build, (N, 2).")
    radii = property(lambda self: self.radii_buf[self.istate[K.PARITY]],
                     doc="Radii of the rows, (N,).")
    perm = property(lambda self: self.perm_buf[self.istate[K.PARITY]],
                    doc="Original id of each row, (N,).")

    def set_pair_capacity(self, capacity):
        """New (empty) pair arrays of that capacity."""
        self.pairs = empty_pair_arrays(capacity)

    def set_threads(self, threads):
        """Per-block scratch of the loop's parallel passes (one block per thread)."""
        if self.counts is None or self.counts.shape[0] != threads:
            # (n far, n bad, worst) per thread in columns 0-2; a row of 128 bytes, so the
            # threads, which update their rows in every sweep batch, share no cache line
            self.counts = np.zeros((threads, 16), np.int64)
            self.splits = np.zeros((2, threads + 1), np.int64)

    def to_original_order(self, a):
        out = np.empty_like(a)
        if a.ndim == 2 and a.shape[1] == 2 and a.dtype == np.float64:
            K.scatter_rows(a, self.perm, out)
        else:
            out[self.perm] = a
        return out

    def pair_list(self, Lx, Ly):
        """The current Verlet list as a :class:`PairList` (views, rows in cell order)."""
        m = int(self.istate[K.NPAIRS])
        return PairList(self.pos, self.perm, Lx, Ly, float(self.fstate[K.XY]),
                        *(a[:m] for a in self.pairs), int(self.istate[K.IMAGE_KA]),
                        int(self.istate[K.IMAGE_KB]))

    @property
    def nad(self):
        """Non-affine displacement of the rows, (N, 2) (a new array)."""
        return self.base + self.du

    def to_dict(self):
        m = int(self.istate[K.NPAIRS])
        # forces are not saved: the resumed loop evaluates them again, bit for bit
        istate = self.istate.copy()
        istate[K.FORCES_VALID] = 0
        # the rows below are the buffer that holds them: loaded into buffer 0
        istate[K.PARITY] = 0
        return {"pos": self.pos.copy(), "base": self.base.copy(), "du": self.du.copy(),
                "radii": self.radii.copy(), "perm": self.perm.copy(),
                "pairs": tuple(a[:m].copy() for a in self.pairs),
                "band_pairs": self.band_pairs.copy(), "rows": self.rows.copy(),
                "fstate": self.fstate.copy(), "istate": istate}

    @classmethod
    def from_dict(cls, d, Lx, Ly, threads, skin):
        if "du" in d:
            self = cls(d["pos"], d["base"], d["radii"], Lx, Ly, 0.0, 0.0, threads, skin)
            self.du = np.array(d["du"], dtype=np.float64)
        else:
            # a state with the running total nad and its value at the build, ref
            self = cls(d["pos"], d["ref"], d["radii"], Lx, Ly, 0.0, 0.0, threads, skin)
            self.du = np.asarray(d["nad"], dtype=np.float64) - self.base
        self.perm[:] = d["perm"]
        pairs = d["pairs"]
        m = len(pairs[0])
        self.set_pair_capacity(max(m + 16, pair_capacity(len(self.perm), skin)))
        self.fstate = np.array(d["fstate"], dtype=np.float64)
        saved = np.array(d["istate"], dtype=np.int64)[:K.ISTATE_SIZE]
        self.istate[:len(saved)] = saved
        self.istate[K.FORCES_VALID] = 0
        # the rows were loaded into buffer 0 (to_dict saves parity 0: older code reads it too)
        self.istate[K.PARITY] = 0
        if len(pairs) == 5:
            # a state of the float64 pair records (i, j, ox = na Lx, nb, R_i + R_j): the same
            # list in the same order, as one band (its forces differ from the saved code's in
            # the rounding of the image shift only)
            i, j, ox, nb, sr = pairs
            na = np.rint(np.asarray(ox) / Lx).astype(np.int64)
            nb = np.asarray(nb).astype(np.int64)
            ka = max(1, int(np.abs(na).max(initial=0)))
            kb = max(1, int(np.abs(nb).max(initial=0)))
            pairs = (i, j, (nb + kb) * (2 * ka + 1) + (na + ka), sr)
            self.band_pairs[:] = m
            self.band_pairs[0] = 0
            self.istate[K.NBANDS] = 1
            self.istate[K.IMAGE_KA] = ka
            self.istate[K.IMAGE_KB] = kb
        else:
            self.band_pairs[:] = d["band_pairs"]
        rows = d.get("rows")
        if rows is not None and len(rows) <= len(self.rows):
            self.rows[:len(rows)] = rows
        else:
            self.istate[K.NROWS] = 0        # two passes a step until the next list build
        for dst, src in zip(self.pairs, pairs):
            dst[:m] = src
        return self


class OverdampedShear(MolecularDynamics):
    r"""Overdamped athermal dynamics of soft disks under Lees-Edwards simple shear.

    Each disk moves with the imposed flow u(r) = (rate y, 0) plus its
    non-affine velocity F_i / eta,

    .. math::  \dot r_i = u(r_i) + F_i / \eta ,

    integrated by forward Euler with time step dt: forces at the start of
    the step, then r_i += dt (rate y_i e_x + F_i/eta), and the cell row b
    tilts by rate dt Ly (the Lees-Edwards shift).  The tilt is kept in
    [-Lx/2, Lx/2) by the lattice-equivalent remap b -= a; the accumulated strain
    gamma = rate t is unbounded and kept in ``atoms.info['shear_strain']``.
    Positions in ``atoms`` stay wrapped into the cell; the unwrapped
    non-affine displacement (time integral of F_i/eta) is
    :attr:`nonaffine_displacement`.

    Units: lengths d0, times t0 = eta/k, rate 1/t0.

    With a :class:`SoftDisks` calculator many steps run in one compiled call
    (cell list + Verlet skin, rebuilt only when a pair could have entered
    contact) and Python is re-entered only at observer events; any other ASE
    calculator is driven through ``atoms.get_forces()`` once per step.

    Observers (``attach``, ``observe``, ``trajectory=``, ``logfile=``) follow
    ASE: an observer of interval n is called when ``nsteps % n == 0``,
    including step 0 at the start of the first run.

    Parameters
    ----------
    atoms : ase.Atoms
        2D disks in the cell convention of :mod:`shearjam.system`; if it has
        no calculator, ``SoftDisks()`` is attached.
    rate : float
        Shear rate, 1/t0 (0: relaxation; negative: reverse shear).
    dt : float or "auto"
        Time step, in the time unit of eta and k (t0 = eta/k when
        k = eta = 1).  Explicit Euler needs dt lambda_max / eta < 2
        (lambda_max: largest eigenvalue of the contact Hessian, about
        2 k z for harmonic disks with z contacts); dt = 0.1 is safe for k = 1.
        ``"auto"``: :func:`~shearjam.simulate.stability.auto_time_step` of
        the starting configuration (a quarter of its Euler limit, at most
        ``0.01 / |rate|``).  A strain per step rate dt above 0.01, or a
        non-affine step above 0.05 d0, gives an
        :class:`~shearjam.errors.AccuracyWarning` (docs/simulate.md).
    eta : float
        Drag coefficient (the unit of time is eta/k).
    trajectory, logfile, loginterval, append_trajectory
        As for any ASE ``MolecularDynamics``.
    threads : int
        Threads of the compiled loop at most (opt-in; default 1).  Fewer
        are used below 4096 disks per thread and on a machine too busy to
        give them a core each; the trajectory is the same for any number.
    skin : float or "auto"
        Verlet skin, d0 (any value gives the same trajectory up to
        round-off).  "auto" (default) picks it by the number of disks
        (``shearjam.simulate.pairs.auto_skin``: 0.2 up to 32768 disks,
        0.3 up to 262144, 0.4 above, where the fastest of many disks trips
        the Verlet criterion sooner); the chosen value is ``self.skin`` and
        is kept by :meth:`state_dict`, so a resumed run uses the same.
    tilt_remap : bool
        Keep the tilt in [-Lx/2, Lx/2) (default).  False lets it grow (the
        physics is the same; meant for tests).
    check_stability : bool
        Estimate lambda_max before the first step (and, on the compiled path,
        whenever a list build finds the cheap Gershgorin bound exceeded) and
        refuse an unstable dt.
    fast : bool or None
        None: compiled path when the calculator is a SoftDisks; False: always
        the generic path.

    Raises
    ------
    InputError
        Bad parameters, or NaN/inf positions (at construction and at the
        start of every run), naming the first bad disk.
    NumericalInstabilityError
        When dt is unstable for the contacts (checked before the first step
        and at list builds), or a step produces NaN/inf (on the generic
        path: "non-finite position/force", naming the disk, without a dt to
        try) or moves a disk by more than the largest diameter (runaway
        overlaps).

    Notes
    -----
    Positions stored as float32 are converted to float64 (the integration
    is float64 throughout).

    Examples
    --------
    >>> from shearjam import random_packing, OverdampedShear
    >>> atoms = random_packing(32, 0.9, seed=0)
    >>> dyn = OverdampedShear(atoms, rate=1e-2)
    >>> dyn.run(100)
    True
    >>> round(dyn.strain, 6), atoms.info['shear_strain'] == dyn.strain
    (0.1, True)
    """

    def __init__(self, atoms, rate, *, dt=0.1, eta=1.0, trajectory=None, logfile=None,
                 loginterval=1, append_trajectory=False, threads=1, skin="auto", tilt_remap=True,
                 check_stability=True, fast=None):
        rate = float(rate)
        eta = float(eta)
        if not math.isfinite(rate):
            raise InputError(f"shear rate must be finite, got {rate}")
        if not (eta > 0.0 and math.isfinite(eta)):
            raise InputError(f"drag coefficient eta must be positive, got {eta}")
        if not (isinstance(skin, str) and skin == "auto"):
            try:
                skin = float(skin)
            except (TypeError, ValueError):
                raise InputError(f'Verlet skin must be a positive number or "auto", got {skin!r}') \
                    from None
            if not (skin > 0.0 and math.isfinite(skin)):
                raise InputError(f"Verlet skin must be positive, got {skin}")
        if isinstance(threads, bool) or not isinstance(threads, numbers.Integral) or threads < 1:
            raise InputError(f"threads must be a positive integer, got {threads!r}")
        if not isinstance(atoms, Atoms):
            raise InputError("OverdampedShear needs an ase.Atoms object")
        get_box(atoms)
        if not (atoms.pbc[0] and atoms.pbc[1]):
            raise InputError("OverdampedShear needs pbc in x and y (Lees-Edwards cell)")
        get_radii(atoms)
        check_finite_positions(atoms, "OverdampedShear")
        if isinstance(skin, str):
            skin = auto_skin(len(atoms))
        _positions_to_float64(atoms)
        if atoms.calc is None:
            atoms.calc = SoftDisks()
        if isinstance(dt, str) and dt == "auto":
            if not isinstance(atoms.calc, SoftDisks):
                raise InputError('dt="auto" needs a SoftDisks calculator (it reads the contact law)')
            dt = auto_time_step(atoms, rate=rate, eta=eta)
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise InputError(f'time step dt must be a positive number or "auto", got {dt!r}') from None
        if not (dt > 0.0 and math.isfinite(dt)):
            raise InputError(f"time step dt must be positive, got {dt}")
        super().__init__(atoms, timestep=dt, trajectory=trajectory, logfile=logfile,
                         loginterval=loginterval, append_trajectory=append_trajectory)
        self.rate = rate
        self.eta = eta
        self.skin = skin
        self.threads = int(threads)
        self.tilt_remap = bool(tilt_remap)
        self.check_stability = bool(check_stability)
        is_soft = isinstance(atoms.calc, SoftDisks)
        if fast and not is_soft:
            raise InputError("fast=True needs a SoftDisks calculator")
        self.fast = is_soft if fast is None else bool(fast)
        self._strain = get_shear_strain(atoms)
        self._nad = np.zeros((len(atoms), 2))
        self._state = None
        self._synced = None
        self._lambda_max = None
        self._stability_checked = None      # the (k, alpha) last checked
        self._warned = set()                # accuracy warnings already given by this driver
        self._max_step_displacement = 0.0   # generic path: largest |F| dt / eta since the last check
        self._displacement_checked_at = -1  # compiled path: nsteps of the last check
        self.accumulators = []

    # ------------------------------------------------------------------ properties
    @property
    def strain(self):
        """Accumulated shear strain gamma (unbounded)."""
        return self._strain

    @property
    def time(self):
        """Time since this driver's step 0, t0."""
        return self.nsteps * self.dt

    @property
    def nonaffine_displacement(self):
        """Unwrapped non-affine displacement since step 0, (N, 2), d0 (a copy)."""
        if self._state is not None and self._synced is not None:
            return self._state.to_original_order(self._state.nad)
        return self._nad.copy()

    @property
    def n_rebuilds(self):
        """Number of Verlet-list builds of the compiled path so far (diagnostic)."""
        return 0 if self._state is None else int(self._state.istate[K.NREBUILDS])

    def todict(self):
        d = super().todict()
        d.update(rate=self.rate, eta=self.eta, skin=self.skin)
        return d

    def _contact_law(self):
        calc = self.atoms.calc
        return float(calc.parameters["k"]), float(calc.parameters["alpha"])

    # ------------------------------------------------------------------ running
    def run_strain(self, strain, *, max_steps=MAX_STEPS):
        """Run until the accumulated strain has changed by ``strain`` (same sign as rate).

        The number of steps is round(strain / (rate dt)).

        Parameters
        ----------
        strain : float
            Strain to apply.
        max_steps : int or None
            Refuse (``InputError``, naming the step count) a run of more
            steps than this: 1e9 by default, about 4 core-hours at N = 1024
            (rate 1e-12 at dt 0.1 would be 1e13 steps).  None: no limit.
        """
        strain = float(strain)
        if self.rate == 0.0:
            raise InputError("run_strain needs a non-zero shear rate")
        if not math.isfinite(strain):
            raise InputError(f"strain must be finite, got {strain}")
        steps = round(strain / (self.rate * self.dt))
        if steps < 0:
            raise InputError(f"strain {strain} has the opposite sign of the shear rate {self.rate}")
        check_step_count(steps, max_steps,
                         f"strain {strain:g} at rate {self.rate:g} and dt {self.dt:g}")
        return self.run(int(steps))

    def run(self, steps=50):
        """Run ``steps`` steps; returns True (the ASE convention for MD)."""
        if isinstance(steps, bool) or not isinstance(steps, numbers.Integral) or steps < 0:
            raise InputError(f"steps must be a non-negative integer, got {steps!r}")
        return super().run(int(steps))

    def irun(self, steps=50):
        """Run as a generator (ASE protocol).

        The compiled path yields at observer events and at the end only.
        """
        check_finite_positions(self.atoms, "OverdampedShear")
        _positions_to_float64(self.atoms)
        self._check_stability()
        self._check_strain_step()
        if not self.fast:
            for done in super().irun(steps):
                if done:
                    self.flush_records()
                yield done
            self._check_displacement_step()
            return
        self.max_steps = self.nsteps + steps
        self._prepare_fast()
        self._advance_fast(0)          # forces (and samples due) of the current configuration
        if self.nsteps == self.max_steps:
            self.flush_records()
        if self.nsteps == 0:
            self.log()
            self.call_observers()
        yield self.nsteps == self.max_steps
        while self.nsteps < self.max_steps:
            target = min(self.max_steps, self._next_event())
            self._advance_fast(target - self.nsteps)
            if self.nsteps == self.max_steps:
                self.flush_records()
            self.log()
            self.call_observers()
            if self.nsteps == self.max_steps:
                self._check_displacement_step()
            yield self.nsteps == self.max_steps

    def _refresh_properties(self):
        # ASE computes forces after every step for its observers; our
        # observers ask for what they need, so the generic path only does so
        # when the next step would anyway (it then hits the cache).
        pass

    def _next_event(self):
        nxt = self.max_steps
        for _, interval, _, _ in self.observers:
            if interval > 0:
                nxt = min(nxt, (self.nsteps // interval + 1) * interval)
            elif abs(interval) > self.nsteps:
                nxt = min(nxt, abs(interval))
        return nxt

    # ------------------------------------------------------------------ generic path
    def step(self):
        """One forward-Euler step through ``atoms.get_forces()`` (generic path)."""
        atoms = self.atoms
        step = self.nsteps + 1
        forces = np.asarray(atoms.get_forces()[:, :2], dtype=np.float64)
        self._refuse_non_finite(step, forces, "force", f"from the {type(atoms.calc).__name__} calculator")
        Lx, Ly, xy = get_box(atoms)
        pos = np.array(atoms.positions[:, :2], dtype=np.float64)
        u = (self.dt / self.eta) * forces
        pos[:, 0] += u[:, 0] + (self.rate * self.dt) * pos[:, 1]
        pos[:, 1] += u[:, 1]
        self._refuse_non_finite(step, pos, "position", "after the step")
        self._nad += u
        xy += self.rate * self.dt * Ly
        self._strain += self.rate * self.dt
        if self.tilt_remap:
            xy = K.reduce_tilt(xy, Lx)
        s2 = np.sum(u * u, axis=1)
        radii = get_radii(atoms)
        self._write_atoms(pos, xy)
        worst = int(np.argmax(s2))
        self._max_step_displacement = max(self._max_step_displacement, math.sqrt(s2[worst]))
        if s2[worst] >= (2.0 * radii.max()) ** 2:
            self._raise(step, f"disk {worst} jumped {math.sqrt(s2[worst]):.3g} d0 in one step "
                        "(more than the largest disk diameter): runaway overlaps")

    def _refuse_non_finite(self, step, values, what, where):
        """NaN/inf in forces or positions: a fault of the input or calculator, not of dt.

        The previous step was finite and no disk ran away (that is checked
        first), so a smaller time step would not help; name the disk instead.
        """
        bad = ~np.isfinite(values).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            cause = (f"non-finite position/force: {what} of disk {i} is {values[i].tolist()} {where} "
                     f"({int(bad.sum())} disk(s) in all)")
            raise NumericalInstabilityError(
                f"step {step} (strain {self._strain:.6g}): {cause}; not a time-step problem: look for "
                "coincident disks, NaN in the input or a calculator fault", step=step, cause=cause)

    # ------------------------------------------------------------------ accuracy
    def _warn_once(self, key, message):
        if key not in self._warned:
            self._warned.add(key)
            warnings.warn(message, AccuracyWarning, stacklevel=4)

    def _check_strain_step(self):
        """Warn when the strain per step rate dt is too large for 1% accurate p and sigma."""
        strain_step = abs(self.rate) * self.dt
        if strain_step > MAX_STRAIN_PER_STEP * (1 + 1e-9):      # 0.1 * 0.1 is 0.010000000000000002
            self._warn_once("strain", (
                f"strain per step rate*dt = {strain_step:.3g} exceeds its accuracy limit "
                f"{MAX_STRAIN_PER_STEP:g}: mean p and sigma are biased (docs/simulate.md, time-step "
                f"accuracy); use dt <= "
                f"{MAX_STRAIN_PER_STEP / abs(self.rate):.3g}"))

    def _check_displacement_step(self):
        """Warn when a sheared run moves a disk by more than MAX_DISPLACEMENT_PER_STEP in one step.

        The generic path records the largest step it took; the compiled loop
        ends every call with the forces of its last configuration (the step
        the run would take next), which are read here, at most once per
        _DISPLACEMENT_CHECK_STEPS steps; they are evaluated afresh only if the
        atoms changed since.
        """
        if self.rate == 0.0 or "displacement" in self._warned:    # a relaxation: only its end matters
            return
        if self.fast:
            if self.nsteps - self._displacement_checked_at < _DISPLACEMENT_CHECK_STEPS \
                    and self._displacement_checked_at >= 0:
                return
            self._displacement_checked_at = self.nsteps
            if not isinstance(self.atoms.calc, SoftDisks) or not len(self.atoms):
                return
            st = self._state
            if self._state_is_current() and st.istate[K.FORCES_VALID]:
                f = st.forces                   # cell order: the maximum does not care
            else:
                f = evaluate_contacts(self._current_pairs(), *self._contact_law(),
                                      contacts=False)["forces"]
            umax = math.sqrt(float(np.max(np.einsum("ij,ij->i", f, f)))) * self.dt / self.eta
        else:
            umax, self._max_step_displacement = self._max_step_displacement, 0.0
        if umax > MAX_DISPLACEMENT_PER_STEP:
            self._warn_once("displacement", (
                f"the largest non-affine step max|F| dt/eta is {umax:.3g} d0 at step {self.nsteps}, more "
                f"than {MAX_DISPLACEMENT_PER_STEP:g} d0: mean p and sigma may be biased "
                f"(docs/simulate.md, time-step accuracy); use dt <= "
                f"{self.dt * MAX_DISPLACEMENT_PER_STEP / umax:.3g}"))

    # ------------------------------------------------------------------ fast path
    def _remember_atoms(self):
        """Record what ``atoms`` hold now (for :meth:`_atoms_changed`)."""
        atoms = self.atoms
        self._synced = (atoms.positions.copy(), atoms.cell.array.copy(), _radius_source(atoms),
                        self._contact_law())

    def _atoms_changed(self):
        atoms = self.atoms
        pos_s, cell_s, radii_s, law_s = self._synced
        return (not np.array_equal(atoms.positions, pos_s) or not np.array_equal(atoms.cell.array, cell_s)
                or not _same_radius_source(atoms, radii_s) or self._contact_law() != law_s
                or get_shear_strain(atoms) != self._strain)

    def _state_is_current(self):
        """Whether the compiled state still describes ``atoms`` (nothing changed them since)."""
        return self._state is not None and self._synced is not None and not self._atoms_changed()

    def _prepare_fast(self):
        if self._state_is_current():
            return
        atoms = self.atoms
        if self._state is not None:
            self._nad = self._state.to_original_order(self._state.nad)
        Lx, Ly, xy = get_box(atoms)
        self._strain = get_shear_strain(atoms)
        radii = get_radii(atoms)
        self._state = _FastState(atoms.positions[:, :2], self._nad, radii, Lx, Ly, xy,
                                 self._strain, self.threads, self.skin)
        self._xy_ref = (xy, self._strain)   # to recover an unreduced tilt
        self._sync_atoms()

    def _advance_fast(self, steps):
        """Take ``steps`` compiled steps (0: only evaluate the current forces and samples)."""
        st = self._state
        k, alpha = self._contact_law()
        Lx, Ly, _ = get_box(self.atoms)
        rmax = float(st.radii.max())
        chunk = max(1, _CHUNK_WORK // max(1, len(st.perm)))
        records = self._recordings()
        radii = st.to_original_order(st.radii) if records.has_frame_kinds() else None
        rec = records.kernel_arrays(len(st.perm), (Lx, Ly), radii)
        threads = _threads_for(self.threads, len(st.perm), own=self._threads_used)
        self._threads_used = threads
        st.set_threads(threads)
        # one thread runs serial kernels and never starts numba's threading layer (OpenMP
        # does not survive fork()); several must not take every thread of numba's pool
        previous = K.set_threads(threads) if threads > 1 else None
        sweep = threads > 1 or len(st.perm) >= _SWEEP_MIN_DISKS
        try:
            while True:
                todo = min(steps, chunk)
                # a call with more to follow leaves its last forces to the next one's sweep
                status, done, worst = K.run_steps(
                    todo, self.nsteps, st.pos_buf, st.base_buf, st.du, st.forces, st.radii_buf,
                    st.perm_buf, st.iscr, st.cell_start, *st.pairs, st.band_pairs, st.rows,
                    st.shift,
                    st.splits, st.counts, st.fstate, st.istate, Lx, Ly, k, alpha, self.dt,
                    self.eta, self.rate, self.skin, 2.0 * rmax, self.check_stability, sweep,
                    steps > todo, *rec, st.vir)
                self.nsteps += done
                steps -= done
                self._strain = float(st.fstate[K.STRAIN])
                records.drain(Lx * Ly, self.dt)
                if status == K.STATUS_OK:
                    if steps == 0:
                        break
                elif status == K.STATUS_OVERFLOW:
                    st.set_pair_capacity(int(st.istate[K.NEEDED] * 1.25) + 16)
                elif status == K.STATUS_CHECK:
                    self._verify_stability(st.pair_list(Lx, Ly), k, alpha)
                    # stable after all: re-verify only every few builds (the bound is loose)
                    st.istate[K.CHECK_SKIP] = _CHECK_SKIP
                elif status != K.STATUS_RECORDS:
                    self._sync_atoms()
                    self._raise_fast_fault(status, worst)
        finally:
            if previous is not None:
                K.set_threads(previous)
        if self._synced_at != (self.nsteps, int(st.istate[K.NREBUILDS])):
            # (else no step and no list build since the atoms were written: they hold these
            # positions; the call at the start of every run, ~30 ms at N = 1e6)
            self._sync_atoms()

    def _raise_fast_fault(self, status, worst):
        """The error of a compiled-loop fault ``status`` at state row ``worst``."""
        st = self._state
        wid = int(st.perm[worst])
        if status == K.STATUS_BAD_POSITION:
            cause = f"disk {wid} has a non-finite position (NaN/inf)"
            raise NumericalInstabilityError(
                f"{cause} at step {self.nsteps} (strain {self._strain:.6g}): the positions given "
                "to the driver, or set in atoms between runs, contain NaN/inf",
                step=self.nsteps, cause="non-finite position")
        if status == K.STATUS_NONFINITE:
            if np.all(np.isfinite(st.nad[worst])):
                self._raise(self.nsteps, f"disk {wid} reached a non-finite position (NaN/inf)")
            self._raise(self.nsteps, f"non-finite force on disk {wid} (NaN/inf; non-finite "
                        "positions or forces)")
        u = st.du[worst]
        self._raise(self.nsteps, f"disk {wid} jumped more than the largest disk diameter "
                    f"in one step (runaway overlaps; displacement since the last list "
                    f"build {math.hypot(*u):.3g} d0)")

    def _display_tilt(self):
        Lx, Ly, _ = get_box(self.atoms)
        xy = float(self._state.fstate[K.XY])
        if self.tilt_remap:
            return float(K.reduce_tilt(xy, Lx))
        xy0, strain0 = self._xy_ref
        estimate = xy0 + (self._strain - strain0) * Ly
        return xy + Lx * round((estimate - xy) / Lx)

    def _write_atoms(self, pos, xy):
        """Set the tilt, the positions (wrapped here, in place) and the strain of ``atoms``."""
        atoms = self.atoms
        Lx, Ly, _ = get_box(atoms)
        K.wrap_positions(pos, Lx, Ly, xy)
        cell = atoms.cell.array.copy()
        cell[1, 0] = xy
        atoms.set_cell(cell, scale_atoms=False)
        # in place, as ASE's positions setter does (without two copies: ~10 ms at N = 1e6)
        atoms.positions[:, :2] = pos
        atoms.info[STRAIN_KEY] = self._strain

    def _sync_atoms(self):
        """Write the compiled state (wrapped, original order) into ``atoms``."""
        st = self._state
        self._write_atoms(st.to_original_order(st.pos), self._display_tilt())
        self._remember_atoms()
        self._synced_at = (self.nsteps, int(st.istate[K.NREBUILDS]))

    # ------------------------------------------------------------------ stability
    def _raise(self, step, cause):
        k = self._contact_law()[0] if isinstance(self.atoms.calc, SoftDisks) else None
        raise instability(step, self._strain, cause, self.dt, self.eta, self._lambda_max, k)

    def _check_stability(self):
        if not self.check_stability or not isinstance(self.atoms.calc, SoftDisks):
            return
        k, alpha = self._contact_law()
        if self._stability_checked == (k, alpha):
            return
        self._stability_checked = (k, alpha)
        plist = contact_pairs(self.atoms, self.nsteps, self._strain, self.dt, self.eta, k)
        self._verify_stability(plist, k, alpha)

    def _verify_stability(self, plist, k, alpha):
        """Raise if dt lambda_max / eta >= 2 for the contacts of ``plist``."""
        self._lambda_max, cause = euler_limit(plist, k, alpha, self.dt, self.eta)
        if cause:
            self._raise(self.nsteps, cause)

    # ------------------------------------------------------------------ frames and observers
    def frame(self, fields=()):
        """The current configuration as a :class:`shearjam.frame.Frame`.

        Parameters
        ----------
        fields : iterable of str
            Optional fields to fill: ``ids``, ``nonaffine_displacement``,
            ``velocities`` (non-affine, F/eta), ``forces``, ``radii``,
            ``pressure``, ``shear_stress``, ``contacts``.  Only these are
            computed.
        """
        fields = frozenset(fields)
        unknown = fields - FRAME_FIELDS
        if unknown:
            raise InputError(f"frame fields {sorted(unknown)} are not available; "
                             f"choose from {sorted(FRAME_FIELDS)}")
        atoms = self.atoms
        Lx, Ly, xy = get_box(atoms)
        kw = {}
        if "ids" in fields:
            kw["ids"] = np.arange(len(atoms))
        if "nonaffine_displacement" in fields:
            kw["nonaffine_displacement"] = self.nonaffine_displacement
        if "radii" in fields:
            kw["radii"] = get_radii(atoms)
        if fields & {"velocities", "forces", "pressure", "shear_stress", "contacts"}:
            loop_forces = (None if fields & {"pressure", "shear_stress", "contacts"}
                           else self._loop_forces())
            if loop_forces is not None:
                # velocities/forces only: the compiled loop already holds them, no energy or virial
                forces = loop_forces
            elif isinstance(atoms.calc, SoftDisks):
                k, alpha = self._contact_law()
                res = evaluate_contacts(self._current_pairs(), k, alpha,
                                        contacts="contacts" in fields)
                forces = res["forces"]
                pressure, shear, _ = stress_from_virial(res["virial"], Lx * Ly)
                contacts = res.get("contacts")
            else:
                forces = atoms.get_forces()[:, :2].copy()
                if fields & {"pressure", "shear_stress"}:
                    s = atoms.get_stress(voigt=True)
                    pressure, shear = -0.5 * (s[0] + s[1]), float(s[5])
                if "contacts" in fields:
                    if not hasattr(atoms.calc, "get_contacts"):
                        raise InputError("this calculator does not provide contacts")
                    contacts = atoms.calc.get_contacts(atoms)
            if "forces" in fields:
                kw["forces"] = forces
            if "velocities" in fields:
                kw["velocities"] = forces / self.eta
            if "pressure" in fields:
                kw["pressure"] = float(pressure)
            if "shear_stress" in fields:
                kw["shear_stress"] = float(shear)
            if "contacts" in fields:
                kw["contacts"] = contacts
        return Frame(positions=atoms.positions[:, :2].copy(), box=(Lx, Ly, xy), time=self.time,
                     strain=self._strain, step=self.nsteps, **kw)

    def _loop_forces(self):
        """The forces the compiled loop holds for the current configuration (atoms' order), or None."""
        st = self._state
        if (self.fast and isinstance(self.atoms.calc, SoftDisks) and self._state_is_current()
                and st.istate[K.FORCES_VALID]):
            return st.to_original_order(st.forces)
        return None

    def _current_pairs(self):
        """A pair list valid for the current positions, without touching the trajectory.

        The compiled loop's own Verlet list when it is valid (no rebuild
        pending: its positions and images are consistent), else a fresh search.
        """
        atoms = self.atoms
        Lx, Ly, xy = get_box(atoms)
        if self.fast and self._state_is_current() and self._state.istate[K.NEED_REBUILD] == 0:
            return self._state.pair_list(Lx, Ly)
        return pair_list(atoms.positions[:, :2], get_radii(atoms), Lx, Ly, xy)

    def observe(self, accumulator, interval=1):
        """Feed ``accumulator.update(self.frame(accumulator.requires))`` every ``interval`` steps.

        Same timing as ``attach`` (so also at step 0 of the first run).
        """
        if isinstance(interval, bool) or not isinstance(interval, numbers.Integral) or interval < 1:
            raise InputError(f"observe interval must be a positive integer, got {interval!r}")
        requires = frozenset(getattr(accumulator, "requires", frozenset()))
        unknown = requires - FRAME_FIELDS
        if unknown:
            raise InputError(f"accumulator requires unavailable frame fields {sorted(unknown)}")
        self.accumulators.append(accumulator)
        self.attach(lambda: accumulator.update(self.frame(requires)), interval=int(interval))
        return accumulator

    # ------------------------------------------------------------------ recording
    _records = None
    _threads_used = 0          # threads of the last compiled call (part of the load average)
    _synced_at = None          # (step, list builds) of the state when last written into atoms

    def _recordings(self):
        if self._records is None:
            self._records = Recordings()
        return self._records

    def record(self, kind, interval, callback, *, batch=64, borrow=False, **options):
        """Sample ``kind`` every ``interval`` steps inside the step loop, in batches.

        On the compiled path the samples are taken inside the numba loop,
        with no Python call per sample: the stress is summed in the pair pass
        of the sampled step (the forces of that configuration), the
        displacement copied from the loop's state, and the whole-configuration
        kinds (``"velocity_grid"``, ``"mobile"``) computed from the loop's
        forces and pair list.  On the generic path the stress and the
        displacement are built in Python (from :meth:`frame`); the
        whole-configuration kinds are not offered there (:attr:`record_kinds`).
        Values equal those of ``frame()`` at the same step, to rounding.

        Timing is that of ``observe``/``attach``: steps that are multiples of
        ``interval`` (from step 0 of the first run on; registered later, from
        the next multiple).  ``callback(batch)`` receives a
        ``shearjam.simulate.recording.RecordBatch`` when ``batch``
        samples are there, and the samples waiting are always delivered
        (flushed) before any Python observer runs, at the end of every
        :meth:`run`/:meth:`irun`, by :meth:`state_dict` and by
        :meth:`flush_records`: a checkpoint loses none, and a callback sees
        every sample of steps up to s before the Python observers of step s.
        A sample at the last step of a run is delivered by the end of that
        run.  Recorders are not part of :meth:`state_dict`; register them
        again after :meth:`from_state_dict` and they continue after the saved
        step.

        Parameters
        ----------
        kind : {"stress", "nonaffine_displacement", "velocity_grid", "mobile"}
            ``"stress"``: the virial pressure p = (tau_xx + tau_yy)/2 and shear
            stress sigma = -tau_xy, k/d0, with tau_ab = (1/(Lx Ly))
            sum_{i<j} f_ij,a r_ij,b (batch attributes ``pressure``,
            ``shear_stress``).  ``"nonaffine_displacement"``: the unwrapped
            non-affine displacement since step 0, d0 (``values``, (B, N, 2),
            rows in the atoms' order).  ``"velocity_grid"``: the transverse
            velocities F_y/eta and particle counts binned on a grid (the
            inputs of the grid estimator of C(x); ``grid``, ``sumsq``,
            ``offsets``).  ``"mobile"``: particles with ``|F|/eta`` above
            ``speed``, their clusters over the contacts and the cluster-size
            histogram (``count``, ``labels``, ``hist``, ``positions``,
            ``tilt``).  See ``shearjam.simulate.recording.RecordBatch``.
        interval : int
            Steps between samples (positive).
        callback : callable
            Called with each batch (which also has ``steps``, ``strain``,
            ``time`` (t0) arrays).  It may keep the arrays.
        batch : int
            Samples per delivered batch (positive; the last one of a flush may
            be shorter).  For displacements the loop's own buffer is capped at
            32 MB and larger batches are assembled in Python.  Batches of the
            whole-configuration kinds are delivered whenever the loop returns.
        borrow : bool
            The callback only reads the batch while it runs and keeps none of
            its arrays, which are then views of the loop's own buffers (no
            copy), delivered whenever the loop returns, at most ``batch``
            samples at a time.
        **options
            ``"velocity_grid"``: ``grid=(nx, ny)`` cells of Lx/nx by Ly/ny,
            positions wrapped into the cell of the reduced tilt and shifted
            by ``offsets(k)[s] * (Lx/nx, Ly/ny)`` for the s-th of the next k
            samples (``offsets(k)`` returns (k, 2) fractions and must not
            consume them: each delivered batch says which it used);
            ``pair_sums=True``: the loop keeps only the grid's folded row
            pair sums (``pair_sums``, (B, 2, nx // 2 + 1), for C(x); 16
            (nx // 2 + 1) bytes a sample instead of 16 nx ny), not ``grid``.
            ``"mobile"``: ``speed``, the threshold of ``|F|/eta``, d0/t0.
            ``"nonaffine_displacement"``: ``components="y"`` records the y
            (transverse) component only (``values`` (B, N, 1); the loop then
            copies half as much), default ``"xy"``.

        Returns
        -------
        Recorder
            The registration (its ``next`` attribute is the next step due).

        Examples
        --------
        >>> from shearjam import random_packing, OverdampedShear
        >>> dyn = OverdampedShear(random_packing(32, 0.9, seed=0), rate=1e-2)
        >>> stress = []
        >>> _ = dyn.record("stress", 10, stress.append, batch=4)
        >>> dyn.run(50)
        True
        >>> [b.steps.tolist() for b in stress]
        [[0, 10, 20, 30], [40, 50]]
        """
        kind, interval, batch, options = check_record_args(kind, interval, callback, batch, options)
        if kind not in self.record_kinds:
            raise InputError(f"record kind {kind!r} needs the compiled path (a SoftDisks calculator); "
                             f"available here: {sorted(self.record_kinds)}")
        return self._recordings().add(kind, interval, callback, batch, self.nsteps, options, borrow)

    @property
    def record_kinds(self):
        """The kinds :meth:`record` offers on this driver's path (frozenset)."""
        return frozenset(RECORD_KINDS) if self.fast else frozenset(RECORD_KINDS) - FRAME_KINDS

    def flush_records(self):
        """Deliver every recorded sample still waiting in a partial batch."""
        if self._records:
            self._records.flush(self.dt)

    def _observers_due(self):
        return any((interval > 0 and self.nsteps % interval == 0)
                   or (interval <= 0 and self.nsteps == abs(interval))
                   for _, interval, _, _ in self.observers)

    def _record_generic(self):
        """Generic path: the samples due at this step, built from :meth:`frame`."""
        due = self._records.due(self.nsteps)
        if not due:
            return
        kinds = {r.kind for r in due}
        fields = set()
        if "stress" in kinds:
            fields |= {"pressure", "shear_stress"}
        if "nonaffine_displacement" in kinds:
            fields.add("nonaffine_displacement")
        fr = self.frame(fields)
        rows = {"steps": np.array([self.nsteps], np.int64), "strain": np.array([self._strain])}
        for r in due:
            if r.kind == "stress":
                r.add(dict(rows, pressure=np.array([fr.pressure]),
                           shear_stress=np.array([fr.shear_stress])), self.dt)
            else:
                nad = fr.nonaffine_displacement[None]
                r.add(dict(rows, values=nad if r.options["components"] == "xy" else nad[:, :, 1:]), self.dt)

    def call_observers(self):
        """Record (generic path), deliver waiting samples if an observer is due, call observers."""
        if self._records and not self.fast:
            self._record_generic()
        if self._observers_due():
            self.flush_records()
        super().call_observers()

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self):
        """A picklable snapshot from which :meth:`from_state_dict` continues bit for bit.

        Observers, recorders, trajectory and log files are not part of it;
        samples recorded so far are delivered (:meth:`flush_records`) first.
        """
        self.flush_records()
        atoms = self.atoms
        calc = atoms.calc
        k, alpha = self._contact_law() if isinstance(calc, SoftDisks) else (None, None)
        d = {
            "version": _STATE_VERSION,
            "numbers": atoms.numbers.copy(),
            "positions": atoms.positions.copy(),
            "cell": atoms.cell.array.copy(),
            "pbc": atoms.pbc.copy(),
            "info": dict(atoms.info),
            "radius_array": (atoms.arrays[RADIUS_ARRAY_KEY].copy()
                             if RADIUS_ARRAY_KEY in atoms.arrays else None),
            "radii": get_radii(atoms),
            "strain": self._strain,
            "time": self.time,
            "nsteps": self.nsteps,
            "nonaffine_displacement": self.nonaffine_displacement,
            "rate": self.rate, "dt": self.dt, "eta": self.eta, "skin": self.skin,
            "threads": self.threads, "tilt_remap": self.tilt_remap,
            "check_stability": self.check_stability, "fast": self.fast,
            "calculator": type(calc).__name__,
            "k": k, "alpha": alpha,
            "lambda_max": self._lambda_max,
            "stability_checked": self._stability_checked,
            "fast_state": None,
        }
        if self.fast and self._state_is_current():
            d["fast_state"] = self._state.to_dict()
            d["xy_ref"] = self._xy_ref
        return d

    @classmethod
    def from_state_dict(cls, state, *, calc=None, trajectory=None, logfile=None, loginterval=1,
                        append_trajectory=True, threads=None):
        """Rebuild a driver (and its atoms) from :meth:`state_dict`.

        ``calc`` is needed only when the saved driver used a calculator other
        than SoftDisks.
        """
        if not isinstance(state, dict) or state.get("version") != _STATE_VERSION:
            raise InputError("not a state_dict of this version of OverdampedShear")
        atoms = Atoms(numbers=state["numbers"], positions=state["positions"], cell=state["cell"],
                      pbc=state["pbc"])
        atoms.info.update(state["info"])
        if state["radius_array"] is not None:
            atoms.set_array(RADIUS_ARRAY_KEY, np.array(state["radius_array"]))
        if calc is None:
            if state["calculator"] != "SoftDisks":
                raise InputError(f"the saved driver used a {state['calculator']} calculator: pass calc=")
            calc = SoftDisks(k=state["k"], alpha=state["alpha"])
        atoms.calc = calc
        dyn = cls(atoms, state["rate"], dt=state["dt"], eta=state["eta"], trajectory=trajectory,
                  logfile=logfile, loginterval=loginterval, append_trajectory=append_trajectory,
                  threads=state["threads"] if threads is None else threads, skin=state["skin"],
                  tilt_remap=state["tilt_remap"], check_stability=state["check_stability"],
                  fast=state["fast"])
        dyn.nsteps = int(state["nsteps"])
        dyn._strain = float(state["strain"])
        dyn._nad = np.array(state["nonaffine_displacement"], dtype=np.float64)
        dyn._lambda_max = state["lambda_max"]
        dyn._stability_checked = state["stability_checked"]
        if state["fast_state"] is not None:
            Lx, Ly, _ = get_box(atoms)
            dyn._state = _FastState.from_dict(state["fast_state"], Lx, Ly, dyn.threads, dyn.skin)
            dyn._xy_ref = tuple(state["xy_ref"])
            dyn._remember_atoms()
        return dyn
