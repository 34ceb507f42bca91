"""Streaming reader and writer of LAMMPS text dumps of 2D sheared boxes.

ASE's LAMMPS dump reader drops image flags and a radius column and converts
velocities as metal units, so shearjam reads dumps itself.  Each frame's atom
block is parsed in one call to numpy (no per-line Python), frames are yielded
one at a time (memory does not grow with the file), and rows are sorted by
atom id so that frames align row by row.

Box
---
``ITEM: BOX BOUNDS xy xz yz ...`` gives the *bounding box* of the triclinic
cell; the cell itself is recovered as LAMMPS documents it::

    xlo = xlo_bound - min(0, xy, xz, xy + xz)
    xhi = xhi_bound - max(0, xy, xz, xy + xz)
    ylo = ylo_bound - min(0, yz),  yhi = yhi_bound - max(0, yz)

Positions are returned relative to the cell origin ``(xlo, ylo)``, so that the
affine flow is ``u = rate * y`` as in LAMMPS ``fix deform ... remap v``.

Accumulated strain
------------------
LAMMPS keeps the tilt within ``[-Lx/2, Lx/2]`` by flipping it by ``Lx``; the
accumulated strain is recovered by following the tilt across flips
(``strain = (xy + n Lx) / Ly`` with the integer ``n`` chosen so that the tilt
changes by less than ``Lx/2`` between frames; the first frame's ``n`` is 0).
Image flags need no such care: LAMMPS updates them at a flip so that
``x + ix Lx + iy xy`` stays continuous.
"""

import io
import itertools
import os
import shutil
import warnings

import numpy as np

from .._atomic import atomic_open
from ..errors import InputError, TrajectoryError
from ..frame import Frame
from ..system import wrap_positions

#: column names understood, per role (first match wins)
_POSITION_COLUMNS = (("x", "y", "wrapped"), ("xu", "yu", "unwrapped"),
                     ("xs", "ys", "scaled"), ("xsu", "ysu", "scaled-unwrapped"))
#: columns with a Frame field; the others are kept per atom in ``info['columns']``
_KNOWN = frozenset({"id", "type", "x", "y", "z", "xu", "yu", "zu", "xs", "ys", "zs", "xsu", "ysu",
                    "zsu", "ix", "iy", "iz", "vx", "vy", "vz", "radius", "diameter"})


class TiltStrain:
    """Accumulated strain ``(xy + n Lx) / Ly`` of a tilt that is flipped by ``Lx``.

    Call it with each frame's ``(xy, Lx, Ly)`` in time order; ``n`` counts the
    flips, found as the integer change of the tilt by ``Lx`` between frames (so
    the tilt must change by less than ``Lx/2`` between them); the first
    frame's ``n`` is 0.
    """

    def __init__(self):
        self._xy = None
        self._flips = 0

    def __call__(self, xy, lx, ly):
        if self._xy is not None:
            self._flips += int(np.round((self._xy - xy) / lx))
        self._xy = xy
        return (xy + self._flips * lx) / ly


def nonaffine_velocities(vel, positions, rate, velocities):
    """Non-affine velocities from a file's ``vel`` (in place, returned).

    ``velocities="total"``: the affine flow ``u = rate * y`` is taken from
    ``v_x`` (NaN without a rate); ``v_y`` is untouched.  ``"nonaffine"``:
    returned as they are.
    """
    if velocities == "total":
        if rate is None:
            vel[:, 0] = np.nan
        else:
            vel[:, 0] -= rate * positions[:, 1]
    return vel


def _box_from_bounds(lines, header, frame, path):
    """Return ``(xlo, ylo, Lx, Ly, xy)`` from the three BOX BOUNDS lines."""
    tokens = header.split()[3:]
    if tokens and tokens[0] in ("abc", "origin"):
        raise TrajectoryError(
            f"{path}: frame {frame}: general triclinic boxes ('BOX BOUNDS abc origin') are not "
            "supported; dump with a restricted triclinic box", frame=frame)
    tilted = len(tokens) >= 3 and tokens[:3] == ["xy", "xz", "yz"]
    try:
        values = [list(map(float, line.split())) for line in lines]
    except ValueError:
        raise TrajectoryError(f"{path}: frame {frame}: malformed BOX BOUNDS", frame=frame) from None
    width = 3 if tilted else 2
    if len(values) != 3 or any(len(v) < width for v in values):
        raise TrajectoryError(f"{path}: frame {frame}: malformed BOX BOUNDS", frame=frame)
    (xlo_b, xhi_b, *rest_x), (ylo_b, yhi_b, *rest_y), (_, _, *rest_z) = values
    xy, xz, yz = (rest_x[0], rest_y[0], rest_z[0]) if tilted else (0.0, 0.0, 0.0)
    xlo = xlo_b - min(0.0, xy, xz, xy + xz)
    xhi = xhi_b - max(0.0, xy, xz, xy + xz)
    ylo = ylo_b - min(0.0, yz)
    yhi = yhi_b - max(0.0, yz)
    if xhi <= xlo or yhi <= ylo:
        raise TrajectoryError(f"{path}: frame {frame}: box has non-positive size", frame=frame)
    return xlo, ylo, xhi - xlo, yhi - ylo, xy


