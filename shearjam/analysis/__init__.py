"""Observables of sheared trajectories, ours or anyone's.

One door for the input (:func:`read_trajectory`: our driver's frames, ase.Atoms,
LAMMPS dumps, HOOMD-blue GSD, MDAnalysis Universes, extxyz, ASE .traj, numpy
arrays; unwrapped once, across sheared
boundaries), and opt-in accumulators that run on the fly inside the driver or
over a stored trajectory with the same classes:

- :class:`TransverseMSD` / :func:`transverse_msd` -- Delta^2 versus strain, D/rate;
- :class:`VelocityCorrelation` / :func:`velocity_correlation` -- C(x), xi;
- :class:`FlowCurve` / :func:`flow_curve` -- pressure and shear stress;
- :class:`MobileClusters` / :func:`mobile_clusters` -- mobile particles, clusters, snapshot;
- :func:`fit_diffusion_vs_xi` -- D/rate against xi over scenes, errors in both variables.

:mod:`shearjam.analysis.observables` is the registry of these observables
(name, accumulator, frame fields, sampling interval, series file, scalars)
that scenes, ``shearjam analyze``, the figures and the LAMMPS export read;
:class:`Accumulator` is the base class of the accumulators.

Units: lengths d0, times t0 = eta/k, stresses k (2D, force per length).
Of :mod:`shearjam.simulate` it imports only the compiled kernels of two estimators
(``_vectorised``: one file with the step loop, which uses one of them; see there).
"""

from .blocks import BlockSums, batch_means_error, blocking_error
from .contacts import find_contacts, nearest_image, virial_stress
from .correlation import VelocityCorrelation, VelocityCorrelationResult, velocity_correlation
from .lammps import iter_lammps_dump, write_lammps_dump
from .mobile import MobileClusters, MobileClustersResult, mobile_clusters
from .msd import TransverseMSD, TransverseMSDResult, transverse_msd
from .relations import fit_diffusion_vs_xi
from .stress import FlowCurve, FlowCurveResult, flow_curve
from .trajectory import Trajectory, Unwrapper, accumulate, frame_from_atoms, read_trajectory
from . import observables
from .base import Accumulator
from .observables import Observable, Settings

__all__ = [
    "read_trajectory", "accumulate", "Trajectory", "Unwrapper", "frame_from_atoms",
    "iter_lammps_dump", "write_lammps_dump",
    "TransverseMSD", "TransverseMSDResult", "transverse_msd",
    "VelocityCorrelation", "VelocityCorrelationResult", "velocity_correlation",
    "FlowCurve", "FlowCurveResult", "flow_curve",
    "MobileClusters", "MobileClustersResult", "mobile_clusters",
    "find_contacts", "nearest_image", "virial_stress",
    "BlockSums", "batch_means_error", "blocking_error",
    "observables", "Observable", "Settings", "Accumulator",
    "fit_diffusion_vs_xi",
]
