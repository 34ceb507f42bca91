"""shearjam: soft athermal disks under shear near the jamming transition.

Three parts, imports flowing one way:

- :mod:`shearjam.simulate` -- bidisperse packings as ``ase.Atoms``, the
  :class:`SoftDisks` calculator and the :class:`OverdampedShear` driver;
- :mod:`shearjam.analysis` -- observables of sheared trajectories (ours or
  anyone's): transverse MSD and D, velocity correlation and xi, flow curves,
  mobile clusters;
- :mod:`shearjam.collapse` -- two-branch scaling-collapse fits of phi_J and the
  critical exponents (imports nothing else of shearjam);

plus :mod:`shearjam.sweep` (scenes, sweeps, the demo).

Names are imported lazily so that ``import shearjam.collapse`` does not pull
in the simulator (or numba).
"""

import importlib

from ._version import __version__

_EXPORTS = {
    "random_packing": "shearjam.simulate",
    "SoftDisks": "shearjam.simulate",
    "OverdampedShear": "shearjam.simulate",
    "check_time_step": "shearjam.simulate",
    "fit_collapse": "shearjam.collapse",
    "CollapseResult": "shearjam.collapse",
    "read_trajectory": "shearjam.analysis",
    "Scene": "shearjam.sweep",
    "run_scene": "shearjam.sweep",
    "run_sweep": "shearjam.sweep",
    "Frame": "shearjam.frame",
    "get_radii": "shearjam.system",
    "ShearjamError": "shearjam.errors",
    "InputError": "shearjam.errors",
    "TrajectoryError": "shearjam.errors",
    "NumericalInstabilityError": "shearjam.errors",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'shearjam' has no attribute {name!r}")


def __dir__():
    return __all__