def _readline(handle, frame, path, what):
    line = handle.readline()
    if not line:
        raise TrajectoryError(f"{path}: frame {frame}: file ends inside the frame ({what} missing)",
                              frame=frame)
    return line


def iter_lammps_dump(path, *, timestep=None, rate=None, velocities="total"):
    """Yield :class:`~shearjam.frame.Frame` objects from a LAMMPS text dump.

    Parameters
    ----------
    path : str or os.PathLike
        A text dump (``dump custom``) with at least ``id`` and positions
        (``x y``, ``xu yu``, ``xs ys`` or ``xsu ysu``); optional ``ix iy``,
        ``vx vy``, ``radius`` or ``diameter``, ``type``.  Gzipped files
        (``.gz``) are read transparently.
    timestep : float, optional
        Integration time step (t0); ``time = step * timestep``.  Without it
        ``time`` is NaN.
    rate : float, optional
        Shear rate (1/t0), used only to turn total velocities into non-affine
        ones (``v_x - rate * y``); ``v_y`` is unaffected by the flow.
    velocities : {"total", "nonaffine"}
        What the ``vx vy`` columns hold.  With ``"total"`` and no ``rate`` the
        x component of the non-affine velocity is unknown and set to NaN.

    Yields
    ------
    Frame
        Rows sorted by id; ``ids``, ``image`` (when ix iy or unwrapped
        coordinates are dumped), ``velocities`` and ``radii`` filled when
        present; ``strain`` from the tilt history (see module notes);
        ``info['types']`` holds the atom types and ``info['columns']`` the
        other per-atom columns by name (e.g. ``c_s[4]``).

    Raises
    ------
    TrajectoryError
        On a truncated or corrupt frame (a ``.gz`` file that is not gzip or
        ends early included), or a timestep that does not increase, naming
        the file and the frame's index; the frames before it have already
        been yielded.
    """
    if velocities not in ("total", "nonaffine"):
        raise InputError("velocities must be 'total' or 'nonaffine'")
    path = os.fspath(path)
    if path.endswith(".gz"):
        handle = _GzipLines(path)
    else:
        handle = open(path, "rb")
    with handle:
        yield from _iter_frames(handle, path, timestep, rate, velocities)


class _GzipLines:
    """A gzip file read line by line whose decompression faults are TrajectoryErrors.

    ``gzip`` raises ``BadGzipFile`` (not gzip), ``EOFError`` (truncated) or
    ``zlib.error`` (corrupt) from inside ``readline``; the reader reports them
    as one line naming the file and the frame being read.
    """

    def __init__(self, path):
        import gzip
        self.path = path
        self.frame = 0
        self._file = gzip.open(path, "rb")

    def _fault(self, exc):
        what = {"BadGzipFile": "is not a gzip file", "EOFError": "is truncated (the gzip stream "
                "ends early)"}.get(type(exc).__name__, "is corrupt")
        return TrajectoryError(f"{self.path}: frame {self.frame}: the file {what} "
                               f"({type(exc).__name__}: {exc})", frame=self.frame)

    def readline(self):
        import zlib
        try:
            return self._file.readline()
        except (OSError, EOFError, zlib.error) as exc:
            raise self._fault(exc) from None

    def __iter__(self):
        return self

    def __next__(self):
        line = self.readline()
        if not line:
            raise StopIteration
        return line

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._file.close()


