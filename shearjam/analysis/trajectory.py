"""One door for every trajectory source: frames out, unwrapped once.

:func:`read_trajectory` turns our driver's frames, any iterable of
``ase.Atoms``, files (LAMMPS text dumps, extxyz, ASE ``.traj``) and plain
numpy arrays into a stream of :class:`~shearjam.frame.Frame` objects, and
fills ``Frame.nonaffine_displacement`` (unwrapped, since the first frame) so
that every observable reads the same field whatever the source.

Unwrapping across sheared (Lees-Edwards) boundaries
---------------------------------------------------
*From image flags* (LAMMPS convention, kept continuous by LAMMPS at tilt
flips): ``x_u = x + ix Lx + iy xy``, ``y_u = y + iy Ly``.  Codes that do not
update ix at a flip leave ``x_u`` jumping by ``iy Lx`` there; at frames where
the tilt flipped, such jumps are removed against the nearest image in
fractional coordinates (counted in ``frame.info['image_flip_corrections']``).

*Without image flags*, between consecutive frames in fractional coordinates
of the cell sheared by the **accumulated** strain gamma (tilt ``gamma Ly``,
lattice-equivalent to the remapped cell): ``s_y = y / Ly``,
``s_x = (x - gamma y) / Lx``.  The affine flow leaves ``s`` unchanged, so each
fractional step is taken to the nearest image.  This is exact provided that,
between two consecutive frames, every particle's non-affine displacement is
below half the box (``|dy| < Ly/2``, ``|dx_na| < Lx/2``), and, when frames
carry no accumulated strain, the tilt changes by less than ``Lx/2``.  Frames
every strain of 0.1 or closer are safe for the dense flows of the paper.

The transverse component ``y_u - y_u(0)`` is exact either way.  The
streamwise non-affine displacement is ``x_u - x_u(0) - integral u(y_u) dt``
with the affine integral taken by the trapezoidal rule between frames
(``dx_na = dx_u - <y_u> d gamma``), so it is accurate to the frame spacing.
"""

import os

import numpy as np

from ..errors import InputError, TrajectoryError
from ..frame import Frame
from ..system import STRAIN_KEY, get_box, get_radii
from .lammps import TiltStrain, iter_lammps_dump, nonaffine_velocities
from .reader_options import ColumnStresses, RadiiFiller, RateCheck, VelocityConventionCheck

_FORMATS = {"lammps-dump": "lammps-dump", "lammpstrj": "lammps-dump", "dump": "lammps-dump",
            "extxyz": "extxyz", "xyz": "extxyz", "traj": "traj", "gsd": "gsd"}


def _guess_format(path):
    name = os.path.basename(os.fspath(path)).lower()
    if name.endswith(".gz"):
        name = name[:-3]
    ext = name.rsplit(".", 1)[-1] if "." in name else ""
    if ext in _FORMATS:
        return _FORMATS[ext]
    if name.startswith("dump"):
        return "lammps-dump"
    raise InputError(f"cannot tell the format of {os.fspath(path)!r}: pass "
                     "format='lammps-dump', 'gsd', 'extxyz' or 'traj'")


