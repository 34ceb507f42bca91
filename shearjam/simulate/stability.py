"""Stability and accuracy policy of forward Euler for overdamped disks.

Everything that decides whether a time step is acceptable lives here:

- the explicit-Euler limit dt lambda_max / eta < 2 (:func:`euler_limit`,
  :func:`check_time_step`), with lambda_max bounded by Gershgorin and
  computed by Lanczos (:mod:`.pairs`);
- the stable step that ``dt="auto"`` picks (:func:`auto_time_step`);
- the accuracy limits on the strain and the non-affine displacement per
  step (:data:`MAX_STRAIN_PER_STEP`, :data:`MAX_DISPLACEMENT_PER_STEP`),
  beyond which the driver warns (:class:`~shearjam.errors.AccuracyWarning`)
  and a scene file is refused;
- the cost guard on absurd step counts (:data:`MAX_STEPS`, :func:`check_step_count`);
- the one-line :class:`~shearjam.errors.NumericalInstabilityError` that
  names the cause and a stable dt (:func:`instability`).

Time units: the integrator uses dt / eta and the forces k delta^(alpha-1)
as given, so dt is in the time unit of the numbers eta and k (t0 = eta/k
when k = eta = 1).  Messages state a dt also as a multiple of t0 = eta/k
whenever k/eta is not 1.
"""

import math

import numpy as np
from ase import Atoms

from ..errors import InputError, NumericalInstabilityError
from ..system import check_finite_positions, get_box, get_radii, get_shear_strain
from .pairs import coincident_pairs, evaluate_contacts, gershgorin_bound, largest_hessian_eigenvalue, \
    pair_list

#: Largest strain per step rate*dt beyond which the driver warns and a scene
#: is refused.  Measured by ``benchmarks/check_step_accuracy.py`` (N = 1024,
#: phi = 0.84; docs/simulate.md): the strain-per-step part of the bias of mean
#: p and sigma is below 1% up to rate*dt ~ 0.1 (rate 10), and rate*dt <= 0.01
#: keeps the whole bias at that of dt itself (dt = 0.1: +1..3% in p,
#: +1.5..6% in sigma at rates 0.01..0.1; dt = 0.05: within the errors).
MAX_STRAIN_PER_STEP = 0.01

#: Largest non-affine step max_i |F_i| dt / eta, d0, of a sheared run before
#: the driver warns.  Runs within MAX_STRAIN_PER_STEP stay below 0.02 d0 in
#: steady shear (same script); 0.05 d0 is a second line of defence for the
#: cases the strain per step does not see (stiff or unrelaxed contacts).
MAX_DISPLACEMENT_PER_STEP = 0.05

#: Steps a single ``run_strain`` (or a scene) may take before it is refused as
#: a probable mistake (1e9 steps is about 4 core-hours at N = 1024).
MAX_STEPS = 10 ** 9

#: Fraction of the explicit-Euler limit 2 eta / lambda_max that ``dt="auto"``
#: takes: a quarter, close to what dt = 0.1 is for relaxed harmonic packings
#: at k = 1 (lambda_max ~ 5.6 k: 28%), whose bias is measured in docs/simulate.md.
AUTO_FRACTION = 0.25

#: lambda_max assumed by ``dt="auto"`` at least, k/d0^2: two harmonic contacts
#: per disk, so that a dilute start does not get a step that the first
#: collisions make unstable.
AUTO_LAMBDA_FLOOR = 4.0


def format_dt(dt, t0, digits=".3g"):
    """``dt`` as the driver takes it, followed by its value in t0 = eta/k when t0 is not 1."""
    if t0 is None or t0 == 1.0:
        return format(dt, digits)
    return f"{dt:{digits}} ({dt / t0:.3g} t0)"


def instability(step, strain, cause, dt, eta, lambda_max, k=1.0):
    """The NumericalInstabilityError of ``cause``, suggesting min(dt/2, 1.6 eta/lambda_max).

    ``k`` (None: unknown, another calculator) only sets how dt is stated.
    """
    stable = dt / 2.0
    if lambda_max:
        stable = min(stable, 1.6 * eta / lambda_max)
    t0 = None if k is None else eta / k
    if t0 == 1.0:
        advice = f"try dt <= {stable:.3g} t0 (now {dt})"
    else:
        unit = "" if t0 is None else f"; t0 = eta/k = {t0:.3g}"
        advice = f"try dt <= {format_dt(stable, t0)} (now {format_dt(dt, t0, '')}{unit})"
    msg = f"numerical instability at step {step} (strain {strain:.6g}): {cause}; {advice}"
    return NumericalInstabilityError(msg, step=step, cause=cause, stable_dt=stable)