def _iter_frames(handle, path, timestep, rate, velocities):
    frame = 0
    ids_first = None
    previous_step = None
    tilt_strain = TiltStrain()
    while True:
        if isinstance(handle, _GzipLines):
            handle.frame = frame
        line = handle.readline()
        if not line:
            return
        if not line.strip():
            continue
        if not line.startswith(b"ITEM: TIMESTEP"):
            raise TrajectoryError(f"{path}: frame {frame}: expected 'ITEM: TIMESTEP', got "
                                  f"{line[:40].decode(errors='replace').strip()!r}", frame=frame)
        try:
            step = int(_readline(handle, frame, path, "timestep").split()[0])
            if not _readline(handle, frame, path, "atom count").startswith(b"ITEM: NUMBER OF ATOMS"):
                raise ValueError
            natoms = int(_readline(handle, frame, path, "atom count"))
        except (ValueError, IndexError):
            raise TrajectoryError(f"{path}: frame {frame}: malformed header", frame=frame) from None
        if previous_step is not None and step <= previous_step:
            # a restarted run appended to an old dump, or files concatenated out of order:
            # time would run backwards (or stand still) and every observable be wrong
            raise TrajectoryError(
                f"{path}: frame {frame}: timestep {step} does not follow timestep {previous_step} "
                "of the frame before (timesteps must increase; was a restarted run appended, or "
                "were files joined out of order?)", frame=frame)
        previous_step = step
        header = _readline(handle, frame, path, "box").decode()
        if not header.startswith("ITEM: BOX BOUNDS"):
            raise TrajectoryError(f"{path}: frame {frame}: expected 'ITEM: BOX BOUNDS'", frame=frame)
        bounds = [_readline(handle, frame, path, "box").decode() for _ in range(3)]
        xlo, ylo, lx, ly, xy = _box_from_bounds(bounds, header, frame, path)
        atoms_header = _readline(handle, frame, path, "atoms header").decode().split()
        if atoms_header[:2] != ["ITEM:", "ATOMS"]:
            raise TrajectoryError(f"{path}: frame {frame}: expected 'ITEM: ATOMS'", frame=frame)
        columns = atoms_header[2:]
        lines = list(itertools.islice(handle, natoms))
        if len(lines) < natoms:
            raise TrajectoryError(f"{path}: frame {frame} (timestep {step}) is truncated: "
                                  f"{len(lines)} of {natoms} atom lines", frame=frame)
        data = _parse_block(b"".join(lines), len(columns))
        if data.size != natoms * len(columns) or not np.all(np.isfinite(data)):
            raise TrajectoryError(f"{path}: frame {frame} (timestep {step}) is corrupt: atom lines "
                                  f"do not hold {len(columns)} numbers each", frame=frame)
        data = data.reshape(natoms, len(columns))
        col = {name: k for k, name in enumerate(columns)}
        if "id" not in col:
            raise TrajectoryError(f"{path}: frame {frame}: no 'id' column", frame=frame)
        order = np.argsort(data[:, col["id"]], kind="stable")
        data = data[order]
        ids = data[:, col["id"]].astype(np.int64)
        if ids_first is None:
            if np.any(np.diff(ids) == 0):
                raise TrajectoryError(f"{path}: frame {frame}: duplicate atom ids", frame=frame)
            ids_first = ids
        elif ids.shape != ids_first.shape or np.any(ids != ids_first):
            raise TrajectoryError(f"{path}: frame {frame}: the set of atom ids changed", frame=frame)

        strain = tilt_strain(xy, lx, ly)      # LAMMPS flips the tilt by Lx

        positions, image = _positions(data, col, xlo, ylo, lx, ly, xy, frame, path)
        vel = None
        if "vx" in col and "vy" in col:
            vel = nonaffine_velocities(data[:, [col["vx"], col["vy"]]], positions, rate, velocities)
        radii = None
        if "radius" in col:
            radii = data[:, col["radius"]].copy()
        elif "diameter" in col:
            radii = 0.5 * data[:, col["diameter"]]
        info = {"source": path,
                "columns": {name: data[:, k] for name, k in col.items() if name not in _KNOWN}}
        if "type" in col:
            info["types"] = data[:, col["type"]].astype(np.int64)
        yield Frame(positions=positions, box=(lx, ly, xy),
                    time=step * timestep if timestep is not None else float("nan"),
                    strain=strain, step=step, ids=ids, image=image, velocities=vel,
                    radii=radii, info=info)
        frame += 1