class Unwrapper:
    """Fill ``Frame.nonaffine_displacement`` from consecutive frames.

    Stateful over one trajectory (frames in time order); see the module notes
    for the two methods and the frame density they require.  Frames that
    already carry ``nonaffine_displacement`` (our driver) pass unchanged.

    Parameters
    ----------
    rate : float, optional
        Shear rate (1/t0); with frame times it defines the strain increments
        when frames carry no accumulated strain.
    """

    def __init__(self, rate=None):
        self.rate = rate
        self._prev = None      # (x_u, y_u, gamma) of the previous frame
        self._x_na = None
        self._y0 = None
        self._tilt_strain = TiltStrain()   # used when strain is inferred from the tilt
        self._n = None
        self._prev_xy = None
        self._image_offset = None

    def _fractional_step(self, x, y, gamma, lx, ly):
        """Unwrapped (x_u, y_u): nearest image of the previous frame in fractional coordinates."""
        px, py, pgamma, _ = self._prev
        sy, psy = y / ly, py / ly
        sx, psx = (x - gamma * y) / lx, (px - pgamma * py) / lx
        dsy = sy - psy
        dsx = sx - psx
        y_u = (psy + dsy - np.round(dsy)) * ly
        x_u = (psx + dsx - np.round(dsx)) * lx + gamma * y_u
        return x_u, y_u

    def _lattice_strain(self, frame):
        lx, ly, xy = frame.box
        gamma = frame.strain
        if np.isfinite(gamma) and abs((gamma * ly - xy) / lx - np.round((gamma * ly - xy) / lx)) < 1e-6:
            return gamma
        if self.rate is not None and np.isfinite(frame.time) and self._prev is not None:
            guess = self._prev[2] + self.rate * (frame.time - self._prev[3])
            return (xy + np.round((guess * ly - xy) / lx) * lx) / ly
        return self._tilt_strain(xy, lx, ly)

    def __call__(self, frame):
        n = frame.n_particles
        if self._n is None:
            self._n = n
        elif n != self._n:
            raise TrajectoryError(f"the number of particles changed from {self._n} to {n}")
        if frame.nonaffine_displacement is not None:
            return frame
        lx, ly, xy = frame.box
        x, y = frame.positions[:, 0], frame.positions[:, 1]
        gamma = self._lattice_strain(frame)
        if frame.image is not None:
            ix, iy = frame.image[:, 0], frame.image[:, 1]
            x_u = x + ix * lx + iy * xy
            y_u = y + iy * ly
            if self._image_offset is not None:
                x_u = x_u + self._image_offset
            if self._prev is not None and abs(xy - self._prev_xy) > 0.5 * lx:
                # a tilt flip: LAMMPS updates ix so that x_u stays continuous; codes
                # that do not leave a jump of iy Lx, which the nearest image removes
                x_f, _ = self._fractional_step(x, y, gamma, lx, ly)
                jump = np.round((x_f - x_u) / lx) * lx
                if np.any(jump):
                    if self._image_offset is None:
                        self._image_offset = np.zeros(n)
                    self._image_offset += jump
                    x_u = x_u + jump
                    frame.info["image_flip_corrections"] = int(np.count_nonzero(jump))
        elif self._prev is None:
            x_u, y_u = x.copy(), y.copy()
        else:
            x_u, y_u = self._fractional_step(x, y, gamma, lx, ly)
        if self._prev is None:
            self._x_na = np.zeros(n)
            self._y0 = y_u.copy()
        else:
            px, py, pgamma, _ = self._prev
            self._x_na = self._x_na + (x_u - px) - 0.5 * (y_u + py) * (gamma - pgamma)
        self._prev = (x_u, y_u, gamma, frame.time)
        self._prev_xy = xy
        frame.nonaffine_displacement = np.stack([self._x_na, y_u - self._y0], axis=1)
        return frame


def frame_from_atoms(atoms, *, index=0, timestep=None, rate=None, velocities="total"):
    """Convert one ``ase.Atoms`` (shearjam's 2D cell convention) to a Frame.

    Radii come from :func:`shearjam.system.get_radii` when the atoms carry
    them, the accumulated strain from ``atoms.info['shear_strain']`` (NaN when
    absent), the time from ``atoms.info['time']`` or ``index * timestep``.
    Velocities (ASE's internal units read as d0/t0) are total unless
    ``velocities='nonaffine'``; total ones become non-affine by subtracting
    ``rate * y`` from v_x (NaN without a rate).
    """
    lx, ly, xy = get_box(atoms)
    positions = np.array(atoms.positions[:, :2], dtype=float)
    try:
        radii = get_radii(atoms)
    except InputError:
        radii = None
    info = atoms.info
    time = info.get("time", index * timestep if timestep is not None else float("nan"))
    vel = None
    if atoms.has("momenta"):
        vel = nonaffine_velocities(np.array(atoms.get_velocities()[:, :2], dtype=float),
                                   positions, rate, velocities)
    ids = np.asarray(atoms.arrays["id"], dtype=np.int64) if "id" in atoms.arrays else None
    image = None
    if "image" in atoms.arrays:
        image = np.asarray(atoms.arrays["image"], dtype=np.int64)[:, :2]
    return Frame(positions=positions, box=(lx, ly, xy), time=float(time),
                 strain=float(info.get(STRAIN_KEY, float("nan"))),
                 step=int(info.get("step", -1)), ids=ids, image=image, velocities=vel,
                 radii=radii, pressure=info.get("pressure"), shear_stress=info.get("shear_stress"),
                 info={"types": atoms.numbers.copy(),
                       "log": {k: float(v) for k, v in info.items()
                               if isinstance(v, (int, float, np.number)) and not isinstance(v, bool)}})


