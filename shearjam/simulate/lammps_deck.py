"""Write a LAMMPS deck that runs shearjam's model, and run it.

For systems that outgrow one machine, a scene can be handed to LAMMPS (with
MPI).  :func:`write_lammps_deck` writes a data file, an input script and a
small JSON side file; :func:`run_lammps` runs it with the ``lmp`` executable
(optionally under ``mpirun``).  The analysis reads the dump it writes
(``shearjam.analysis.read_trajectory(path, format='lammps-dump')``).

Mapping of the model (units d0 = 1, t0 = eta/k = 1, LAMMPS ``units lj``)
-----------------------------------------------------------------------
===========================================  =====================================
shearjam                                     LAMMPS
===========================================  =====================================
2D, cell a=(Lx,0,0), b=(xy,Ly,0)             ``dimension 2``, triclinic box
                                             ``0 Lx / 0 Ly / -0.5 0.5``, tilt ``xy``
species of radius R_t                        atom type t (one per distinct radius,
                                             smallest first), ``atom_style sphere``
                                             with diameter 2 R (dumped as ``radius``)
f_ij = k delta n_ij, E = k/2 delta^2         ``pair_style harmonic/cut``,
                                             ``pair_coeff I J k/2 R_I+R_J`` for every
                                             I <= J (mixing would give the wrong
                                             cutoff for unlike pairs)
f_ij = k delta^(alpha-1) n_ij (alpha != 2)   ``pair_style lepton``,
                                             ``k/alpha*(R_I+R_J-r)^alpha``
polydisperse (> MAX_TYPES distinct radii)    one type, ``pair_style lepton/sphere``,
                                             ``k/alpha*max(0,radi+radj-r)^alpha``
v_i = F_i / eta (non-affine part)            ``fix brownian 1.0 SEED rng none
                                             gamma_t eta`` (dx = dt F / gamma_t)
u(r) = (rate y, 0), Lees-Edwards             ``fix deform 1 xy erate rate remap x
                                             flip yes`` (affine remap of x each step)
p = (tau_xx + tau_yy)/2, sigma = -tau_xy     ``compute pressure NULL virial``:
                                             p = c_virial, sigma = -c_virial[4]
===========================================  =====================================

Order of operations, and the one-step offset
--------------------------------------------
Inside a LAMMPS step, ``fix brownian`` moves the atoms by dt F/eta with the
forces of the previous step, forces are computed, and then ``fix deform``
(end of step) shears the box by rate dt Ly and maps x affinely,
x += rate dt (y - ylo).  So the configuration at which LAMMPS computes forces
(before the end-of-step remap), with the box of the step before, follows
exactly shearjam's forward Euler step x += dt (rate y + F/eta).  The one
difference is the start of every ``run``: its first step moves the atoms by
dt F/eta only, without the affine part.  Hence a LAMMPS run of n steps from a
configuration equals shearjam's one step at rate 0 followed by n - 1 steps
at ``rate``; LAMMPS's output at step n (dump, thermo) shows

- forces, p and sigma of shearjam's state after those n steps,
- positions and box of that state advanced by one affine step
  (x += rate dt y, xy += rate dt Ly),
- velocities vx, vy = F/eta of the step before (the displacement of the step
  that led there, divided by dt): use fx/eta for the current non-affine
  velocity.

In steady state this offset is immaterial (a strain rate dt out of phase); the
cross-check in ``tests/test_lammps_crosscheck.py`` accounts for it exactly.
When the box tilt passes +-Lx/2, LAMMPS flips it by Lx at the next step (a
lattice-equivalent remap, like shearjam's) and updates the image flags so that
unwrapped x = x + ix Lx + iy xy stays continuous.
"""

import json
import os
import re
import shutil
import subprocess
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .._atomic import atomic_write_text
from ..errors import InputError, ShearjamError
from ..system import get_box, get_radii, get_shear_strain
from .calculator import check_contact_law

#: Names of the files of a deck inside its folder.
DATA_NAME = "data.disks"
INPUT_NAME = "in.shear"
STRESS_NAME = "stress.dat"
LOG_NAME = "log.lammps"
META_NAME = "shearjam_deck.json"

#: Up to this many distinct radii get one atom type each (per-type pair
#: styles, the fastest); more use one type and per-atom radii.
MAX_TYPES = 32

