"""HOOMD-blue GSD trajectories (``*.gsd``) as frames, through the ``gsd`` package.

HOOMD's box is ``[Lx, Ly, Lz, xy, xz, yz]`` with *tilt factors*: the cell
vectors are a1 = (Lx, 0), a2 = (xy Ly, Ly), so the tilt as a length (LAMMPS's
and shearjam's ``xy``) is ``xy * Ly``.  Positions are centred on the origin
(the cell spans ``-(a1 + a2)/2 .. (a1 + a2)/2``); they are shifted to the cell
origin so that the affine flow is ``u = rate * y`` as for LAMMPS dumps.  Image
flags follow the same convention as LAMMPS (``r + ix a1 + iy a2`` continuous).
``gsd.hoomd`` omits a chunk equal to its default or to frame 0, so image
flags, velocities and diameters are read (defaults included) when some frame
of the file stores them, and are absent otherwise (without images the
unwrapper follows the particles between frames).  ``particles/diameter`` gives
radii (d/2) when stored; type ids become ``info['types']`` = typeid + 1 (the
LAMMPS numbering, so ``radii={1: ..., 2: ...}`` reads the same for both) and
the names ``info['type_names']``.  Scalars logged under ``log/`` are in
``info['log']`` (array entries as ``name[i]``, counting from 0).
"""

import os

import numpy as np

from ..errors import InputError, TrajectoryError
from ..frame import Frame
from .lammps import TiltStrain, nonaffine_velocities


def _gsd_open(path):
    try:
        import gsd.hoomd
    except ImportError:
        raise InputError("reading GSD files needs the gsd package: pip install 'shearjam[gsd]'") from None
    try:
        return gsd.hoomd.open(path, mode="r")
    except Exception as exc:   # gsd raises RuntimeError/OSError kinds on a bad file
        raise TrajectoryError(f"{path}: not a readable GSD file ({type(exc).__name__}: {exc})",
                              frame=0) from None


def _log_scalars(snap):
    out = {}
    for key, value in getattr(snap, "log", {}).items():
        arr = np.asarray(value).reshape(-1)
        if arr.size == 1:
            out[key] = float(arr[0])
        else:
            for k, v in enumerate(arr):
                out[f"{key}[{k}]"] = float(v)
    return out


def iter_gsd(path, *, timestep=None, rate=None, velocities="total"):
    """Yield :class:`~shearjam.frame.Frame` objects from a HOOMD-blue GSD file.

    Parameters
    ----------
    path : str or os.PathLike
    timestep : float, optional
        HOOMD's integration time step (t0); ``time = step * timestep``
        (``configuration/step``).  Without it ``time`` is NaN.
    rate : float, optional
        Shear rate (1/t0), to make total velocities non-affine.
    velocities : {"total", "nonaffine"}
        What ``particles/velocity`` holds.

    Yields
    ------
    Frame
        ids 1..N (GSD rows are the particles' tags), box ``(Lx, Ly, xy Ly)``,
        strain from the tilt history (flips by Lx followed), image flags,
        velocities and radii where the file holds them.
    """
    path = os.fspath(path)
    traj = _gsd_open(path)
    tilt_strain = TiltStrain()
    with traj:
        # gsd.hoomd leaves out a chunk equal to its default (zero images, velocities) or to
        # frame 0: a field counts as stored when some frame holds it
        stored = {name for name in ("particles/image", "particles/velocity", "particles/diameter")
                  if any(traj.file.chunk_exists(frame=k, name=name) for k in range(len(traj)))}
        for index in range(len(traj)):
            try:
                snap = traj[index]
            except Exception as exc:
                raise TrajectoryError(f"{path}: frame {index} is corrupt or truncated "
                                      f"({type(exc).__name__}: {exc})", frame=index) from None
            lx, ly, _, tilt_factor = (float(v) for v in snap.configuration.box[:4])
            if not (lx > 0 and ly > 0):
                raise TrajectoryError(f"{path}: frame {index}: box has non-positive size",
                                      frame=index)
            if snap.configuration.dimensions != 2:
                raise TrajectoryError(f"{path}: frame {index}: a {snap.configuration.dimensions}D "
                                      "system; shearjam reads 2D ones", frame=index)
            xy = tilt_factor * ly
            pos = np.asarray(snap.particles.position, dtype=float)[:, :2]
            n = pos.shape[0]
            positions = np.column_stack([pos[:, 0] + 0.5 * (lx + xy), pos[:, 1] + 0.5 * ly])
            image = None
            if "particles/image" in stored:
                image = np.asarray(snap.particles.image, dtype=np.int64)[:, :2].copy()
            vel = None
            if "particles/velocity" in stored:
                vel = nonaffine_velocities(np.array(snap.particles.velocity, dtype=float)[:, :2],
                                           positions, rate, velocities)
            radii = None
            if "particles/diameter" in stored:
                radii = 0.5 * np.asarray(snap.particles.diameter, dtype=float)
            step = int(snap.configuration.step)
            info = {"source": path, "types": np.asarray(snap.particles.typeid, dtype=np.int64) + 1,
                    "type_names": list(snap.particles.types), "log": _log_scalars(snap)}
            yield Frame(positions=positions, box=(lx, ly, xy),
                        time=step * timestep if timestep is not None else float("nan"),
                        strain=tilt_strain(xy, lx, ly), step=step,
                        ids=np.arange(1, n + 1), image=image, velocities=vel, radii=radii,
                        info=info)


def write_gsd(path, frames):
    """Write frames as a HOOMD-blue GSD file (2D; tilt factor ``xy / Ly``).

    Positions are centred as HOOMD stores them, image flags, velocities (as
    given) and diameters (2 R) are written when the frames have them; types
    from ``info['types']`` (LAMMPS numbering, 1 first).  float32, as GSD
    stores particle data.  For tests and for handing a run to HOOMD tools.
    """
    import gsd.hoomd
    with gsd.hoomd.open(os.fspath(path), mode="w") as out:
        for fr in frames:
            lx, ly, xy = (float(v) for v in fr.box)
            n = fr.n_particles
            snap = gsd.hoomd.Frame()
            snap.configuration.step = max(int(fr.step), 0)
            snap.configuration.dimensions = 2
            snap.configuration.box = [lx, ly, 0.0, xy / ly, 0.0, 0.0]
            types = np.asarray(fr.info.get("types", np.ones(n, dtype=np.int64)), dtype=np.int64)
            names = sorted(set(types.tolist()))
            snap.particles.N = n
            snap.particles.types = [str(t) for t in names]
            snap.particles.typeid = np.searchsorted(names, types).astype(np.uint32)
            pos = np.zeros((n, 3))
            pos[:, 0] = fr.positions[:, 0] - 0.5 * (lx + xy)
            pos[:, 1] = fr.positions[:, 1] - 0.5 * ly
            snap.particles.position = pos
            if fr.image is not None:
                image = np.zeros((n, 3), dtype=np.int32)
                image[:, :2] = fr.image
                snap.particles.image = image
            if fr.velocities is not None:
                vel = np.zeros((n, 3))
                vel[:, :2] = fr.velocities
                snap.particles.velocity = vel
            if fr.radii is not None:
                snap.particles.diameter = 2.0 * np.asarray(fr.radii, dtype=float)
            out.append(snap)