def _parse_block(block, ncol):
    """Numbers of an atom block as a flat array (empty or short if malformed).

    The C parser of pandas on single-space separated columns (what LAMMPS
    writes, often with a trailing space) is about twice as fast as numpy's
    text parser on large blocks, which is the fallback for any other layout;
    below ~100 kB (a few thousand atoms) pandas' fixed cost per call (~3 ms)
    dominates, and numpy's parser is used first.
    """
    if len(block) < _SMALL_BLOCK:
        values = _numpy_parse(block)
        if values.size and values.size % ncol == 0:
            return values
    try:
        import pandas as pd
        table = pd.read_csv(io.BytesIO(block), sep=" ", header=None, dtype=float,
                            engine="c").to_numpy()
        if table.shape[1] == ncol + 1 and np.all(np.isnan(table[:, -1])):
            table = table[:, :-1]                    # the trailing space of every line
        if table.shape[1] == ncol and np.all(np.isfinite(table)):
            return np.ascontiguousarray(table).reshape(-1)
    except (ValueError, IndexError, pd.errors.ParserError, pd.errors.EmptyDataError):
        pass
    return _numpy_parse(block)


_SMALL_BLOCK = 100_000       # bytes


def _numpy_parse(block):
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return np.fromstring(block, dtype=float, sep=" ")
    except ValueError:
        return np.zeros(0)


def _positions(data, col, xlo, ylo, lx, ly, xy, frame, path):
    """Wrapped positions relative to the cell origin, and image flags if known."""
    for cx, cy, kind in _POSITION_COLUMNS:
        if cx in col and cy in col:
            break
    else:
        raise TrajectoryError(f"{path}: frame {frame}: no position columns (x y, xu yu, xs ys)",
                              frame=frame)
    a, b = data[:, col[cx]], data[:, col[cy]]
    if kind.startswith("scaled"):
        x, y = a * lx + b * xy, b * ly
    else:
        x, y = a - xlo, b - ylo
    image = None
    if "ix" in col and "iy" in col:
        image = np.stack([data[:, col["ix"]], data[:, col["iy"]]], axis=1).astype(np.int64)
    if kind.endswith("unwrapped"):
        # fold back into the cell and record the images, so one convention holds
        wrapped, image = wrap_positions(np.stack([x, y], axis=1), (lx, ly, xy))
        return wrapped, image
    return np.stack([x, y], axis=1), image


def write_lammps_dump(path, frames, *, append=False):
    """Write frames as a LAMMPS ``dump custom`` text file (restricted triclinic).

    Columns: ``id type x y z`` plus ``ix iy iz`` when the frame has image
    flags, ``vx vy vz`` when it has velocities (written as given) and
    ``radius`` when it has radii.  Positions are written relative to a cell
    origin at 0.  Useful to hand a trajectory to LAMMPS tools and in tests.
    The file is written to a temporary name and renamed at the end.
    """
    path = os.fspath(path)
    with atomic_open(path, "wb") as out:
        if append and os.path.exists(path):
            with open(path, "rb") as old:
                shutil.copyfileobj(old, out)
        for fr in frames:
            n = fr.n_particles
            lx, ly, xy = (float(v) for v in fr.box)
            cols = ["id", "type", "x", "y", "z"]
            ids = fr.ids if fr.ids is not None else np.arange(1, n + 1)
            types = fr.info.get("types", np.ones(n, dtype=int))
            table = [ids, types, fr.positions[:, 0], fr.positions[:, 1], np.zeros(n)]
            fmt = ["%d", "%d", "%.10g", "%.10g", "%g"]
            if fr.image is not None:
                cols += ["ix", "iy", "iz"]
                table += [fr.image[:, 0], fr.image[:, 1], np.zeros(n)]
                fmt += ["%d", "%d", "%d"]
            if fr.velocities is not None:
                cols += ["vx", "vy", "vz"]
                table += [fr.velocities[:, 0], fr.velocities[:, 1], np.zeros(n)]
                fmt += ["%.10g", "%.10g", "%g"]
            if fr.radii is not None:
                cols += ["radius"]
                table += [fr.radii]
                fmt += ["%.10g"]
            step = fr.step if fr.step >= 0 else 0
            xlo_b, xhi_b = min(0.0, xy), lx + max(0.0, xy)
            out.write((f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{n}\n"
                       f"ITEM: BOX BOUNDS xy xz yz pp pp pp\n{xlo_b!r} {xhi_b!r} {xy!r}\n"
                       f"0.0 {ly!r} 0.0\n-0.5 0.5 0.0\nITEM: ATOMS {' '.join(cols)}\n").encode())
            np.savetxt(out, np.column_stack(table), fmt=" ".join(fmt))
