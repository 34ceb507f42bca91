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
is ``atoms.info['shear_strain']``.  The geometry of that cell -- tilt
reduction, wrapping with image flags, nearest images -- is written once here
(:func:`reduce_tilt`, :func:`wrap_positions`, :func:`nearest_image`) for
every Python caller; the simulator's compiled loop has bit-identical numba
twins in ``shearjam.simulate._kernels`` (tested to agree).
"""

import math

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


def stress_from_virial(virial, area):
    """Pressure, shear stress and ASE stress of a summed contact virial.

    The one rule from the virial to the stresses, shared by the SoftDisks
    calculator, the driver's frames and the analysis.

    Parameters
    ----------
    virial : sequence of 3 floats, or array_like of shape (..., 3)
        (W_xx, W_yy, W_xy) = sum over contacts of f_ij,a d_ij,b (not divided
        by the area), k d0^2; several virials (rows of a recorded batch) at once.
    area : float
        Cell area Lx Ly, d0^2.

    Returns
    -------
    pressure : float or ndarray
        p = (tau_xx + tau_yy) / 2, tau = W / area, units of k.
    shear_stress : float or ndarray
        sigma = -tau_xy (positive for repulsive contacts under positive rate).
    ase_stress : ndarray, shape (6,) or (..., 6)
        ASE's Voigt stress (xx, yy, zz, yz, xz, xy) = -tau (tension
        positive), so p = -(s_xx + s_yy)/2 and sigma = s_xy.
    """
    w = np.asarray(virial, dtype=float)
    if w.ndim == 1:
        txx, tyy, txy = (float(v) / area for v in w)
        return 0.5 * (txx + tyy), -txy, np.array([-txx, -tyy, 0.0, 0.0, 0.0, -txy])
    txx, tyy, txy = (w[..., c] / area for c in range(3))
    zero = np.zeros_like(txx)
    return 0.5 * (txx + tyy), -txy, np.stack([-txx, -tyy, zero, zero, zero, -txy], axis=-1)


def check_finite_positions(atoms, what="atoms"):
    """Refuse NaN or inf positions with a one-line error naming the first bad disk."""
    pos = np.asarray(atoms.positions)
    # a finite sum of all coordinates means no NaN/inf among them (1 ms against 19 for the
    # test per disk at N = 1e6, at the start of every run); else the exact test on x and y
    if np.isfinite(pos.sum()):
        return
    bad = ~np.isfinite(pos[:, :2]).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{what}: disk {i} has a non-finite position {pos[i, :2].tolist()} "
                         f"({int(bad.sum())} disk(s) in all); NaN/inf positions cannot be simulated")


def reduce_tilt(xy, lx):
    """The lattice-equivalent tilt in [-Lx/2, Lx/2) of a cell with rows (Lx, 0), (xy, Ly), d0."""
    xy = float(xy) - lx * math.floor(float(xy) / lx + 0.5)
    if xy >= 0.5 * lx:
        xy -= lx
    elif xy < -0.5 * lx:
        xy += lx
    return xy


def wrap_positions(positions, box):
    """Positions wrapped into the sheared cell, and their image flags.

    Parameters
    ----------
    positions : array_like, shape (N, 2) or (N, 3)
        Cartesian positions (any image), d0; only x and y are used.
    box : tuple
        ``(Lx, Ly, xy)``, the cell rows a = (Lx, 0) and b = (xy, Ly).

    Returns
    -------
    wrapped : ndarray, shape (N, 2)
        Positions inside the cell: 0 <= y < Ly and 0 <= x - y xy/Ly < Lx.
    image : ndarray of int64, shape (N, 2)
        (ix, iy) with positions = wrapped + ix a + iy b (LAMMPS's convention:
        x_u = x + ix Lx + iy xy, y_u = y + iy Ly).
    """
    lx, ly, xy = (float(v) for v in box)
    pos = np.asarray(positions, dtype=np.float64)
    iy = np.floor(pos[:, 1] / ly)
    y = pos[:, 1] - iy * ly
    x = pos[:, 0] - iy * xy
    top = y >= ly                     # rounding of a tiny negative y
    y = np.where(top, y - ly, y)
    x = np.where(top, x - xy, x)
    iy = iy + top
    ix = np.floor((x - y / ly * xy) / lx)
    x = x - ix * lx
    return np.column_stack([x, y]), np.column_stack([ix, iy]).astype(np.int64)


def nearest_image(d, box):
    """Nearest-image separations of ``d`` (..., 2) in the sheared cell ``box = (Lx, Ly, xy)``.

    The row image first (``|d_y| <= Ly/2``, shifting x by the tilt), then the
    column image (``|d_x| <= Lx/2``).
    """
    lx, ly, xy = box
    d = np.array(d, dtype=float, copy=True)
    shift = np.round(d[..., 1] / ly)
    d[..., 1] -= shift * ly
    d[..., 0] -= shift * xy
    d[..., 0] -= np.round(d[..., 0] / lx) * lx
    return d
