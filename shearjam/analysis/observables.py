"""The observable registry: one entry per observable a scene or ``shearjam analyze`` can compute.

Each :class:`Observable` says everything the rest of shearjam needs to know
about it: the accumulator that computes it (and how to build one from
:class:`Settings`), the frame fields it reads, the scene parameter holding
its sampling interval (strain), the series file it writes and the scalars it
reports.  :class:`~shearjam.sweep.Scene`, the scene runner, ``shearjam
analyze``, the sweep figures and ``shearjam export-lammps`` all read this
registry; adding an observable is one :func:`register` call (see
``docs/analysis.md``).

==========  ===================================  ===================  ==================================
name        accumulator                          interval parameter   series file
==========  ===================================  ===================  ==================================
``msd``     :class:`TransverseMSD`               ``msd_interval``     ``msd.csv``
``corr``    :class:`VelocityCorrelation`         ``corr_interval``    ``corr.csv``
``stress``  :class:`FlowCurve`                   ``stress_interval``  ``stress.csv``
``mobile``  :class:`MobileClusters`              ``mobile_interval``  ``mobile.csv``, ``snapshot.npz``
==========  ===================================  ===================  ==================================

The registry is a process-wide table (like matplotlib's colormap registry):
an observable registered by a program is seen by every scene it runs in
that process.
"""

import io
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from ..errors import InputError

__all__ = ["Observable", "Settings", "register", "unregister", "get", "names", "registered"]


@dataclass(frozen=True)
class Settings:
    """What the accumulator factories may read: the scene's (or the command line's) parameters.

    Parameters
    ----------
    rate : float
        Shear rate, 1/t0.
    discard_strain : float
        Transient strain left out at the start (0 in a scene: the warm-up is
        already discarded).
    seed : int
        Seed of any randomness of an estimator (the grid offsets of C(x)).
    stiffness : float
        Contact stiffness k (virial stresses from positions).
    mobile_threshold : float
        Mobile above ``mobile_threshold * d0 * rate``.
    msd_window : (float, float)
        Strain window of the D/rate average.
    """

    rate: float
    discard_strain: float = 1.0
    seed: int = 0
    stiffness: float = 1.0
    mobile_threshold: float = 10.0
    msd_window: tuple = (1.0, 100.0)


@dataclass(frozen=True)
class Observable:
    """One registered observable.

    Parameters
    ----------
    name : str
        Its name in scenes (``observables = [...]``) and on the command line.
    accumulator : type
        Its accumulator class (``requires``, ``update(frame)``, ``result()``;
        see :class:`~shearjam.analysis.base.Accumulator`).
    make : callable
        ``make(settings) -> accumulator`` for a :class:`Settings`.
    interval : str or None
        Name of the scene parameter holding the sampling interval (strain),
        e.g. ``"msd_interval"``; None: ``default_interval`` is used.
    default_interval : float
        Sampling interval (strain) when ``interval`` is None.
    series : str or None
        File name of the table written in the scene folder (``table(result)``).
    table : callable or None
        ``table(result) -> pandas.DataFrame`` written as ``series``.
    scalars : tuple of str
        Names of the scalars ``result.scalars()`` gives (in ``result.json``).
    extra_files : callable or None
        ``extra_files(result, settings) -> {file name: bytes}``: further files
        of the scene folder (the snapshot of ``mobile``).
    extra_names : tuple of str
        The names ``extra_files`` may write (readers look for them).
    description : str
        One line for help texts.
    """

    name: str
    accumulator: type
    make: Callable
    interval: Optional[str] = None
    default_interval: float = 0.1
    series: Optional[str] = None
    table: Optional[Callable] = None
    scalars: tuple = ()
    extra_files: Optional[Callable] = None
    extra_names: tuple = ()
    description: str = ""

    def __post_init__(self):
        if not self.name.isidentifier():
            raise InputError(f"observable name must be an identifier, got {self.name!r}")

    @property
    def fields(self):
        """The frame fields its accumulator reads (the class's ``requires``)."""
        return frozenset(getattr(self.accumulator, "requires", frozenset()))

    def interval_strain(self, params):
        """Sampling interval (strain) for a scene-like object ``params``."""
        if self.interval is None:
            return float(self.default_interval)
        return float(getattr(params, self.interval))


_REGISTRY = {}


def register(observable, *, replace=False):
    """Add ``observable`` to the registry (``replace=True`` to redefine a name); returns it."""
    if not isinstance(observable, Observable):
        raise InputError("register() takes an Observable")
    if observable.name in _REGISTRY and not replace:
        raise InputError(f"observable {observable.name!r} is already registered")
    _REGISTRY[observable.name] = observable
    return observable


