"""A scene: one simulation at fixed (N, phi, rate, ...) and the observables it records.

A scene is described by a small TOML file (or command-line flags) and
validated up front, before any work is done, so that a typo or an impossible
value costs a one-line error instead of an hour of computing.

Example scene file::

    n = 512                  # number of disks (even: half small, half large)
    phi = 0.84               # packing fraction
    rate = 1e-3              # shear rate, 1/t0
    dt = 0.1                 # time step, t0 = eta/k
    seed = 1
    warmup_strain = 1.0      # discarded before measuring (paper: 1)
    production_strain = 10.0
    observables = ["msd", "corr", "stress", "mobile"]

Cost model: a scene takes ``(warmup_strain + production_strain) / (rate * dt)``
steps, each costing roughly N x (20 ns) on one core.
"""

import dataclasses
import math
from dataclasses import dataclass, fields

from ..analysis import observables as _registry
from ..errors import InputError

try:
    import tomllib
except ImportError:  # Python 3.10: the same parser, from PyPI (a dependency there)
    import tomli as tomllib

__all__ = ["Scene", "OBSERVABLES", "load_toml", "scene_name"]

#: The built-in observables a scene can record (the registry,
#: :mod:`shearjam.analysis.observables`, is the full and current list).
#: ``msd``: transverse mean squared displacement and D/rate;
#: ``corr``: velocity correlation C(x) and xi; ``stress``: pressure and shear
#: stress time series and means; ``mobile``: mobile-particle fraction and the
#: last snapshot (for the paper's snapshot figure).
OBSERVABLES = ("msd", "corr", "stress", "mobile")


