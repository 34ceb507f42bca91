"""The one frame type every trajectory source is turned into.

Our driver (:meth:`shearjam.OverdampedShear.frame`), the file readers of
:mod:`shearjam.analysis` and plain arrays all produce :class:`Frame` objects,
so each observable has one code path whatever the source.

Units: lengths in d0, times in t0 = eta/k, stresses in k/d0 ... per length
(2D: force per unit length), strain dimensionless.

Accumulator protocol
--------------------
An observable that can run on the fly (inside the driver) or over a stored
trajectory is an object with

``requires``
    a frozenset of the optional :class:`Frame` field names it reads
    (e.g. ``{"velocities"}``); a source fills only what some attached
    observable requires, so an unrequested observable costs nothing;
``update(frame)``
    consume one frame (frames arrive in increasing time);

and is picklable (sweeps checkpoint it).  ``OverdampedShear.observe(obs,
interval)`` feeds such an object every ``interval`` steps.
"""

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

#: Optional fields a source may fill on request.
OPTIONAL_FIELDS = frozenset({
    "ids", "image", "nonaffine_displacement", "velocities", "forces",
    "radii", "pressure", "shear_stress", "contacts",
})


@dataclass
class Frame:
    """One snapshot of a 2D sheared system.

    Attributes
    ----------
    positions : ndarray, shape (N, 2)
        Cartesian positions wrapped into the sheared cell, d0.
    box : tuple of float
        ``(Lx, Ly, xy)``: cell rows a = (Lx, 0), b = (xy, Ly); xy is the
        Lees-Edwards tilt, d0.
    time : float
        Time since the start of the trajectory, t0 (NaN if unknown).
    strain : float
        Accumulated shear strain gamma (unbounded; NaN if unknown).
    step : int
        Integration step number (-1 if unknown).
    ids : ndarray of int, shape (N,), optional
        Particle identifiers; rows of every array are sorted by id, so frames
        of one trajectory are aligned row by row.
    image : ndarray of int, shape (N, 2), optional
        Image flags (LAMMPS convention): unwrapped x_u = x + ix Lx + iy xy,
        y_u = y + iy Ly.
    nonaffine_displacement : ndarray, shape (N, 2), optional
        Time integral of the non-affine velocity since the start, unwrapped, d0.
        Its y component is the unwrapped transverse displacement.
    velocities : ndarray, shape (N, 2), optional
        Non-affine velocities v_i - u(r_i), d0/t0 (for our overdamped model,
        F_i/eta).  The y component is unaffected by the affine flow.
    forces : ndarray, shape (N, 2), optional
        Contact forces, k d0.
    radii : ndarray, shape (N,), optional
        Disk radii, d0.
    pressure, shear_stress : float, optional
        2D virial pressure p and shear stress sigma (paper signs: both positive
        for repulsive contacts under positive rate), k (force per length).
    contacts : ndarray of int, shape (M, 2), optional
        Pairs i < j of overlapping disks.
    """

    positions: np.ndarray
    box: tuple
    time: float = float("nan")
    strain: float = float("nan")
    step: int = -1
    ids: Optional[np.ndarray] = None
    image: Optional[np.ndarray] = None
    nonaffine_displacement: Optional[np.ndarray] = None
    velocities: Optional[np.ndarray] = None
    forces: Optional[np.ndarray] = None
    radii: Optional[np.ndarray] = None
    pressure: Optional[float] = None
    shear_stress: Optional[float] = None
    contacts: Optional[np.ndarray] = None
    info: dict = field(default_factory=dict)

    @property
    def n_particles(self):
        """Number of particles N."""
        return int(self.positions.shape[0])
