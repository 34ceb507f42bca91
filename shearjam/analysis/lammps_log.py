"""What a LAMMPS user has beside the dump: thermo columns of the log, sizes in the data file.

:func:`read_thermo` reads the thermo table(s) of a ``log.lammps`` into one
pandas table indexed by step; :func:`parse_stress_columns` reads a spec such
as ``"pressure=Press,shear_stress=-Pxy"`` naming the columns that hold the
pressure and the shear stress (a leading ``-`` flips the sign: LAMMPS's
``pxy`` is minus the paper's sigma); :func:`radii_from_data_file` reads disk
radii from a LAMMPS data file (``atom_style sphere`` diameters, or the cutoffs
``2 R`` of like pairs in ``Pair Coeffs``/``PairIJ Coeffs`` of
``pair_style harmonic/cut``).  :func:`parse_type_radii` reads ``1=0.4167,2=0.5833``.
"""

import os

import numpy as np

from ..errors import InputError

#: default thermo columns: ``thermo_style custom step press pxy``
DEFAULT_LOG_COLUMNS = "pressure=Press,shear_stress=-Pxy"
_ROLES = ("pressure", "shear_stress")


def _key_values(spec, usage):
    """``[(key, value), ...]`` of a dict, or of a ``"key=value,key=value"`` string (stripped)."""
    if isinstance(spec, dict):
        return list(spec.items())
    items = []
    for part in str(spec).split(","):
        if part.strip():
            key, eq, value = part.partition("=")
            if not eq:
                raise InputError(f"{usage}, got {spec!r}")
            items.append((key.strip(), value.strip()))
    return items


def parse_stress_columns(spec):
    """``{"pressure": (name, sign), "shear_stress": (name, sign)}`` from a spec string or dict.

    Parameters
    ----------
    spec : str or dict
        ``"pressure=NAME,shear_stress=-NAME"``; a leading ``-`` on a name
        multiplies that column by -1.  A dict maps the roles to names the
        same way.
    """
    items = _key_values(spec, "stress columns must be 'pressure=NAME,shear_stress=NAME'")
    out = {}
    for role, name in items:
        if role not in _ROLES:
            raise InputError(f"unknown stress role {role!r} in {spec!r}: use pressure= and "
                             "shear_stress=")
        name = str(name)
        sign = -1.0 if name.startswith("-") else 1.0
        name = name.lstrip("-").strip()
        if not name:
            raise InputError(f"empty column name for {role} in {spec!r}")
        out[role] = (name, sign)
    missing = [r for r in _ROLES if r not in out]
    if missing:
        raise InputError(f"stress columns {spec!r} name no column for {', '.join(missing)}")
    return out


def read_thermo(path):
    """Thermo output of a LAMMPS log as one table, indexed by ``Step``.

    Every thermo block (one per ``run``) is read; where consecutive runs
    repeat a step (the last row of one run is the first of the next), the
    later row is kept.  Lines inside a block that are not rows of numbers
    (warnings) are skipped.

    Parameters
    ----------
    path : str or os.PathLike
        The log (``log.lammps`` or the file of ``-log``).

    Returns
    -------
    pandas.DataFrame
        One column per thermo keyword, as LAMMPS names it in the header
        (``Step``, ``Press``, ``Pxy``, ``c_vir[4]`` ...), index ``Step``.
    """
    import pandas as pd
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"no such LAMMPS log: {path}")
    blocks = []
    header = None
    rows = []
    with open(path, "r", errors="replace") as handle:
        for line in handle:
            words = line.split()
            if header is None:
                if words[:1] == ["Step"] and len(words) >= 2:
                    header, rows = words, []
                continue
            if line.startswith("Loop time") or (words[:1] == ["Step"]):
                blocks.append(pd.DataFrame(rows, columns=header))
                header = words if words[:1] == ["Step"] else None
                rows = []
                continue
            if len(words) != len(header):
                continue
            try:
                rows.append([float(w) for w in words])
            except ValueError:
                continue
    if header is not None and rows:
        blocks.append(pd.DataFrame(rows, columns=header))   # a log cut short by a crash
    blocks = [b for b in blocks if len(b)]
    if not blocks:
        raise InputError(f"{path}: no thermo table (a header line starting with 'Step' and rows "
                         "of numbers; was thermo_style changed to yaml or one line?)")
    table = pd.concat(blocks, ignore_index=True)
    table["Step"] = table["Step"].astype(np.int64)
    table = table.drop_duplicates(subset="Step", keep="last").set_index("Step")
    return table


