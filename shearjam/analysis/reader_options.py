"""What :func:`~shearjam.analysis.read_trajectory` adds to a source's frames, and what it checks.

Fillers complete frames from what the user knows beside the file: radii per
atom type or per id (:class:`RadiiFiller`), stresses from per-frame values
(:class:`ColumnStresses`; LAMMPS logs: :class:`~shearjam.analysis.lammps_log.ThermoStresses`).
Checks compare the user's statements with the data:

- :class:`RateCheck`: the strain rate the box tilt history gives between
  frames (tilt increments over time increments) against the ``rate`` given,
  and times that do not increase;
- :class:`VelocityConventionCheck`: the slope of the streamwise velocity
  against y.  Total velocities of simple shear have slope ``rate`` (the
  affine flow ``u = rate * y``), non-affine ones (``fix brownian``,
  shearjam's frames) about 0; the slope of the velocities as converted is
  therefore about 0 when the ``velocities`` flag is right and about
  ``-rate`` or ``+rate`` when it is wrong.

Each filler and check is called as ``f(frame, index)`` with the frame's
index in the source (0 = first frame of the file).
"""

import warnings

import numpy as np

from ..errors import InputError


class VelocityConventionWarning(UserWarning):
    """The velocities of a trajectory contradict the ``velocities`` flag."""


class RadiiFiller:
    """Set ``frame.radii`` from radii per atom type or per atom id.

    Parameters
    ----------
    by_type : dict, optional
        ``{type: radius}``; types are matched against ``info['types']`` (int,
        LAMMPS numbering) or ``info['type_names']`` (str, GSD) of each frame.
    by_id : dict, optional
        ``{id: radius}`` (a data file with per-atom diameters).
    name : str
        Source name for messages.
    """

    def __init__(self, by_type=None, by_id=None, name=""):
        self.by_type = by_type
        self.by_id = by_id
        self.name = name
        self._cache = None       # (key array, radii) of the last frame

    def _lookup(self, keys, table, what, index):
        keys = np.asarray(keys)
        if self._cache is not None and self._cache[0].shape == keys.shape and np.array_equal(
                self._cache[0], keys):
            return self._cache[1]
        unique, inverse = np.unique(keys, return_inverse=True)
        missing = [k.item() if hasattr(k, "item") else k for k in unique if _key(k) not in table]
        if missing:
            raise InputError(f"{self.name}: frame {index}: no radius for {what} "
                             f"{', '.join(map(str, missing[:5]))} (radii given for "
                             f"{', '.join(map(str, list(table)[:8]))})")
        radii = np.array([table[_key(k)] for k in unique], dtype=float)[inverse]
        self._cache = (keys.copy(), radii)
        return radii

    def __call__(self, frame, index):
        if self.by_id is not None:
            if frame.ids is None:
                raise InputError(f"{self.name}: frame {index}: radii by atom id need an id column")
            frame.radii = self._lookup(frame.ids, self.by_id, "atom id", index)
            return frame
        names = frame.info.get("type_names")
        types = frame.info.get("types")
        if types is None:
            raise InputError(f"{self.name}: frame {index}: radii per type need atom types (a "
                             "LAMMPS dump needs a 'type' column)")
        if names is not None and all(isinstance(k, str) for k in self.by_type):
            keys = np.asarray(names, dtype=object)[np.asarray(types) - 1]
        else:
            keys = types
        frame.radii = self._lookup(keys, self.by_type, "type", index)
        return frame


def _key(k):
    """Dict key of a numpy scalar type (int types as int, names as str)."""
    if isinstance(k, (np.integer, int)):
        return int(k)
    return str(k)


class ColumnStresses:
    """Set ``frame.pressure`` and ``frame.shear_stress`` from values the frame carries.

    A name is looked up in ``info['log']`` (per-frame scalars: GSD ``log/``
    entries, extxyz/ASE ``info`` keys), then in ``info['columns']`` (per-atom
    columns of a LAMMPS dump holding one global value, e.g. an atom-style
    variable ``v_p`` equal to ``c_vir``: all atoms must agree).

    Parameters
    ----------
    columns : dict
        From :func:`~shearjam.analysis.lammps_log.parse_stress_columns`.
    name : str
        Source name for messages.
    """

    def __init__(self, columns, name=""):
        self.columns = columns
        self.name = name

    def _value(self, frame, index, column):
        log = frame.info.get("log", {})
        if column in log:
            return float(log[column])
        per_atom = frame.info.get("columns", {})
        if column in per_atom:
            values = np.asarray(per_atom[column], dtype=float)
            if values.size and np.ptp(values) > 1e-12 * max(1.0, np.max(np.abs(values))):
                raise InputError(f"{self.name}: frame {index}: column {column!r} differs between "
                                 "atoms; a stress column must hold one value per frame")
            return float(values[0])
        known = sorted(log) + sorted(per_atom)
        raise InputError(f"{self.name}: frame {index}: no per-frame value {column!r} (the frame "
                         f"has {', '.join(known) if known else 'none'})")

    def __call__(self, frame, index):
        name, sign = self.columns["pressure"]
        frame.pressure = sign * self._value(frame, index, name)
        name, sign = self.columns["shear_stress"]
        frame.shear_stress = sign * self._value(frame, index, name)
        return frame