# Marsaglia seed LAMMPS requires even though rng none draws no numbers.
_UNUSED_SEED = 12345

_LOOP_RE = re.compile(
    r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
_DANGEROUS_RE = re.compile(r"Dangerous builds = (\d+)")

# Runs a deck through the LAMMPS Python module (for installs without lmp).
_MODULE_RUNNER = (
    "import sys, lammps\n"
    "lmp = lammps.lammps(cmdargs=['-log', sys.argv[2], '-screen', 'none', '-nocite'])\n"
    "lmp.file(sys.argv[1])\n"
    "lmp.close()\n")


@dataclass(frozen=True)
class LammpsDeck:
    """Files of a LAMMPS deck written by :func:`write_lammps_deck`.

    Attributes
    ----------
    directory, data, input, dump, stress, log, meta : str
        Folder of the deck and paths of its data file, input script, dump
        (None when no dump is written), stress time series, LAMMPS log and
        JSON side file with the parameters (rate, dt, k, eta, alpha, initial
        strain, radius of each type, step counts).
    """

    directory: str
    data: str
    input: str
    dump: object
    stress: str
    log: str
    meta: str

    def to_dict(self):
        """Paths as a plain dict."""
        return asdict(self)


@dataclass(frozen=True)
class LammpsRun:
    """Outcome of :func:`run_lammps`.

    Attributes
    ----------
    log : str
        Path of the LAMMPS log file.
    nprocs : int
        MPI ranks used.
    loop_time_s : float
        LAMMPS's "Loop time" of the last ``run`` command (setup excluded), s.
    steps, natoms : int
        Steps and atoms of that last ``run``.
    wall_s : float
        Wall time of the whole process, s (setup and I/O included).
    dangerous_builds : int
        LAMMPS's count of neighbour-list builds after which an atom could have
        missed a contact, summed over all runs of the deck (0 for a safe skin
        and ``neigh_modify every 1 delay 0 check yes``).
    backend : str
        ``"lmp"`` (executable) or ``"python"`` (the ``lammps`` module).
    """

    log: str
    nprocs: int
    loop_time_s: float
    steps: int
    natoms: int
    wall_s: float
    dangerous_builds: int
    backend: str

    @property
    def ns_per_particle_step(self):
        """Loop time per particle and step, ns."""
        return 1e9 * self.loop_time_s / (self.steps * self.natoms)

    def to_dict(self):
        """Fields (and ns_per_particle_step) as a plain dict."""
        d = asdict(self)
        d["ns_per_particle_step"] = self.ns_per_particle_step
        return d


def _fmt(x):
    """Shortest text that parses back to exactly the same double."""
    return repr(float(x))


def lammps_types(atoms):
    """Assign a LAMMPS atom type to every disk: one type per distinct radius.

    Parameters
    ----------
    atoms : ase.Atoms
        Disks with radii (see :mod:`shearjam.system`).

    Returns
    -------
    types : ndarray of int, shape (N,)
        Type of each atom, 1-based, types ordered by increasing radius (for the
        bidisperse mixture: 1 = small, 2 = large, as ``atoms.numbers``).
    type_radii : ndarray, shape (ntypes,), or None
        Radius of each type, d0.  None for a polydisperse system (more than
        ``MAX_TYPES`` distinct radii): all atoms are then type 1 and the
        deck reads each atom's own radius (``pair_style lepton/sphere``).
    """
    radii = get_radii(atoms)
    type_radii, inverse = np.unique(radii, return_inverse=True)
    if type_radii.size > MAX_TYPES:
        return np.ones(len(radii), dtype=np.int64), None
    return inverse.reshape(-1).astype(np.int64) + 1, type_radii


def format_lammps_data(atoms, *, image=None):
    """Text of a LAMMPS data file (``atom_style sphere``, 2D triclinic box).

    Parameters
    ----------
    atoms : ase.Atoms
        Disks in shearjam's cell convention (rows a=(Lx,0,0), b=(xy,Ly,0)).
    image : array_like of int, shape (N, 2), optional
        Image flags (ix, iy) to write; zeros by default.

    Returns
    -------
    str
        The data file; coordinates are written with 17 significant digits, so
        LAMMPS reads back exactly the same doubles.
    """
    lx, ly, xy = get_box(atoms)
    types, type_radii = lammps_types(atoms)
    radii = get_radii(atoms)
    pos = np.asarray(atoms.get_positions(), dtype=float)
    n = len(atoms)
    if image is None:
        image = np.zeros((n, 2), dtype=np.int64)
    image = np.asarray(image, dtype=np.int64)
    if image.shape != (n, 2):
        raise InputError(f"image flags must have shape ({n}, 2), got {image.shape}")
    if not np.all(np.isfinite(pos)):
        raise InputError("atom positions must be finite")
    lines = [
        "LAMMPS data file written by shearjam (2D soft disks, sheared cell)",
        "",
        f"{n} atoms",
        f"{1 if type_radii is None else type_radii.size} atom types",
        "",
        f"0.0 {_fmt(lx)} xlo xhi",
        f"0.0 {_fmt(ly)} ylo yhi",
        "-0.5 0.5 zlo zhi",
        f"{_fmt(xy)} 0.0 0.0 xy xz yz",
        "",
        "Atoms # sphere",
        "",
    ]
    # sphere columns: id type diameter density x y z ix iy iz
    for i in range(n):
        lines.append(
            f"{i + 1} {types[i]} {_fmt(2.0 * radii[i])} 1.0 {_fmt(pos[i, 0])} {_fmt(pos[i, 1])} 0.0 "
            f"{image[i, 0]} {image[i, 1]} 0")
    return "\n".join(lines) + "\n"


def _pair_lines(type_radii, k, alpha, max_radius):
    """pair_style and its pair_coeff lines (cutoff R_I + R_J for every pair of types)."""
    if type_radii is None:
        # polydisperse: one type, each atom's own radius (radi, radj) in the expression
        overlap = "max(0,radi+radj-r)"
        return [f"pair_style      lepton/sphere {_fmt(2.0 * max_radius)}",
                f'pair_coeff      * * "{_fmt(k / alpha)}*{overlap}^{_fmt(alpha)}"']
    nt = type_radii.size
    pairs = [(i + 1, j + 1, _fmt(type_radii[i] + type_radii[j]))
             for i in range(nt) for j in range(i, nt)]
    if alpha == 2.0:
        # harmonic/cut: E = K (rc - r)^2, so K = k/2 gives E = k/2 delta^2, F = k delta
        return ["pair_style      harmonic/cut"] + [
            f"pair_coeff      {i} {j} {_fmt(k / 2.0)} {rc}" for i, j, rc in pairs]
    # general power law: LAMMPS differentiates the expression analytically
    return [f"pair_style      lepton {_fmt(2.0 * type_radii.max())}"] + [
        f'pair_coeff      {i} {j} "{_fmt(k / alpha)}*({rc}-r)^{_fmt(alpha)}" {rc}'
        for i, j, rc in pairs]


def format_lammps_input(type_radii, *, max_radius=None, rate, dt, k, eta, alpha, steps,
                        dump_every, thermo_every, relax_steps=0, strain0=0.0, dump_name="dump.lammpstrj",
                        data_name=DATA_NAME, stress_name=STRESS_NAME, skin=0.3):
    """Text of the LAMMPS input script (see the module docstring for the mapping)."""
    L = []
    L += [
        "# shearjam model on LAMMPS: overdamped soft disks in simple shear (Lees-Edwards as a",
        "# tilted box). v_i = u(r_i) + F_i/eta, u = (rate*y, 0), forward Euler; units d0, t0 = eta/k.",
        "# Each run's first step has no affine part (see shearjam.simulate.lammps_deck).",
        "units           lj",
        "dimension       2",
        "boundary        p p p",
        "atom_style      sphere",
        f"read_data       {data_name}",
        "",
    ]
    if type_radii is not None:
        type_radii = np.asarray(type_radii, dtype=float)
        max_radius = type_radii.max()
    elif max_radius is None:
        raise InputError("a polydisperse deck (type_radii None) needs max_radius")
    L += _pair_lines(type_radii, k, alpha, max_radius)
    L += [
        "",
        # check every step: fix deform moves atoms (and the box) every step
        f"neighbor        {_fmt(skin)} bin",
        "neigh_modify    every 1 delay 0 check yes",
        f"timestep        {_fmt(dt)}",
        "",
        # noise-free overdamped drift: x += dt F / gamma_t, v = F / gamma_t
        f"fix             drift all brownian 1.0 {_UNUSED_SEED} rng none gamma_t {_fmt(eta)}",
        "fix             plane all enforce2d",
        # virial only: the kinetic term of LAMMPS's pressure has no meaning here
        "compute         virial all pressure NULL virial",
        "variable        p equal c_virial",
        "variable        sigma equal -c_virial[4]",
    ]
    thermo = [
        "thermo_style    custom step v_strain v_p v_sigma c_virial[1] c_virial[2] c_virial[4] pe",
        "thermo_modify   norm no format float %.17g",
        f"thermo          {int(thermo_every)}",
    ]
    if relax_steps:
        # the sheared run, its dump and stress series count steps from 0
        L += [f"variable        strain equal {_fmt(strain0)}"] + thermo
        L += ["", "# relaxation at rate 0", f"run             {int(relax_steps)}",
              "reset_timestep  0", ""]
    # strain of the box at each output step (the tilt alone loses it at flips);
    # an equal-style variable may be redefined
    L.append(f"variable        strain equal {_fmt(strain0)}+{_fmt(rate * dt)}*step")
    if not relax_steps:
        L += thermo
    if rate != 0.0:
        L.append(f"fix             shear all deform 1 xy erate {_fmt(rate)} remap x flip yes")
    L += [
        f"fix             stress all ave/time {int(thermo_every)} 1 {int(thermo_every)} "
        f"v_strain v_p v_sigma c_virial[1] c_virial[2] c_virial[4] "
        f"file {stress_name} format \" %.17g\"",
    ]
    if dump_every:
        L += [
            f"dump            traj all custom {int(dump_every)} {dump_name} "
            "id type radius x y vx vy fx fy ix iy",
            "dump_modify     traj sort id format float %.17g",
        ]
    L += [f"run             {int(steps)}", ""]
    return "\n".join(L)


def write_lammps_deck(atoms, out_dir, *, rate, dt=0.1, k=1.0, eta=1.0, alpha=2.0, steps,
                      dump_every=None, thermo_every=None, relax_steps=0,
                      dump_name="dump.lammpstrj", image=None):
    """Write a LAMMPS deck that runs shearjam's overdamped shear dynamics.

    Parameters
    ----------
    atoms : ase.Atoms
        Disks with radii, in shearjam's cell convention; the current tilt and
        ``atoms.info['shear_strain']`` are the starting point.
    out_dir : str or path
        Folder to write into (created if needed).
    rate : float
        Shear rate, 1/t0 (0 for a relaxation, negative allowed).
    dt : float
        Time step, t0.
    k : float
        Contact stiffness (force per overlap^(alpha-1)).
    eta : float
        Drag coefficient (LAMMPS ``gamma_t``).
    alpha : float
        Exponent of the contact energy k/alpha delta^alpha; 2 maps to
        ``pair_style harmonic/cut``, other values to ``pair_style lepton``
        (polydisperse systems always use ``pair_style lepton/sphere``).
    steps : int
        Steps of the sheared run.
    dump_every : int, optional
        Dump interval in steps; None or 0 writes no dump.
    thermo_every : int, optional
        Interval of thermo output and of the stress time series
        (``stress.dat``: step, strain, p, sigma, tau_xx, tau_yy, tau_xy, at
        the steps that are multiples of it, step 0 included); defaults to
        ``dump_every`` or ``steps``.
    relax_steps : int
        Steps at rate 0 run before the sheared run (0: none); the step count
        is then reset, so the sheared run's output counts steps from 0.
    dump_name : str
        File name of the dump, relative to ``out_dir``.
    image : array_like of int, shape (N, 2), optional
        Initial image flags.

    Returns
    -------
    LammpsDeck
        Paths of the files written (and of those LAMMPS will write).

    Raises
    ------
    InputError
        On impossible parameters or a cell not in shearjam's convention.
    """
    for name, value in (("dt", dt), ("eta", eta)):
        if not (np.isfinite(value) and value > 0):
            raise InputError(f"{name} must be positive and finite, got {value!r}")
    if not np.isfinite(rate):
        raise InputError(f"rate must be finite, got {rate!r}")
    k, alpha = check_contact_law(k, alpha)     # the simulator's own rule for the contact law
    steps = _count("steps", steps, minimum=0)
    relax_steps = _count("relax_steps", relax_steps, minimum=0)
    dump_every = _count("dump_every", dump_every or 0, minimum=0)
    if thermo_every is None:
        thermo_every = dump_every or max(steps, 1)
    thermo_every = _count("thermo_every", thermo_every, minimum=1)
    if os.path.basename(dump_name) != dump_name or not dump_name:
        raise InputError(f"dump_name must be a plain file name, got {dump_name!r}")

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _, type_radii = lammps_types(atoms)
    lx, ly, xy = get_box(atoms)
    strain0 = get_shear_strain(atoms)
    data_text = format_lammps_data(atoms, image=image)
    input_text = format_lammps_input(
        type_radii, max_radius=float(get_radii(atoms).max()), rate=float(rate), dt=float(dt),
        k=float(k), eta=float(eta), alpha=float(alpha), steps=steps, dump_every=dump_every,
        thermo_every=thermo_every,
        relax_steps=relax_steps, strain0=strain0, dump_name=dump_name)
    from .._version import __version__
    meta = {
        "shearjam_version": __version__,
        "n": len(atoms), "rate": float(rate), "dt": float(dt), "k": float(k),
        "eta": float(eta), "alpha": float(alpha), "steps": steps, "relax_steps": relax_steps,
        "dump_every": dump_every, "thermo_every": thermo_every,
        "initial_strain": strain0, "initial_box": [lx, ly, xy],
        "type_radii": (None if type_radii is None else
                       {str(t + 1): float(r) for t, r in enumerate(type_radii)}),
        "per_atom_radii": type_radii is None,
        "first_step_without_affine_part": True,
    }
    atomic_write_text(out / DATA_NAME, data_text)
    atomic_write_text(out / INPUT_NAME, input_text)
    atomic_write_text(out / META_NAME, json.dumps(meta, indent=1) + "\n")
    return LammpsDeck(
        directory=str(out), data=str(out / DATA_NAME), input=str(out / INPUT_NAME),
        dump=str(out / dump_name) if dump_every else None, stress=str(out / STRESS_NAME),
        log=str(out / LOG_NAME), meta=str(out / META_NAME))


def export_scene_deck(atoms, out_dir, *, rate, dt, k, eta, steps, dump_every, alpha=2.0,
                      thermo_every=None, relax_steps=0):
    """Write the LAMMPS deck of a scene (used by ``shearjam export-lammps``).

    Same as :func:`write_lammps_deck`; kept as the stable entry point for the
    scene exporter.  ``alpha = 2`` (harmonic, the paper) runs on
    ``pair_style harmonic/cut``; other exponents use ``pair_style lepton``.
    """
    return write_lammps_deck(
        atoms, out_dir, rate=rate, dt=dt, k=k, eta=eta, alpha=alpha, steps=steps,
        dump_every=dump_every, thermo_every=thermo_every, relax_steps=relax_steps)


def _count(name, value, minimum):
    """An integer count >= minimum, or InputError."""
    try:
        ivalue = int(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be an integer, got {value!r}") from None
    if ivalue != value or ivalue < minimum:
        raise InputError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return ivalue


def _lammps_env():
    """Environment for LAMMPS: the venv's shared libraries, one OpenMP thread."""
    env = dict(os.environ)
    lib = os.path.join(sys.prefix, "lib")
    old = env.get("LD_LIBRARY_PATH")
    env["LD_LIBRARY_PATH"] = lib + (os.pathsep + old if old else "")
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def find_lammps(executable=None):
    """Path of the LAMMPS executable (``lmp``), or None if there is none.

    Looks next to the running interpreter first (the ``lammps[mpi]`` wheel
    installs it there), then on PATH.
    """
    if executable is not None:
        return shutil.which(executable)
    here = os.path.join(os.path.dirname(sys.executable), "lmp")
    if os.access(here, os.X_OK):
        return here
    return shutil.which("lmp")


def find_mpirun():
    """Path of ``mpirun`` matching the LAMMPS wheel's MPI, or None."""
    here = os.path.join(os.path.dirname(sys.executable), "mpirun")
    if os.access(here, os.X_OK):
        return here
    return shutil.which("mpirun")


def lammps_module_works():
    """Whether the ``lammps`` Python module imports and starts (in a subprocess)."""
    code = "import lammps; lammps.lammps(cmdargs=['-log', 'none', '-screen', 'none']).close()"
    try:
        proc = subprocess.run([sys.executable, "-c", code], env=_lammps_env(),
                              capture_output=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return False
    return proc.returncode == 0


def run_lammps(deck, *, nprocs=1, backend="auto", executable=None, timeout=None):
    """Run a deck with LAMMPS, in the deck's folder.

    Parameters
    ----------
    deck : LammpsDeck or str
        A deck, or the folder holding one.
    nprocs : int
        MPI ranks; more than 1 runs ``mpirun -np nprocs lmp``.
    backend : {"auto", "lmp", "python"}
        ``"lmp"``: the LAMMPS executable; ``"python"``: the ``lammps`` Python
        module in a subprocess (one rank only; its shared libraries are found
        through ``LD_LIBRARY_PATH``, set here before the process starts);
        ``"auto"``: the executable if there is one, else the module.
    executable : str, optional
        LAMMPS executable (default: see :func:`find_lammps`).
    timeout : float, optional
        Seconds before the run is killed.

    Returns
    -------
    LammpsRun

    Raises
    ------
    ShearjamError
        If LAMMPS or mpirun is missing, or LAMMPS fails (the message carries
        the end of its output).
    """
    import time

    directory = Path(deck.directory if isinstance(deck, LammpsDeck) else deck)
    if not (directory / INPUT_NAME).exists():
        raise InputError(f"no LAMMPS deck ({INPUT_NAME}) in {directory}")
    nprocs = _count("nprocs", nprocs, minimum=1)
    if backend not in ("auto", "lmp", "python"):
        raise InputError(f"backend must be 'auto', 'lmp' or 'python', got {backend!r}")
    lmp = find_lammps(executable) if backend != "python" else None
    if backend == "lmp" and lmp is None:
        raise ShearjamError("LAMMPS executable 'lmp' not found (pip install 'lammps[mpi]')")
    if lmp is not None:
        used = "lmp"
        cmd = [lmp, "-in", INPUT_NAME, "-log", LOG_NAME, "-screen", "none", "-nocite"]
        if nprocs > 1:
            mpirun = find_mpirun()
            if mpirun is None:
                raise ShearjamError("mpirun not found: cannot run LAMMPS on several ranks")
            cmd = [mpirun, "-np", str(nprocs)] + cmd
    else:
        used = "python"
        if nprocs > 1:
            raise ShearjamError("several MPI ranks need the LAMMPS executable lmp "
                                "(pip install 'lammps[mpi]')")
        cmd = [sys.executable, "-c", _MODULE_RUNNER, INPUT_NAME, LOG_NAME]
    log = directory / LOG_NAME
    if log.exists():
        log.unlink()  # never read a stale log as this run's
    start = time.perf_counter()
    try:
        proc = subprocess.run(cmd, cwd=directory, env=_lammps_env(), capture_output=True,
                              text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise ShearjamError(f"LAMMPS did not finish within {timeout} s in {directory}") from None
    wall = time.perf_counter() - start
    log_text = log.read_text() if log.exists() else ""
    if proc.returncode != 0:
        tail = "\n".join((log_text + proc.stdout + proc.stderr).strip().splitlines()[-8:])
        if used == "python" and "No module named" in proc.stderr:
            tail = "the lammps Python module is not installed (pip install 'lammps[mpi]')"
        raise ShearjamError(f"LAMMPS failed (exit {proc.returncode}) in {directory}:\n{tail}")
    loops = _LOOP_RE.findall(log_text)
    if not loops:
        raise ShearjamError(f"LAMMPS log {log} has no 'Loop time' line")
    loop_s, procs, steps, natoms = loops[-1]
    dangerous = sum(int(d) for d in _DANGEROUS_RE.findall(log_text))
    return LammpsRun(log=str(log), nprocs=int(procs), loop_time_s=float(loop_s),
                     steps=int(steps), natoms=int(natoms), wall_s=wall,
                     dangerous_builds=dangerous, backend=used)


def read_stress_series(path):
    """Read the ``stress.dat`` time series a deck writes.

    Returns
    -------
    pandas.DataFrame
        Columns step, strain, pressure, shear_stress (paper signs), tau_xx,
        tau_yy, tau_xy (virial / area, k).
    """
    import pandas as pd

    table = np.loadtxt(path, comments="#", ndmin=2)
    cols = ["step", "strain", "pressure", "shear_stress", "tau_xx", "tau_yy", "tau_xy"]
    df = pd.DataFrame(table, columns=cols)
    df["step"] = df["step"].astype(np.int64)
    return df