def _iter_ase_file(path, fmt, timestep, rate, velocities):
    import ase.io
    index = 0
    reader = ase.io.iread(os.fspath(path), index=":", format=fmt)
    while True:
        try:
            atoms = next(reader)
        except StopIteration:
            return
        except Exception as exc:  # ASE raises many kinds on a bad file
            raise TrajectoryError(f"{os.fspath(path)}: frame {index} is corrupt or truncated "
                                  f"({type(exc).__name__}: {exc})", frame=index) from None
        yield frame_from_atoms(atoms, index=index, timestep=timestep, rate=rate,
                               velocities=velocities)
        index += 1


def _box_of(b):
    b = np.asarray(b, dtype=float)
    if b.shape == (3,):
        return tuple(float(v) for v in b)
    if b.shape in ((2, 2), (3, 3)):
        if abs(b[0, 1]) > 1e-12 * abs(b[0, 0]):
            raise InputError("cell row a must be (Lx, 0): shearjam's sheared-cell convention")
        return float(b[0, 0]), float(b[1, 1]), float(b[1, 0])
    raise InputError("box must be (Lx, Ly, xy) or a 2x2/3x3 cell per frame")


def _iter_arrays(positions, box, time, strain, velocities, radii, image, timestep):
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 3 or positions.shape[2] < 2:
        raise InputError("positions must have shape (n_frames, N, 2 or 3)")
    nframes = positions.shape[0]
    if box is None:
        raise InputError("plain arrays need box=(Lx, Ly, xy) or one box/cell per frame")
    box = np.asarray(box, dtype=float)
    per_frame_box = box.ndim == 3 or (box.ndim == 2 and box.shape == (nframes, 3) and nframes != 3)
    if time is None:
        time = np.arange(nframes) * (timestep if timestep is not None else np.nan)
    time = np.broadcast_to(np.asarray(time, dtype=float), (nframes,))
    strain = np.broadcast_to(np.asarray(np.nan if strain is None else strain, dtype=float), (nframes,))
    for k in range(nframes):
        yield Frame(positions=positions[k, :, :2], box=_box_of(box[k] if per_frame_box else box),
                    time=float(time[k]), strain=float(strain[k]), step=k,
                    velocities=None if velocities is None else np.asarray(velocities[k])[:, :2],
                    radii=None if radii is None else np.asarray(radii, dtype=float),
                    image=None if image is None else np.asarray(image[k])[:, :2])


class Trajectory:
    """A re-iterable stream of unwrapped :class:`~shearjam.frame.Frame` objects.

    Made by :func:`read_trajectory`; iterate it (files are re-read on each
    pass; a one-shot iterator source can be iterated once).  ``n_frames`` and
    ``n_particles`` are known after a full pass.  Each pass fills what the
    reader options add (radii, stresses) and runs the checks of
    ``shearjam.analysis.reader_options`` (rate against the tilt
    history, velocity convention).
    """

    def __init__(self, make_frames, rate=None, once=False, name="", fillers=(), checks=()):
        self._make = make_frames
        self._rate = rate
        self._once = once
        self._used = False
        self.name = name
        self._fillers = tuple(fillers)
        self._checks = tuple(checks)
        self.n_frames = None
        self.n_particles = None

    def __iter__(self):
        if self._once and self._used:
            raise InputError(f"{self.name or 'this trajectory'} is a one-shot iterator and was "
                             "already consumed; pass a list or a file to iterate twice")
        self._used = True
        unwrap = Unwrapper(rate=self._rate)
        checks = [make() for make in self._checks]      # fresh state for every pass
        count = 0
        for frame in self._make():
            if not isinstance(frame, Frame):
                raise InputError(f"trajectory item {count} is a {type(frame).__name__}, not a Frame")
            for fill in self._fillers:
                frame = fill(frame, count)
            frame = unwrap(frame)
            for check in checks:
                check(frame, count)
            yield frame
            count += 1
            self.n_particles = frame.n_particles
        for check in checks:
            if hasattr(check, "finish"):
                check.finish()
        self.n_frames = count