@dataclass(frozen=True)
class Scene:
    """Parameters of one sheared simulation.

    Units: lengths d0 (mean disk diameter), times t0 = eta/k, stiffness k.

    Parameters
    ----------
    n : int
        Number of disks (even: n/2 small, n/2 large, diameter ratio 1.4).
    phi : float
        Packing fraction, in (0, 1).
    rate : float
        Shear rate, 1/t0, > 0.
    dt : float
        Time step, t0.  Checked against the simulator's stability limit.
    k : float
        Contact stiffness.
    alpha : float
        Contact-force exponent (2 harmonic, 2.5 Hertzian).
    eta : float
        Damping coefficient.
    seed : int
        Seed of the random initial packing; the dynamics is deterministic.
    warmup_strain : float
        Strain run (and discarded) before measuring; paper: 1.
    production_strain : float
        Strain over which observables are measured.
    observables : tuple of str
        Registered observable names (:mod:`shearjam.analysis.observables`;
        built in: :data:`OBSERVABLES`), at least one; only these are
        computed and stored.
    msd_interval, corr_interval, stress_interval, mobile_interval : float
        Sampling interval of each observable, in strain units (converted to
        steps: ``max(1, round(interval / (rate dt)))``).  A registered
        observable names the parameter it uses (or has its own default).
    checkpoint_strain : float
        Strain between checkpoints (a killed run loses at most this much).
    relax_steps : int
        Maximum number of steps of the rate-0 relaxation of the random packing.
    relax_force_tol : float
        The relaxation stops once the largest force on a disk is below
        this, k d0.  Default 1e-2: a stable start, reached in ~1000 steps;
        the warm-up erases the start (docs/simulate.md, "Relaxation").
        Before, 1e-6, which the overdamped relaxation never reached in its
        cap of 20 000 steps.
    max_msd_strain : float
        D/rate is averaged over lags 1 < gamma < this (paper: 100), capped
        at a quarter of the production strain (``D_over_rate_window_capped``
        says so); its error needs 3 time blocks at least as long as the first
        lag (blocks are powers of two times 16 samples, up to twice the lag), so
        D/rate needs a production strain of about 8 or more (NaN error
        otherwise).
    mobile_threshold : float
        A disk is mobile when its non-affine speed exceeds this times
        d0 rate (paper: 10).
    allow_large_strain_step : bool
        Run although the strain per step rate dt exceeds
        ``shearjam.simulate.stability.MAX_STRAIN_PER_STEP`` (mean p and
        sigma then miss their 1% accuracy; docs/simulate.md).  Default: refuse.
    max_steps : int
        Refuse a scene of more warm-up plus production steps than this
        (default 1e9, about 4 core-hours at N = 1024): a rate of 1e-12 would
        otherwise start a 1e13-step run.
    """

    n: int
    phi: float
    rate: float
    dt: float = 0.1
    k: float = 1.0
    alpha: float = 2.0
    eta: float = 1.0
    seed: int = 0
    warmup_strain: float = 1.0
    production_strain: float = 10.0
    observables: tuple = ("msd", "corr", "stress")
    msd_interval: float = 0.016
    corr_interval: float = 0.1
    stress_interval: float = 0.01
    mobile_interval: float = 0.1
    checkpoint_strain: float = 1.0
    relax_steps: int = 20000
    relax_force_tol: float = 1e-2
    max_msd_strain: float = 100.0
    mobile_threshold: float = 10.0
    allow_large_strain_step: bool = False
    max_steps: int = 10 ** 9

    def __post_init__(self):
        obs = self.observables
        if isinstance(obs, str):
            obs = [s.strip() for s in obs.split(",") if s.strip()]
        object.__setattr__(self, "observables", tuple(obs))
        self.validate()

    # -- construction --------------------------------------------------------
    @classmethod
    def from_dict(cls, data, *, source="scene"):
        """Build a scene from a mapping, rejecting unknown keys.

        Parameters
        ----------
        data : mapping
            Keys are the field names of :class:`Scene`.
        source : str
            Where the mapping came from, used in error messages.
        """
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise InputError(f"{source}: unknown key(s) {', '.join(map(repr, unknown))}; "
                             f"allowed: {', '.join(sorted(names))}")
        missing = [name for name in ("n", "phi", "rate") if name not in data]
        if missing:
            raise InputError(f"{source}: missing required key(s) {', '.join(missing)}")
        kwargs = {}
        for f in fields(cls):
            if f.name in data:
                kwargs[f.name] = _coerce(f, data[f.name], source)
        try:
            return cls(**kwargs)
        except InputError as exc:
            raise InputError(f"{source}: {exc}") from None

    @classmethod
    def from_toml(cls, path):
        """Read a scene file (TOML); see the module docstring for an example."""
        return cls.from_dict(load_toml(path), source=str(path))

    def to_dict(self):
        """Plain-Python mapping of every parameter (round-trips through :meth:`from_dict`)."""
        d = dataclasses.asdict(self)
        d["observables"] = list(self.observables)
        return d

    def to_toml(self):
        """The scene as TOML text (the file :meth:`from_toml` reads)."""
        lines = []
        for key, value in self.to_dict().items():
            lines.append(f"{key} = {_toml_value(value)}")
        return "\n".join(lines) + "\n"

    def replace(self, **changes):
        """A copy with some parameters changed (validated again)."""
        return dataclasses.replace(self, **changes)

    # -- derived quantities --------------------------------------------------
    def steps_for_strain(self, strain):
        """Number of steps that apply ``strain`` at this rate: strain / (rate dt)."""
        return int(round(strain / (self.rate * self.dt)))

    @property
    def warmup_steps(self):
        """Steps of the warm-up."""
        return self.steps_for_strain(self.warmup_strain)

    @property
    def production_steps(self):
        """Steps of the production run."""
        return self.steps_for_strain(self.production_strain)

    @property
    def total_steps(self):
        """Steps of warm-up plus production (the relaxation is extra and small)."""
        return self.warmup_steps + self.production_steps

    def interval_steps(self, observable):
        """Sampling interval of ``observable`` in steps (at least 1), as the registry defines it."""
        return max(1, self.steps_for_strain(_registry.get(observable).interval_strain(self)))

    @property
    def checkpoint_steps(self):
        """Steps between checkpoints (at least 1)."""
        return max(1, self.steps_for_strain(self.checkpoint_strain))

    @property
    def name(self):
        """Folder name used by sweeps, e.g. ``phi0.8400_rate1.00e-03_seed1``."""
        return scene_name(self.phi, self.rate, self.seed)

    @property
    def cost(self):
        """Estimated work in particle-steps, N x total steps (sweeps balance by it)."""
        return self.n * self.total_steps

    # -- validation ----------------------------------------------------------
    def validate(self):
        """Check every parameter; raise :class:`~shearjam.errors.InputError` naming the first bad one."""
        _check(isinstance(self.n, int) and not isinstance(self.n, bool) and self.n >= 2,
               f"n must be an integer >= 2, got {self.n!r}")
        _check(self.n % 2 == 0, f"n must be even (half small, half large disks), got {self.n}")
        _check(_finite(self.phi) and 0.0 < self.phi < 1.0, f"phi must be in (0, 1), got {self.phi!r}")
        _check(_finite(self.rate) and self.rate > 0, f"rate must be > 0 (1/t0), got {self.rate!r}")
        for name in ("dt", "k", "eta"):
            value = getattr(self, name)
            _check(_finite(value) and value > 0, f"{name} must be > 0, got {value!r}")
        _check(_finite(self.alpha) and self.alpha >= 2.0,
               f"alpha must be >= 2 (2 harmonic, 2.5 Hertzian), got {self.alpha!r}")
        _check(isinstance(self.seed, int) and not isinstance(self.seed, bool) and self.seed >= 0,
               f"seed must be a non-negative integer, got {self.seed!r}")
        _check(_finite(self.warmup_strain) and self.warmup_strain >= 0,
               f"warmup_strain must be >= 0, got {self.warmup_strain!r}")
        _check(_finite(self.production_strain) and self.production_strain > 0,
               f"production_strain must be > 0, got {self.production_strain!r}")
        _registry.check_names(self.observables)
        for f in fields(self):
            if f.name.endswith("_interval"):
                value = getattr(self, f.name)
                _check(_finite(value) and value > 0, f"{f.name} must be > 0 (strain), got {value!r}")
        _check(_finite(self.checkpoint_strain) and self.checkpoint_strain > 0,
               f"checkpoint_strain must be > 0, got {self.checkpoint_strain!r}")
        _check(isinstance(self.relax_steps, int) and self.relax_steps >= 0,
               f"relax_steps must be a non-negative integer, got {self.relax_steps!r}")
        _check(_finite(self.relax_force_tol) and self.relax_force_tol > 0,
               f"relax_force_tol must be > 0, got {self.relax_force_tol!r}")
        _check(_finite(self.mobile_threshold) and self.mobile_threshold > 0,
               f"mobile_threshold must be > 0, got {self.mobile_threshold!r}")
        _check(_finite(self.max_msd_strain) and self.max_msd_strain > 1,
               f"max_msd_strain must be > 1, got {self.max_msd_strain!r}")
        _check(isinstance(self.allow_large_strain_step, bool),
               f"allow_large_strain_step must be true or false, got {self.allow_large_strain_step!r}")
        _check(isinstance(self.max_steps, int) and not isinstance(self.max_steps, bool) and self.max_steps >= 1,
               f"max_steps must be a positive integer, got {self.max_steps!r}")
        from ..simulate.stability import MAX_STRAIN_PER_STEP
        _check(self.allow_large_strain_step or self.rate * self.dt <= MAX_STRAIN_PER_STEP * (1 + 1e-9),
               f"strain per step rate*dt = {self.rate * self.dt:.3g} exceeds its accuracy limit "
               f"{MAX_STRAIN_PER_STEP:g} (docs/simulate.md, time-step accuracy): use dt <= "
               f"{MAX_STRAIN_PER_STEP / self.rate:.3g}, or set allow_large_strain_step = true")
        _check(self.total_steps <= self.max_steps,
               f"the scene needs {self.total_steps:.3g} steps (warm-up + production at rate {self.rate:g}, "
               f"dt {self.dt:g}), more than max_steps = {self.max_steps:.3g}: raise the rate or shorten "
               "the strain, or raise max_steps if you mean it")
        _check(self.production_steps >= 1,
               f"production_strain {self.production_strain} is less than one step at rate {self.rate}")
        if "msd" in self.observables:
            _check(self.production_strain > 1.0,
                   "msd needs production_strain > 1 (D/rate averages Delta^2/(2 gamma) over gamma > 1), "
                   f"got {self.production_strain}")
        return self


def scene_name(phi, rate, seed):
    """Folder name of the scene at (phi, rate, seed) in a sweep."""
    return f"phi{float(phi):.4f}_rate{float(rate):.2e}_seed{int(seed)}"


def load_toml(path):
    """Read a TOML file; a syntax error becomes a one-line :class:`InputError`."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML: {exc}") from None
    except IsADirectoryError:
        raise InputError(f"{path} is a folder, not a TOML file") from None


def _check(condition, message):
    if not condition:
        raise InputError(message)


def _finite(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _coerce(f, value, source):
    # TOML distinguishes 1 from 1.0; users should not have to.
    if f.type in (float, "float") and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if f.type in (int, "int") and isinstance(value, float) and value.is_integer():
        return int(value)
    if f.name == "observables":
        if isinstance(value, str):
            value = [s.strip() for s in value.split(",") if s.strip()]
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise InputError(f"{source}: observables must be a list of names, got {value!r}")
        return tuple(value)
    return value


def _toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float):
        return repr(value)
    return str(value)