def contact_pairs(atoms, step, strain, dt, eta, k=1.0):
    """Pair list of ``atoms``; refuses coincident centres (the force direction is undefined)."""
    Lx, Ly, xy = get_box(atoms)
    plist = pair_list(atoms.positions[:, :2], get_radii(atoms), Lx, Ly, xy)
    same = coincident_pairs(plist)
    if len(same):
        i, j = same[0]
        raise instability(step, strain, f"disks {i} and {j} have coincident centres (the contact "
                          "force direction is undefined); displace one of them", dt, eta, None, k)
    return plist


def euler_limit(plist, k, alpha, dt, eta, exact=False):
    """(lambda_max, cause): the explicit-Euler test dt lambda_max / eta < 2 for ``plist``.

    The cheap Gershgorin bound is tried first and returned as lambda_max when
    it already proves dt stable (unless ``exact``); otherwise Lanczos gives
    lambda_max (absolute units: it includes k).  ``cause`` is None when dt
    is stable, else the reason it is not, with lambda_max stated in units of
    k/d0^2 and dt in t0 = eta/k.
    """
    bound = gershgorin_bound(plist, k, alpha)
    if bound == 0.0:                   # no contacts: nothing limits dt (and Lanczos has no start)
        return 0.0, None
    if not exact and dt * bound / eta < 2.0:     # cheap sufficient condition
        return bound, None
    lam = largest_hessian_eigenvalue(plist, k, alpha)
    if dt * lam / eta < 2.0:
        return lam, None
    res = evaluate_contacts(plist, k, alpha, contacts=False)
    zmax = int(res["contact_numbers"].max()) if plist.pos.shape[0] else 0
    t0 = eta / k
    return lam, (f"dt = {format_dt(dt, t0, '')} exceeds the explicit-Euler limit 2 eta/lambda_max "
                 f"= {format_dt(2 * eta / lam, t0)} (lambda_max = {lam / k:.3g} k/d0^2 with k = {k}, "
                 f"alpha = {alpha}, up to {zmax} contacts per disk)")


def _contact_law_of(atoms, k, alpha):
    from .calculator import SoftDisks, check_contact_law
    calc = atoms.calc if isinstance(atoms.calc, SoftDisks) else None
    if k is None:
        k = calc.parameters["k"] if calc else 1.0
    if alpha is None:
        alpha = calc.parameters["alpha"] if calc else 2.0
    return check_contact_law(k, alpha)


def _check_positive(dt, eta):
    dt, eta = float(dt), float(eta)
    if not (dt > 0.0 and math.isfinite(dt)):
        raise InputError(f"time step dt must be positive, got {dt}")
    if not (eta > 0.0 and math.isfinite(eta)):
        raise InputError(f"drag coefficient eta must be positive, got {eta}")
    return dt, eta