def _options(name, rate, timestep, kind, radii, data_file, lammps_log, log_columns,
             stress_columns, per_type_radii):
    """Fillers and check factories of one source (see :mod:`.reader_options`)."""
    from .lammps_log import (DEFAULT_LOG_COLUMNS, ThermoStresses, parse_stress_columns,
                             parse_type_radii, radii_from_data_file)
    fillers = []
    if per_type_radii and radii is not None:
        fillers.append(RadiiFiller(by_type=parse_type_radii(radii), name=name))
    if data_file is not None:
        if per_type_radii and radii is not None:
            raise InputError("give radii per type or a data file, not both")
        fillers.append(RadiiFiller(name=name, **radii_from_data_file(data_file)))
    if lammps_log is not None and stress_columns is not None:
        raise InputError("give stresses from a LAMMPS log or from per-frame columns, not both")
    if lammps_log is not None:
        fillers.append(ThermoStresses(lammps_log, log_columns or DEFAULT_LOG_COLUMNS))
    elif stress_columns is not None:
        fillers.append(ColumnStresses(parse_stress_columns(stress_columns), name=name))
    checks = (lambda: RateCheck(rate, name=name, timestep=timestep),
              lambda: VelocityConventionCheck(rate, kind, name=name))
    return fillers, checks


