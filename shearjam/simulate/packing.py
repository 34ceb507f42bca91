"""Random bidisperse packings of soft disks as ``ase.Atoms``."""

import math
import numbers

import numpy as np
from ase import Atoms

from ..errors import InputError
from ..system import LARGE, SMALL, STRAIN_KEY, check_finite_positions, set_radius_table


def bidisperse_radii(size_ratio=1.4):
    """Radii (small, large) of the mixture with mean diameter d0 = 1.

    d_S = 2 / (1 + ratio), d_L = 2 ratio / (1 + ratio), so (d_S + d_L)/2 = 1.
    """
    d_small = 2.0 / (1.0 + size_ratio)
    return 0.5 * d_small, 0.5 * d_small * size_ratio


def random_packing(n, phi, *, size_ratio=1.4, seed=None):
    """Random bidisperse packing of n soft disks at packing fraction phi.

    Half the disks are small (species 1), half large (species 2) with
    diameter ratio ``size_ratio`` and mean diameter d0 = 1; the box side L
    follows from phi = sum_i pi R_i^2 / L^2.  Positions are uniform in the
    box (overlaps are allowed: relax with ``OverdampedShear(atoms, 0)``).

    Parameters
    ----------
    n : int
        Number of disks, even, at least 2.
    phi : float
        Packing fraction, 0 < phi < 1.
    size_ratio : float
        d_L / d_S, at least 1.
    seed : int or numpy Generator, optional
        Random seed of the positions.

    Returns
    -------
    ase.Atoms
        Numbers 1/2, radius table in ``atoms.info`` (see
        :mod:`shearjam.system`), cell rows a = (L, 0, 0), b = (0, L, 0),
        c = (0, 0, 1), pbc = (True, True, False), z = 0,
        ``info['shear_strain'] = 0``.

    Examples
    --------
    >>> from shearjam import random_packing
    >>> atoms = random_packing(16, 0.84, seed=1)
    >>> len(atoms), atoms.pbc.tolist()
    (16, [True, True, False])
    """
    if isinstance(n, bool) or not isinstance(n, numbers.Integral):
        raise InputError(f"n must be an integer, got {n!r}")
    n = int(n)
    if n < 2:
        raise InputError(f"n must be at least 2, got {n}")
    if n % 2:
        raise InputError(f"n must be even (equal numbers of small and large disks), got {n}")
    phi = float(phi)
    if not (0.0 < phi < 1.0):
        raise InputError(f"packing fraction phi must lie in (0, 1), got {phi}")
    size_ratio = float(size_ratio)
    if not (size_ratio >= 1.0 and math.isfinite(size_ratio)):
        raise InputError(f"size_ratio must be a finite number >= 1, got {size_ratio}")
    r_small, r_large = bidisperse_radii(size_ratio)
    L = math.sqrt(0.5 * n * math.pi * (r_small ** 2 + r_large ** 2) / phi)
    rng = np.random.default_rng(seed)
    positions = np.zeros((n, 3))
    positions[:, :2] = rng.uniform(0.0, L, size=(n, 2))
    numbers_ = np.repeat([SMALL, LARGE], n // 2)
    atoms = Atoms(numbers=numbers_, positions=positions,
                  cell=[[L, 0.0, 0.0], [0.0, L, 0.0], [0.0, 0.0, 1.0]],
                  pbc=(True, True, False))
    set_radius_table(atoms, {SMALL: r_small, LARGE: r_large})
    atoms.info[STRAIN_KEY] = 0.0
    check_finite_positions(atoms, "random_packing")
    return atoms
