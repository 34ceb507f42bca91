"""Conventions shared by every part of shearjam: disk radii and the sheared cell.

This module is deliberately tiny and depends only on numpy, so that the
analysis can read radii and boxes without importing the simulator.

Radii
-----
Disks carry their species in ``atoms.numbers`` (1 = small, 2 = large for the
bidisperse mixture) and a radius per species in ``atoms.info['radius_table']``,
stored as the string ``"1:0.4166666667,2:0.5833333333"`` because that survives
both ASE ``.traj`` (which drops custom per-atom arrays but keeps ``info``) and
extxyz.  A per-atom array ``atoms.arrays['radius']`` (set with
``atoms.set_array('radius', r)``), when present, overrides the table; it is the
way to describe polydisperse systems (it survives extxyz, not ``.traj``).

Cell
----
2D systems live in a rank-3 ASE cell with rows a = (Lx, 0, 0), b = (xy, Ly, 0),
c = (0, 0, 1) and ``pbc = (True, True, False)``; xy is the Lees-Edwards tilt
(LAMMPS's tilt factor).  The accumulated shear strain, which tilt remaps lose,
is ``atoms.info['shear_strain']``.
"""

import numpy as np

from .errors import InputError

RADIUS_TABLE_KEY = "radius_table"
RADIUS_ARRAY_KEY = "radius"
STRAIN_KEY = "shear_strain"

#: Species numbers of the bidisperse mixture.
SMALL, LARGE = 1, 2


def format_radius_table(table):
    """Serialise ``{species: radius}`` to the string stored in ``atoms.info``."""
    return ",".join(f"{int(z)}:{float(r)!r}" for z, r in sorted(table.items()))


def parse_radius_table(text):
    """Parse the string written by :func:`format_radius_table` to a dict."""
    if isinstance(text, dict):
        return {int(z): float(r) for z, r in text.items()}
    table = {}
    try:
        for item in str(text).split(","):
            z, r = item.split(":")
            table[int(z)] = float(r)
    except ValueError:
        raise InputError(f"malformed radius table {text!r}; expected 'Z:R,Z:R'") from None
    return table


def set_radius_table(atoms, table):
    """Store a radius per species (units of d0) in ``atoms.info``."""
    atoms.info[RADIUS_TABLE_KEY] = format_radius_table(table)


def get_radii(atoms):
    """Radius of every disk, units of d0.

    The per-atom array ``'radius'`` wins over the species table.

    Raises
    ------
    InputError
        If the atoms carry neither, or a species is missing from the table,
        or a radius is not positive and finite.
    """
    if RADIUS_ARRAY_KEY in atoms.arrays:
        radii = np.asarray(atoms.arrays[RADIUS_ARRAY_KEY], dtype=float).reshape(-1)
    elif RADIUS_TABLE_KEY in atoms.info:
        table = parse_radius_table(atoms.info[RADIUS_TABLE_KEY])
        numbers = atoms.numbers
        missing = set(np.unique(numbers).tolist()) - set(table)
        if missing:
            raise InputError(f"species {sorted(missing)} have no entry in the radius table")
        radii = np.array([table[z] for z in numbers.tolist()], dtype=float)
    else:
        raise InputError(
            "atoms carry no disk radii: set atoms.set_array('radius', r) or "
            "atoms.info['radius_table'] (see shearjam.system)")
    if radii.shape[0] != len(atoms) or not np.all(np.isfinite(radii)) or np.any(radii <= 0):
        raise InputError("disk radii must be positive and finite, one per atom")
    return radii


def get_box(atoms):
    """Return ``(Lx, Ly, xy)`` of a cell in shearjam's 2D convention.

    Raises
    ------
    InputError
        If the cell is not of the form a = (Lx, 0, 0), b = (xy, Ly, 0), c = (0, 0, Lz).
    """
    cell = np.asarray(atoms.get_cell(), dtype=float)
    off = [cell[0, 1], cell[0, 2], cell[1, 2], cell[2, 0], cell[2, 1]]
    if np.any(np.abs(off) > 1e-12 * max(1.0, abs(cell[0, 0]))) or cell[0, 0] <= 0 or cell[1, 1] <= 0:
        raise InputError(
            "cell must have rows a=(Lx,0,0), b=(xy,Ly,0), c=(0,0,Lz) (2D sheared cell convention)")
    return float(cell[0, 0]), float(cell[1, 1]), float(cell[1, 0])


def get_shear_strain(atoms):
    """Accumulated shear strain gamma stored on the atoms (0 if never sheared)."""
    return float(atoms.info.get(STRAIN_KEY, 0.0))


def virial_stress(virial, area):
    """Pressure, shear stress and ASE stress of a summed contact virial.

    The one rule from the virial to the stresses, shared by the SoftDisks
    calculator, the driver's frames and the analysis.

    Parameters
    ----------
    virial : sequence of 3 floats
        (W_xx, W_yy, W_xy) = sum over contacts of f_ij,a d_ij,b (not divided
        by the area), k d0^2.
    area : float
        Cell area Lx Ly, d0^2.

    Returns
    -------
    pressure : float
        p = (tau_xx + tau_yy) / 2, tau = W / area, units of k.
    shear_stress : float
        sigma = -tau_xy (positive for repulsive contacts under positive rate).
    ase_stress : ndarray, shape (6,)
        ASE's Voigt stress (xx, yy, zz, yz, xz, xy) = -tau (tension
        positive), so p = -(s_xx + s_yy)/2 and sigma = s_xy.
    """
    txx, tyy, txy = (float(w) / area for w in virial)
    return 0.5 * (txx + tyy), -txy, np.array([-txx, -tyy, 0.0, 0.0, 0.0, -txy])


def check_finite_positions(atoms, what="atoms"):
    """Refuse NaN or inf positions with a one-line error naming the first bad disk."""
    pos = np.asarray(atoms.positions)
    bad = ~np.isfinite(pos[:, :2]).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{what}: disk {i} has a non-finite position {pos[i, :2].tolist()} "
                         f"({int(bad.sum())} disk(s) in all); NaN/inf positions cannot be simulated")