def check_time_step(atoms, dt, *, k=None, alpha=None, eta=1.0):
    """Largest stable time step of explicit Euler for a configuration; refuse dt beyond it.

    The same test :class:`OverdampedShear` makes before its first step
    (``check_stability=True``), without building a driver or taking a step:
    forward Euler of the overdamped dynamics is stable while
    dt lambda_max / eta < 2, where lambda_max is the largest eigenvalue of the
    contact Hessian of ``atoms`` (computed by Lanczos; about 2 k z for
    harmonic disks with z contacts, growing with overlap for alpha > 2).

    Parameters
    ----------
    atoms : ase.Atoms
        2D disks in the cell convention of :mod:`shearjam.system` (radii set).
    dt : float
        Time step to check, in the time unit of eta and k (t0 = eta/k when
        k = eta = 1).
    k : float, optional
        Contact stiffness (the force scale of the model; t0 = eta/k).
        Default: that of the attached :class:`SoftDisks` calculator, else 1.
    alpha : float, optional
        Contact-law exponent (2 harmonic, 2.5 Hertzian).  Default: that of
        the attached SoftDisks calculator, else 2.
    eta : float
        Drag coefficient, as given to the driver.

    Returns
    -------
    float
        The explicit-Euler limit 2 eta / lambda_max, same unit as dt
        (``inf`` without contacts): any dt strictly below it passes the
        driver's up-front check.  It holds for this configuration; contacts
        formed later are checked by the driver at its list builds.

    Raises
    ------
    NumericalInstabilityError
        If dt is not below the limit (``err.cause`` names lambda_max, k, alpha
        and the contact numbers; ``err.stable_dt`` = min(dt/2, 1.6 eta /
        lambda_max) is the value the driver suggests), or two disk centres
        coincide.  ``err.step`` is 0.
    InputError
        Non-positive dt, eta or k, alpha < 2, non-finite positions, or atoms
        without a valid cell or radii.

    Examples
    --------
    >>> from shearjam.simulate import random_packing, check_time_step
    >>> atoms = random_packing(64, 0.9, seed=0)
    >>> limit = check_time_step(atoms, 0.1)
    >>> 0.1 < limit < 1.0
    True
    """
    dt, eta = _check_positive(dt, eta)
    if not isinstance(atoms, Atoms):
        raise InputError("check_time_step needs an ase.Atoms object")
    k, alpha = _contact_law_of(atoms, k, alpha)
    get_box(atoms)
    check_finite_positions(atoms)
    strain = get_shear_strain(atoms)
    plist = contact_pairs(atoms, 0, strain, dt, eta, k)
    lam, cause = euler_limit(plist, k, alpha, dt, eta, exact=True)
    if cause:
        raise instability(0, strain, cause, dt, eta, lam, k)
    return 2.0 * eta / lam if lam > 0.0 else math.inf


def auto_time_step(atoms, *, rate=0.0, k=None, alpha=None, eta=1.0, fraction=AUTO_FRACTION):
    """The time step ``dt="auto"`` picks: stable for the current contacts, accurate for ``rate``.

    dt = min(fraction 2 eta / max(lambda_max, AUTO_LAMBDA_FLOOR k),
    ``MAX_STRAIN_PER_STEP / |rate|``), lambda_max the largest eigenvalue of the
    contact Hessian of ``atoms`` (Lanczos, as :func:`check_time_step`).
    The floor keeps a dilute start from getting a step that its first
    collisions make unstable; the driver still checks every list build.

    Parameters
    ----------
    atoms : ase.Atoms
        2D disks (radii set, cell in shearjam's convention).
    rate : float
        Shear rate the step will be used at (0: no accuracy limit).
    k, alpha : float, optional
        Contact law; default that of an attached SoftDisks, else (1, 2).
    eta : float
        Drag coefficient.
    fraction : float
        Fraction of the explicit-Euler limit, in (0, 1).

    Returns
    -------
    float
        The time step, in the time unit of eta and k.

    Examples
    --------
    >>> from shearjam.simulate import random_packing, auto_time_step
    >>> atoms = random_packing(64, 0.9, seed=0)
    >>> dt = auto_time_step(atoms, k=10.0)        # ten times stiffer than k = 1
    >>> 0.001 < dt < 0.02
    True
    """
    _, eta = _check_positive(1.0, eta)
    if not (0.0 < float(fraction) < 1.0):
        raise InputError(f"fraction of the Euler limit must lie in (0, 1), got {fraction}")
    k, alpha = _contact_law_of(atoms, k, alpha)
    check_finite_positions(atoms)
    strain = get_shear_strain(atoms)
    plist = contact_pairs(atoms, 0, strain, 1.0, eta, k)
    lam = largest_hessian_eigenvalue(plist, k, alpha) if plist.n_pairs else 0.0
    dt = float(fraction) * 2.0 * eta / max(lam, AUTO_LAMBDA_FLOOR * k)
    rate = abs(float(rate))
    if rate > 0.0:
        dt = min(dt, MAX_STRAIN_PER_STEP / rate)
    return dt


def check_step_count(steps, max_steps, what):
    """Refuse a run of more than ``max_steps`` steps (None: no limit) with one line."""
    if max_steps is not None and steps > max_steps:
        raise InputError(f"{what} needs {steps:.3g} steps, more than max_steps = {max_steps:.3g}; "
                         "raise the rate or dt, shorten the strain, or pass a larger max_steps "
                         "(None: no limit) if you mean it")