def unregister(name):
    """Remove the observable ``name`` (a no-op when it is not registered)."""
    _REGISTRY.pop(name, None)


def names():
    """Registered observable names, in registration order."""
    return tuple(_REGISTRY)


def registered():
    """The registered observables, name -> :class:`Observable` (a copy)."""
    return dict(_REGISTRY)


def get(name):
    """The :class:`Observable` called ``name``; InputError naming the choices otherwise."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise InputError(f"unknown observable {name!r}; choose from {', '.join(_REGISTRY)}") from None


def check_names(observables, what="observables"):
    """Refuse an empty, repeated or unknown list of observable names (one-line InputError)."""
    observables = list(observables)
    if not observables:
        raise InputError(f"{what}: the list is empty (a run would compute nothing); "
                         f"choose from {', '.join(_REGISTRY)}")
    bad = [o for o in observables if o not in _REGISTRY]
    if bad:
        raise InputError(f"unknown observable(s) {', '.join(map(repr, bad))}; "
                         f"choose from {', '.join(_REGISTRY)}")
    if len(set(observables)) != len(observables):
        raise InputError(f"observables listed twice: {observables}")
    return tuple(observables)


def make_accumulators(observables, settings):
    """Accumulators of ``observables`` (names), keyed by name, built from ``settings``."""
    return {name: get(name).make(settings) for name in check_names(observables)}


# ----------------------------------------------------------------------------- built-ins
def _snapshot_file(res, settings):
    snap = res.snapshot
    if snap is None:
        return {}
    buf = io.BytesIO()
    np.savez_compressed(buf, positions=snap["positions"], box=np.asarray(snap["box"], float),
                        mobile=snap["mobile"], labels=snap["labels"], radii=snap["radii"],
                        strain=snap["strain"], rate=settings.rate)
    return {"snapshot.npz": buf.getvalue()}


def _register_builtins():
    from .correlation import VelocityCorrelation
    from .mobile import MobileClusters
    from .msd import TransverseMSD
    from .stress import FlowCurve
    register(Observable(
        "msd", TransverseMSD, interval="msd_interval", series="msd.csv",
        make=lambda s: TransverseMSD(rate=s.rate, discard_strain=s.discard_strain, window=s.msd_window),
        table=lambda res: res.msd,             # strain, lag_time, lag_frames, msd, n_origins
        scalars=("D_over_rate", "D_over_rate_err", "D_over_rate_ci95", "D_over_rate_n_eff",
                 "D_over_rate_n_blocks", "D_over_rate_window_lo", "D_over_rate_window_hi",
                 "D_over_rate_window_capped"),
        description="transverse mean squared displacement and D/rate"))
    register(Observable(
        "corr", VelocityCorrelation, interval="corr_interval", series="corr.csv",
        make=lambda s: VelocityCorrelation(rate=s.rate, discard_strain=s.discard_strain, seed=s.seed),
        table=lambda res: res.table,           # x, C, C_norm (= C(x)/C(0)), C_norm_err
        scalars=("xi", "xi_err", "xi_ci95", "xi_n_eff", "xi_n_blocks", "xi_at_half_box", "xi_significant"),
        description="velocity correlation C(x) and the rigid-cluster size xi"))
    register(Observable(
        "stress", FlowCurve, interval="stress_interval", series="stress.csv",
        make=lambda s: FlowCurve(rate=s.rate, discard_strain=s.discard_strain, stiffness=s.stiffness),
        table=lambda res: res.series,          # strain, time, pressure, shear_stress
        scalars=tuple(f"{name}{suffix}" for name in ("pressure", "shear_stress")
                      for suffix in ("", "_err", "_ci95", "_n_eff", "_n_blocks")),
        description="pressure and shear stress series and means"))
    register(Observable(
        "mobile", MobileClusters, interval="mobile_interval", series="mobile.csv",
        make=lambda s: MobileClusters(rate=s.rate, discard_strain=s.discard_strain,
                                      threshold=s.mobile_threshold),
        table=lambda res: res.sizes,           # cluster size histogram: size, count
        scalars=("mobile_fraction", "mobile_fraction_err", "mobile_fraction_ci95", "mobile_fraction_n_eff",
                 "mobile_fraction_n_blocks", "mean_cluster_size"),
        extra_files=_snapshot_file, extra_names=("snapshot.npz",),
        description="mobile-particle fraction, cluster sizes and the last snapshot"))


_register_builtins()
