"""Relaxation of a packing at zero shear rate: overdamped steepest descent or ASE's FIRE.

A random packing has deep overlaps; before shearing it the overlaps are
relaxed until the largest force on a disk is below a tolerance.  The
sheared warm-up erases the starting state, so the start only has to be
stable (see ``docs/simulate.md``, "Relaxation"): :func:`relax` stops at the
tolerance or at its step cap, and says so with a
:class:`~shearjam.errors.ConvergenceWarning` when the cap comes first.
"""

import math
import numbers
import time
import warnings
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import ConvergenceWarning, InputError
from ..system import get_box
from . import _kernels as K
from .calculator import SoftDisks

#: Relaxation methods of :func:`relax`.
METHODS = ("overdamped", "fire")


@dataclass(frozen=True)
class RelaxResult:
    """What a relaxation did.

    Attributes
    ----------
    method : str
        ``"overdamped"`` or ``"fire"``.
    steps : int
        Steps taken (force evaluations for FIRE).
    max_force : float
        Largest force on a disk, ``max_i |F_i|``, at the end, k d0 (NaN if no step ran).
    force_tol : float
        The tolerance asked for, k d0.
    converged : bool
        Whether ``max_force < force_tol``.
    wall_s : float
        Wall time, s.
    """

    method: str
    steps: int
    max_force: float
    force_tol: float
    converged: bool
    wall_s: float

    def to_dict(self):
        """The fields as a plain dict."""
        return asdict(self)


def max_force(atoms):
    """Largest force on a disk, ``max_i |F_i|`` (the norm, as ASE's ``fmax``), k d0."""
    f = atoms.get_forces()[:, :2]
    return float(np.sqrt(np.einsum("ij,ij->i", f, f).max())) if len(f) else 0.0


def relax(atoms, *, force_tol=1e-6, max_steps=20000, method="overdamped", dt=0.1, eta=1.0,
          check_every=500, warn=True):
    """Relax ``atoms`` at zero shear rate until ``max_i |F_i| < force_tol`` or ``max_steps``.

    Parameters
    ----------
    atoms : ase.Atoms
        2D disks with a :class:`SoftDisks` calculator (attached if missing);
        relaxed in place.  The strain in ``atoms.info`` is left as it is.
    force_tol : float
        Stop once the largest force on a disk is below this, k d0.
    max_steps : int
        Step cap (overdamped steps, or FIRE force evaluations); 0 does nothing.
    method : {"overdamped", "fire"}
        ``"overdamped"``: the driver :class:`OverdampedShear` at rate 0 (the
        compiled loop; forces checked every ``check_every`` steps, so it may
        run up to ``check_every - 1`` steps past the tolerance).
        ``"fire"``: ASE's FIRE minimiser (one Python step per force call,
        with ``dt`` as its initial step, in the driver's time unit).
    dt : float
        Time step of the overdamped relaxation (checked for stability like
        any run), and the initial FIRE step.
    eta : float
        Drag coefficient of the overdamped relaxation.
    check_every : int
        Overdamped steps between two force checks.
    warn : bool
        Issue a :class:`~shearjam.errors.ConvergenceWarning` when the cap is
        hit before the tolerance.

    Returns
    -------
    RelaxResult

    Examples
    --------
    >>> from shearjam.simulate import random_packing, relax
    >>> atoms = random_packing(64, 0.9, seed=0)
    >>> res = relax(atoms, force_tol=1e-3)
    >>> res.converged, res.max_force < 1e-3
    (True, True)
    """
    from .driver import OverdampedShear

    if method not in METHODS:
        raise InputError(f"relaxation method must be one of {', '.join(METHODS)}, got {method!r}")
    force_tol = float(force_tol)
    if not (force_tol > 0.0 and math.isfinite(force_tol)):
        raise InputError(f"relaxation force tolerance must be > 0, got {force_tol}")
    for name, value in (("max_steps", max_steps), ("check_every", check_every)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
            raise InputError(f"{name} must be a non-negative integer, got {value!r}")
    if check_every < 1:
        raise InputError("check_every must be at least 1")
    if atoms.calc is None:
        atoms.calc = SoftDisks()
    t0 = time.perf_counter()
    steps = 0
    fmax = float("nan")
    if max_steps > 0 and method == "overdamped":
        dyn = OverdampedShear(atoms, 0.0, dt=dt, eta=eta)
        while steps < max_steps:
            n = min(check_every, max_steps - steps)
            dyn.run(n)
            steps += n
            fmax = max_force(atoms)
            if fmax < force_tol:
                break
    elif max_steps > 0:
        steps, fmax = _fire(atoms, force_tol, max_steps, dt)
    result = RelaxResult(method=method, steps=steps, max_force=fmax, force_tol=force_tol,
                         converged=bool(fmax < force_tol), wall_s=time.perf_counter() - t0)
    if warn and max_steps > 0 and not result.converged:
        warnings.warn(f"relaxation ({method}) hit its cap of {max_steps} steps with max force "
                      f"{fmax:.3g} k d0 above the tolerance {force_tol:g}; raise the cap or the "
                      "tolerance (the sheared warm-up erases the start)", ConvergenceWarning, stacklevel=2)
    return result


def _fire(atoms, force_tol, max_steps, dt):
    """ASE's FIRE to ``force_tol``; positions wrapped back into the sheared cell afterwards."""
    from ase.optimize import FIRE

    opt = FIRE(atoms, dt=dt, logfile=None)
    opt.run(fmax=force_tol, steps=max_steps)
    Lx, Ly, xy = get_box(atoms)
    pos = np.array(atoms.positions[:, :2], dtype=np.float64)
    K.wrap_positions(pos, Lx, Ly, xy)
    new = atoms.positions.copy()
    new[:, :2] = pos
    atoms.positions = new
    return int(opt.nsteps), max_force(atoms)