class ThermoStresses:
    """Pressure and shear stress of each frame, looked up by step in a LAMMPS log.

    Parameters
    ----------
    path : str or os.PathLike
        The LAMMPS log.
    columns : str or dict
        See :func:`parse_stress_columns` (default ``pressure=Press,shear_stress=-Pxy``).
    """

    def __init__(self, path, columns=DEFAULT_LOG_COLUMNS):
        self.path = os.fspath(path)
        self.columns = parse_stress_columns(columns)
        self.table = read_thermo(path)
        absent = [name for name, _ in self.columns.values() if name not in self.table.columns]
        if absent:
            raise InputError(f"{self.path}: no thermo column {', '.join(map(repr, absent))}; the "
                             f"log has {', '.join(self.table.columns)}")
        self._values = {role: self.table[name].to_numpy(float) * sign
                        for role, (name, sign) in self.columns.items()}
        self._steps = self.table.index.to_numpy()

    def __call__(self, frame, index):
        """Set ``frame.pressure`` and ``frame.shear_stress`` from the row of ``frame.step``."""
        row = np.searchsorted(self._steps, frame.step)
        if frame.step < 0 or row >= self._steps.size or self._steps[row] != frame.step:
            raise InputError(
                f"{self.path}: no thermo row at step {frame.step} (frame {index}): the log must "
                "print thermo at every dumped step (a thermo interval that divides the dump "
                "interval)")
        frame.pressure = float(self._values["pressure"][row])
        frame.shear_stress = float(self._values["shear_stress"][row])
        return frame


def parse_type_radii(spec):
    """``{type: radius}`` from ``"1=0.4167,2=0.5833"`` (types as int when they look like one).

    A dict is checked and returned.  Radii in d0, positive.
    """
    items = _key_values(spec, "radii per type must be 'TYPE=RADIUS,...'")
    if not isinstance(spec, dict):
        items = [(int(key) if key.lstrip("-").isdigit() else key, value) for key, value in items]
    out = {}
    for key, value in items:
        try:
            value = float(value)
        except ValueError:
            raise InputError(f"radius of type {key!r} is not a number: {value!r}") from None
        if not (np.isfinite(value) and value > 0):
            raise InputError(f"radius of type {key!r} must be positive, got {value}")
        out[key] = value
    if not out:
        raise InputError("no radii given")
    return out


def _sections(lines):
    """Map of a data file's section names (first word(s) before ``#``) to their lines."""
    names = ("Atoms", "Velocities", "Masses", "Pair Coeffs", "PairIJ Coeffs", "Bonds",
             "Angles", "Dihedrals", "Impropers", "Ellipsoids", "Lines", "Triangles", "Bodies",
             "Bond Coeffs", "Angle Coeffs")
    out, current = {}, None
    for line in lines:
        text = line.split("#", 1)[0].strip()
        if text in names:
            current = text
            out[current] = {"style": line.split("#", 1)[1].strip() if "#" in line else "",
                            "rows": []}
            continue
        if current is not None and text:
            if text[0].isalpha():
                current = None            # an unknown section: stop collecting
                continue
            out[current]["rows"].append(text.split())
    return out


def radii_from_data_file(path):
    """Disk radii from a LAMMPS data file.

    ``Atoms # sphere`` rows (``id type diameter density x y z ...``) give a
    radius per atom id; otherwise the like-pair cutoffs of ``Pair Coeffs`` or
    ``PairIJ Coeffs`` written for ``pair_style harmonic/cut``
    (``K rc``, rc = R_I + R_J, so R_I = rc_II / 2) give a radius per type.

    Returns
    -------
    dict
        ``{"by_id": {id: radius}}`` or ``{"by_type": {type: radius}}``, d0.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"no such LAMMPS data file: {path}")
    with open(path, "r", errors="replace") as handle:
        sections = _sections(handle.readlines()[1:])     # line 1 is a free comment
    atoms = sections.get("Atoms")
    if atoms and atoms["style"].split()[:1] == ["sphere"]:
        try:
            return {"by_id": {int(r[0]): 0.5 * float(r[2]) for r in atoms["rows"]}}
        except (ValueError, IndexError):
            raise InputError(f"{path}: malformed 'Atoms # sphere' rows") from None
    by_type = {}
    for name, like in (("Pair Coeffs", lambda r: (r[0], r[2])),
                       ("PairIJ Coeffs", lambda r: (r[0], r[3]) if r[0] == r[1] else None)):
        section = sections.get(name)
        if not section:
            continue
        if section["style"] and section["style"].split()[0] != "harmonic/cut":
            raise InputError(f"{path}: '{name} # {section['style']}': sizes are read only from "
                             "harmonic/cut cutoffs; give --radii per type instead")
        try:
            for row in section["rows"]:
                pair = like(row)
                if pair is not None:
                    by_type[int(pair[0])] = 0.5 * float(pair[1])
        except (ValueError, IndexError):
            raise InputError(f"{path}: malformed '{name}' rows (expected 'type K cutoff')") from None
    if not by_type:
        raise InputError(f"{path}: no radii (neither 'Atoms # sphere' diameters nor harmonic/cut "
                         "cutoffs in 'Pair Coeffs'); give --radii per type")
    return {"by_type": by_type}
