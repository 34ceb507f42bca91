"""An MDAnalysis ``Universe`` (any format MDAnalysis reads) as frames.

MDAnalysis is optional: this module imports nothing from it, it only reads
the Universe it is given.  Each timestep's box ``dimensions``
``[A, B, C, alpha, beta, gamma]`` becomes shearjam's cell through its
vectors a = (A, 0), b = (B cos gamma, B sin gamma): ``Lx = A``,
``xy = B cos gamma``, ``Ly = B sin gamma`` (MDAnalysis stores dimensions in
float32, so the tilt is known to about 1e-7 B).  MDAnalysis's own GSD reader
(2.x) stores HOOMD's tilt factor xy as the angle alpha = arccos(xy) with
gamma = 90; that pattern is recognised and the tilt ``xy Ly`` recovered (read
``.gsd`` files directly with ``read_trajectory(path)`` where you can).  Positions are taken
relative to the origin 0 (MDAnalysis does not keep LAMMPS's ``xlo``, so a
dump whose box does not start at 0 shifts the affine flow by a constant).
Image flags are not available; the unwrapper follows the particles between
frames (see :mod:`shearjam.analysis.trajectory`).  ``atoms.ids`` order the
rows; ``atoms.types`` become ``info['types']`` (int when they look like one);
``atoms.radii`` (when the topology has them) give radii.
"""

import numpy as np

from ..errors import InputError
from ..frame import Frame
from ..system import wrap_positions
from .lammps import TiltStrain, nonaffine_velocities


def is_universe(obj):
    """Whether ``obj`` looks like an MDAnalysis Universe (without importing MDAnalysis)."""
    return hasattr(obj, "trajectory") and hasattr(obj, "atoms") and hasattr(obj.atoms, "positions")


def _types(atoms):
    try:
        types = np.asarray(atoms.types)
    except Exception:   # MDAnalysis's NoDataError: a topology without types
        return None
    try:
        return types.astype(np.int64)
    except ValueError:
        return types


def iter_universe(universe, *, timestep=None, rate=None, velocities="total"):
    """Yield :class:`~shearjam.frame.Frame` objects from an MDAnalysis Universe.

    Parameters
    ----------
    universe : MDAnalysis.Universe
    timestep : float, optional
        Time per step (t0) when the reader gives the step number
        (``ts.data['step']``, LAMMPS dumps), else time between frames; without
        it the reader's own ``ts.time`` is used.
    rate : float, optional
        Shear rate (1/t0), to make total velocities non-affine.
    velocities : {"total", "nonaffine"}
        What the velocities hold.
    """
    atoms = universe.atoms
    ids = np.asarray(atoms.ids, dtype=np.int64)
    order = np.argsort(ids, kind="stable")
    ids = ids[order]
    types = _types(atoms)
    try:
        radii = np.asarray(atoms.radii, dtype=float)[order]
    except Exception:   # NoDataError when the topology has no radii
        radii = None
    tilt_strain = TiltStrain()
    gsd_angles = type(universe.trajectory).__name__ == "GSDReader"
    for index, ts in enumerate(universe.trajectory):
        if ts.dimensions is None:
            raise InputError(f"Universe frame {index} has no box dimensions: a sheared cell is needed")
        a, b, _, alpha, _, gamma = (float(v) for v in ts.dimensions)
        lx = a
        if gsd_angles and abs(gamma - 90.0) < 1e-4 and abs(alpha - 90.0) > 1e-4:
            # MDAnalysis's GSD reader (2.x) sets the angles to arccos of HOOMD's tilt
            # factors (xy -> alpha) and B to Ly: undo that (a correct 2D tilt gives gamma)
            ly = b
            xy = b * np.cos(np.radians(alpha))
        else:
            xy = b * np.cos(np.radians(gamma))
            ly = b * np.sin(np.radians(gamma))
        if abs(xy) < 1e-12 * b:
            xy = 0.0
        # wrap into the sheared cell from the origin, as the other readers return positions
        pos, _ = wrap_positions(np.asarray(ts.positions, dtype=float)[order, :2], (lx, ly, xy))
        step = int(ts.data.get("step", ts.frame))
        if timestep is not None:
            time = (step if "step" in ts.data else index) * timestep
        else:
            time = float(ts.time)
        vel = None
        if ts.has_velocities:
            vel = nonaffine_velocities(np.array(ts.velocities, dtype=float)[order, :2], pos,
                                       rate, velocities)
        info = {"source": "MDAnalysis.Universe"}
        if types is not None:
            info["types"] = types[order]
        yield Frame(positions=pos, box=(lx, ly, xy), time=float(time),
                    strain=tilt_strain(xy, lx, ly), step=step, ids=ids, velocities=vel,
                    radii=radii, info=info)
