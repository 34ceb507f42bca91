"""Contacts of disks in a sheared periodic cell, and the virial stress they carry.

Used when a frame brings radii but neither contacts nor stresses (files from
other codes).  The virial assumes shearjam's contact law: harmonic repulsion
``f_ij = k delta_ij n_ij`` (the paper's model); frames of other force laws must
carry their own ``pressure`` and ``shear_stress``.
"""

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from ..system import nearest_image, stress_from_virial, wrap_positions

__all__ = ["nearest_image", "find_contacts", "virial_stress"]


def find_contacts(positions, radii, box):
    """Pairs ``i < j`` of overlapping disks, shape (M, 2).

    A k-d tree on the cell folded to a rectangle, with ghost images of the
    disks near the y boundaries at their sheared positions ``(x +- xy, y +- Ly)``.
    """
    lx, ly, xy = box
    radii = np.asarray(radii, dtype=float)
    n = positions.shape[0]
    rc = 2.0 * float(radii.max())
    if lx <= 2 * rc or ly <= 2 * rc:
        raise InputError("box is too small for the contact search (L <= 2 * largest diameter)")
    wrapped, _ = wrap_positions(positions, box)
    x, y = np.mod(wrapped[:, 0], lx), wrapped[:, 1]      # the rectangle [0, Lx) x [0, Ly) is a unit cell too
    low, high = np.flatnonzero(y < rc), np.flatnonzero(y > ly - rc)
    ex = np.concatenate([x, x[low] + xy, x[high] - xy])
    ey = np.concatenate([y, y[low] + ly, y[high] - ly]) + rc
    owner = np.concatenate([np.arange(n), low, high])
    tree = cKDTree(np.column_stack([np.mod(ex, lx), ey]), boxsize=[lx, ly + 3 * rc])
    pairs = tree.query_pairs(rc, output_type="ndarray")
    if pairs.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    i, j = owner[pairs[:, 0]], owner[pairs[:, 1]]
    keep = i != j
    pairs = np.unique(np.sort(np.column_stack([i[keep], j[keep]]), axis=1), axis=0)
    d = nearest_image(positions[pairs[:, 0]] - positions[pairs[:, 1]], box)
    dist = np.hypot(d[:, 0], d[:, 1])
    return pairs[dist < radii[pairs[:, 0]] + radii[pairs[:, 1]]].astype(np.int64)


def virial_stress(positions, radii, box, contacts=None, stiffness=1.0):
    """Virial pressure and shear stress of harmonic disks.

    ``tau_ab = (1/(Lx Ly)) sum_{i<j} f_ij,a r_ij,b`` with ``f_ij = k delta_ij
    n_ij``, ``r_ij = r_i - r_j``; ``p = (tau_xx + tau_yy)/2``,
    ``sigma = -tau_xy`` (both positive for repulsive contacts sheared at a
    positive rate).  Units: k (force per length in 2D).

    Returns
    -------
    pressure, shear_stress : float
    """
    lx, ly, _ = box
    if contacts is None:
        contacts = find_contacts(positions, radii, box)
    contacts = np.asarray(contacts, dtype=np.int64).reshape(-1, 2)
    if contacts.shape[0] == 0:
        return 0.0, 0.0
    i, j = contacts[:, 0], contacts[:, 1]
    r = nearest_image(positions[i] - positions[j], box)
    dist = np.hypot(r[:, 0], r[:, 1])
    overlap = np.clip(radii[i] + radii[j] - dist, 0.0, None)
    f = (stiffness * overlap / dist)[:, None] * r
    w = f.T @ r
    p, sigma, _ = stress_from_virial((w[0, 0], w[1, 1], 0.5 * (w[0, 1] + w[1, 0])), lx * ly)
    return p, sigma