class RateCheck:
    """Refuse a ``rate`` (or time step) that the box tilt history contradicts.

    Between consecutive frames with finite strain and time, the strain
    increment over the time increment is the strain rate that produced the
    file (for LAMMPS ``fix deform ... erate``, HOOMD's box deformer and
    shearjam's driver, exactly).  Pairs whose tilt changes by less than
    ``1e-4 Lx`` (a relaxation run before the shear, or too little to measure
    in a file written with 6 digits) are not used; a measured rate more than
    ``tolerance`` (relative) from ``rate`` is refused.  Times must increase.
    """

    def __init__(self, rate, name="", timestep=None, tolerance=0.05):
        self.rate = rate
        self.name = name
        self.timestep = timestep
        self.tolerance = tolerance
        self._prev = None

    def __call__(self, frame, index):
        time, strain = frame.time, frame.strain
        if not np.isfinite(time):
            return frame
        if self._prev is not None:
            p_index, p_step, p_time, p_strain = self._prev
            if not time > p_time:
                raise InputError(f"{self.name}: frame {index} (step {frame.step}) is at time "
                                 f"{time:.6g}, not after frame {p_index} (step {p_step}) at "
                                 f"{p_time:.6g}: frames must advance in time")
            d_strain = strain - p_strain
            lx, ly, _ = frame.box
            if (self.rate is not None and np.isfinite(d_strain)
                    and abs(d_strain) * ly > 1e-4 * lx):
                measured = d_strain / (time - p_time)
                if abs(measured / self.rate - 1.0) > self.tolerance:
                    told = (f"rate {self.rate:.6g}" + (f" and timestep {self.timestep:.6g}"
                                                       if self.timestep is not None else ""))
                    raise InputError(
                        f"{self.name}: the box tilt gives a strain rate of {measured:.6g} per t0 "
                        f"between frame {p_index} (step {p_step}) and frame {index} (step "
                        f"{frame.step}), but {told} were given ({measured / self.rate:.3g} x "
                        "rate): correct --rate or --timestep")
        self._prev = (index, frame.step, time, strain)
        return frame


class VelocityConventionCheck:
    """Warn when the velocities contradict the ``velocities`` flag (see module notes).

    The slope of the converted ``v_x`` against ``y`` is pooled over the first
    ``n_frames`` frames with finite velocities (least squares per frame,
    pooled); a warning is given when it is measured to better than a tenth
    of the rate and is more than half the rate away from 0.

    Parameters
    ----------
    rate : float or None
        Shear rate (1/t0); without it nothing is checked.
    kind : {"total", "nonaffine"}
        What the user said the file's velocities hold.
    name : str
    n_frames : int
    """

    def __init__(self, rate, kind, name="", n_frames=20):
        self.rate = rate
        self.kind = kind
        self.name = name
        self.n_frames = n_frames
        self._sxy = self._sxx = self._rss = 0.0
        self._dof = 0
        self._seen = 0
        self.slope = None
        self.slope_err = None

    def __call__(self, frame, index):
        if self.rate is None or self._seen >= self.n_frames or frame.velocities is None:
            return frame
        v = frame.velocities[:, 0]
        y = frame.positions[:, 1]
        if v.size < 3 or not np.all(np.isfinite(v)):
            return frame
        dy, dv = y - y.mean(), v - v.mean()
        sxx, sxy = float(dy @ dy), float(dy @ dv)
        if sxx > 0:
            slope = sxy / sxx
            self._sxx += sxx
            self._sxy += sxy
            self._rss += float(np.sum((dv - slope * dy) ** 2))
            self._dof += v.size - 2
        self._seen += 1
        if self._seen == self.n_frames:
            self.finish()
        return frame

    def finish(self):
        """Decide (once enough frames were seen, or at the end of the pass)."""
        if self.slope is not None or self._sxx <= 0 or self._dof <= 0:
            return
        self.slope = self._sxy / self._sxx
        self.slope_err = float(np.sqrt(self._rss / self._dof / self._sxx))
        if self.slope_err > 0.1 * self.rate or abs(self.slope) < 0.5 * self.rate:
            return
        raw = self.slope + (self.rate if self.kind == "total" else 0.0)
        ratio = raw / self.rate
        if self.kind == "total" and abs(ratio) < 0.5:
            advice = ("they look non-affine already (as fix brownian writes them); read them "
                      "with velocities='nonaffine' (--velocities nonaffine)")
        elif self.kind == "nonaffine" and abs(ratio - 1.0) < 0.5:
            advice = ("they look total (affine flow included); read them with "
                      "velocities='total' (--velocities total)")
        else:
            advice = "neither total (1 x rate) nor non-affine (0): check rate and velocities"
        warnings.warn(f"{self.name}: velocities read as {self.kind}, but the slope of v_x against "
                      f"y in the file is {raw:.4g} = {ratio:.3g} x rate: {advice}",
                      VelocityConventionWarning, stacklevel=2)