def read_trajectory(source, *, format=None, timestep=None, rate=None, velocities=None,
                    box=None, time=None, strain=None, radii=None, image=None, data_file=None,
                    lammps_log=None, log_columns=None, stress_columns=None):
    """Read any supported trajectory as a stream of unwrapped frames.

    Parameters
    ----------
    source : path, Trajectory, MDAnalysis.Universe, iterable of Frame or ase.Atoms, or ndarray
        A file (LAMMPS text dump ``*.dump``/``*.lammpstrj``/``dump.*``,
        HOOMD-blue ``*.gsd``, extxyz ``*.xyz``/``*.extxyz``, ASE ``*.traj``;
        ``.gz`` dumps too), an MDAnalysis ``Universe`` (any format it reads),
        frames from our driver, ``ase.Atoms`` objects, or positions of shape
        ``(n_frames, N, 2)`` with ``box``.
    format : {"lammps-dump", "gsd", "extxyz", "traj"}, optional
        File format; guessed from the name when omitted.
    timestep : float, optional
        Time between dumped steps' step numbers (LAMMPS, HOOMD: the MD time
        step, ``time = step * timestep``) or between consecutive frames
        (Atoms and arrays without times), t0.
    rate : float, optional
        Shear rate (1/t0): converts total velocities to non-affine ones and,
        with times, defines strain increments for frames without strain.
        Checked against the strain rate of the box tilt history: a
        contradiction (more than 5 %) raises :class:`~shearjam.errors.InputError`.
    velocities : {"total", "nonaffine"}, optional
        What velocities in files and Atoms hold (default ``"total"``; frames
        from our driver already carry non-affine velocities).  A
        ``shearjam.analysis.reader_options.VelocityConventionWarning``
        is given when the slope of v_x against y contradicts it.
    box, time, strain, image : array_like, optional
        For array input: the box ``(Lx, Ly, xy)`` (one, or one per frame; a
        2x2/3x3 cell is accepted), times (t0), accumulated strains, image
        flags per frame.
    radii : dict, str or array_like, optional
        Radii per atom type, ``{1: 0.4167, 2: 0.5833}`` or ``"1=0.4167,2=0.5833"``
        (d0; GSD type names as keys work too); for array input, one radius
        per particle.
    data_file : path, optional
        LAMMPS data file to take radii from (see
        ``shearjam.analysis.lammps_log.radii_from_data_file``).
    lammps_log : path, optional
        LAMMPS log whose thermo rows give each frame's pressure and shear
        stress, matched by step.
    log_columns : str or dict, optional
        Thermo columns of ``lammps_log``, default ``"pressure=Press,shear_stress=-Pxy"``
        (a leading ``-`` flips the sign).
    stress_columns : str or dict, optional
        Per-frame values holding the stresses, same syntax: GSD ``log/``
        entries, extxyz/ASE info keys, or a per-atom dump column holding one
        global value.

    Returns
    -------
    Trajectory
        Iterate it to get frames with ``nonaffine_displacement`` filled.

    Examples
    --------
    >>> import numpy as np
    >>> from shearjam.analysis import read_trajectory
    >>> pos = np.random.default_rng(0).uniform(0, 10, size=(3, 5, 2))
    >>> traj = read_trajectory(pos, box=(10.0, 10.0, 0.0), timestep=1.0)
    >>> [f.nonaffine_displacement.shape for f in traj]
    [(5, 2), (5, 2), (5, 2)]
    """
    if isinstance(source, Trajectory):
        return source
    kind = velocities or "total"
    if kind not in ("total", "nonaffine"):
        raise InputError("velocities must be 'total' or 'nonaffine'")
    if rate is not None and not (np.isfinite(rate) and rate > 0):
        raise InputError(f"rate must be positive, got {rate}")
    if timestep is not None and not (np.isfinite(timestep) and timestep > 0):
        raise InputError(f"timestep must be positive, got {timestep}")
    is_array = isinstance(source, np.ndarray)

    def wrap(make, name, once=False):
        fillers, checks = _options(name, rate, timestep, kind, radii, data_file, lammps_log,
                                   log_columns, stress_columns, per_type_radii=not is_array)
        return Trajectory(make, rate=rate, once=once, name=name, fillers=fillers, checks=checks)

    if isinstance(source, (str, os.PathLike)):
        path = os.fspath(source)
        if not os.path.exists(path):
            raise FileNotFoundError(f"no such trajectory file: {path}")
        fmt = _FORMATS.get(format, None) if format else _guess_format(path)
        if fmt is None:
            raise InputError(f"unknown format {format!r}; use lammps-dump, gsd, extxyz or traj")
        if fmt == "lammps-dump":
            make = lambda: iter_lammps_dump(path, timestep=timestep, rate=rate, velocities=kind)
        elif fmt == "gsd":
            from .gsd_reader import iter_gsd
            make = lambda: iter_gsd(path, timestep=timestep, rate=rate, velocities=kind)
        else:
            make = lambda: _iter_ase_file(path, fmt, timestep, rate, kind)
        return wrap(make, path)
    if is_array:
        return wrap(lambda: _iter_arrays(source, box, time, strain, None, radii, image, timestep),
                    "array")
    from .mda_reader import is_universe, iter_universe
    if is_universe(source):
        return wrap(lambda: iter_universe(source, timestep=timestep, rate=rate, velocities=kind),
                    "MDAnalysis.Universe")
    try:
        iter(source)
    except TypeError:
        raise InputError(f"cannot read a trajectory from a {type(source).__name__}") from None
    once = iter(source) is source

    def make():
        for k, item in enumerate(source):
            if isinstance(item, Frame):
                yield item
            elif hasattr(item, "get_cell") and hasattr(item, "positions"):
                yield frame_from_atoms(item, index=k, timestep=timestep, rate=rate, velocities=kind)
            else:
                raise InputError(f"trajectory item {k} is a {type(item).__name__}: "
                                 "expected a Frame or an ase.Atoms")
    return wrap(make, type(source).__name__, once=once)


def accumulate(source, *accumulators, **read_options):
    """Feed every frame of ``source`` to each accumulator, in one pass.

    ``read_options`` go to :func:`read_trajectory`.  Returns the number of
    frames read; call each accumulator's ``result()`` afterwards.  One pass
    serves several observables, so a long file is read once.
    """
    count = 0
    traj = read_trajectory(source, **read_options)
    for frame in traj:
        for acc in accumulators:
            try:
                acc.update(frame)
            except InputError as exc:
                # name the file and the frame as the file counts them, not as the
                # observable does (it counts from the end of the discarded transient)
                step = f" (step {frame.step})" if frame.step >= 0 else ""
                raise InputError(f"{traj.name}: frame {count}{step}: {exc}") from None
        count += 1
    return count
