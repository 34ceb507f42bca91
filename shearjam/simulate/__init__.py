"""Simulator: bidisperse soft-disk packings, their calculator and the shear driver.

- :func:`random_packing` -- a random bidisperse packing as ``ase.Atoms``;
- :class:`SoftDisks` -- ASE calculator of power-law contact forces, with
  pressure and shear stress accessors in the paper's sign convention;
- :class:`OverdampedShear` -- ASE ``MolecularDynamics`` driver of overdamped
  athermal dynamics under Lees-Edwards simple shear, with a compiled fast path;
- :func:`check_time_step` -- the driver's explicit-Euler stability test of a
  time step for a configuration, without running it.

See ``docs/simulate.md`` for the model, units and conventions.
"""

from .calculator import SoftDisks
from .driver import OverdampedShear, check_time_step
from .packing import bidisperse_radii, random_packing

__all__ = ["random_packing", "bidisperse_radii", "SoftDisks", "OverdampedShear", "check_time_step"]
