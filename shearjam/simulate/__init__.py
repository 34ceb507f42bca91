"""Simulator: bidisperse soft-disk packings, their calculator and the shear driver.

- :func:`random_packing` -- a random bidisperse packing as ``ase.Atoms``;
- :class:`SoftDisks` -- ASE calculator of power-law contact forces, with
  pressure and shear stress accessors in the paper's sign convention;
- :func:`relax` -- zero-rate relaxation of a packing (overdamped or FIRE),
  warning when it stops at its step cap;
- :class:`OverdampedShear` -- ASE ``MolecularDynamics`` driver of overdamped
  athermal dynamics under Lees-Edwards simple shear, with a compiled fast path;
- :func:`check_time_step` -- the driver's explicit-Euler stability test of a
  time step for a configuration, without running it; :func:`auto_time_step`
  -- the step ``dt="auto"`` picks (both in ``shearjam.simulate.stability``, the driver's
  stability and accuracy policy).

See ``docs/simulate.md`` for the model, units and conventions.
"""

from .calculator import SoftDisks
from .driver import OverdampedShear
from .packing import bidisperse_radii, random_packing
from .relax import RelaxResult, relax
from .stability import auto_time_step, check_time_step

__all__ = ["random_packing", "bidisperse_radii", "SoftDisks", "OverdampedShear", "check_time_step",
           "auto_time_step", "relax", "RelaxResult"]
