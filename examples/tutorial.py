"""
Tutorial: shear a packing, analyse it, fit a collapse
=====================================================

This page is the path a new user follows end to end, with the figures each step
makes:

1. build a random bidisperse packing of soft disks and relax it;
2. shear it and measure, on the fly, the transverse mean-square displacement
   (the diffusion coefficient D/rate), the velocity correlation (the length xi)
   and the flow curve (pressure p and shear stress sigma);
3. fit a scaling collapse (phi_J and the critical exponents) from a table of
   such measurements over many packing fractions and shear rates.

Units throughout: lengths in the mean diameter d0, times in t0 = eta/k,
stresses in k.  Run it yourself from a clone of the repository::

    python examples/tutorial.py            # N = 512 (about ten seconds)
    python examples/tutorial.py --quick    # N = 128 (a few seconds)

The collapse of step 3 needs a grid of many scenes (the committed reference data set
took hours); the tutorial fits that table, ``data/reference/results.csv``, which has
the same columns as the table your own sweep writes (see :doc:`/sweeps`).
"""

# %%
# Options
# -------
# ``--quick`` runs a smaller system (what the tests and the quick
# documentation build use); ``--out`` is where figures are saved.

import argparse
import os
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd

import shearjam
from shearjam.analysis import FlowCurve, TransverseMSD, VelocityCorrelation
from shearjam.collapse import fit_collapse

parser = argparse.ArgumentParser(description="the shearjam tutorial")
parser.add_argument("--quick", action="store_true", help="N = 128 instead of 512")
parser.add_argument("--out", default=".", help="folder for the figures")
parser.add_argument("--table", default=None,
                    help="table of (phi, rate, observables) to fit; default: the reference data")
args = parser.parse_args()
if args.table is None:
    args.table = Path(__file__).resolve().parent.parent / "data" / "reference" / "results.csv"
os.makedirs(args.out, exist_ok=True)
n = 128 if args.quick else 512
production_strain = 8.0

# %%
# 1. A packing
# ------------
# ``shearjam.random_packing`` (:func:`shearjam.simulate.random_packing`) gives an
# ``ase.Atoms`` of ``n`` disks at packing fraction ``phi``, half of them 1.4 times
# the diameter of the other half (mean diameter d0 = 1).
# Positions are random, so disks overlap: a run at rate 0 of the overdamped
# driver relaxes the overlaps.  :class:`shearjam.simulate.SoftDisks` is the ASE
# calculator of the harmonic contact force (``alpha = 2``, stiffness ``k``).

phi = 0.86
atoms = shearjam.random_packing(n, phi, seed=1)
atoms.calc = shearjam.SoftDisks(k=1.0)
shearjam.OverdampedShear(atoms, 0.0).run(500)
print(f"{len(atoms)} disks in a {atoms.cell[0, 0]:.2f} d0 square box at phi = {phi}")

# %%
# 2. Shear it and analyse it on the fly
# -------------------------------------
# :class:`shearjam.simulate.OverdampedShear` integrates the overdamped equations
# under Lees-Edwards simple shear at ``rate`` (1/t0).  The observables of
# :mod:`shearjam.analysis` are attached with
# :meth:`~shearjam.simulate.OverdampedShear.observe`, which feeds them a frame
# every ``interval`` steps without storing a trajectory.  Each discards the
# first strain of 1 it sees (the transient towards the steady state,
# ``discard_strain=``) and measures over the rest.  The same classes read stored
# trajectories too (a LAMMPS dump, extxyz, ASE ``.traj``): see :doc:`/analysis`.

rate = 1e-2
dyn = shearjam.OverdampedShear(atoms, rate, dt=0.1)
msd = dyn.observe(TransverseMSD(rate=rate), interval=10)
corr = dyn.observe(VelocityCorrelation(), interval=100)
flow = dyn.observe(FlowCurve(), interval=10)
dyn.run_strain(1.0 + production_strain)

msd, corr, flow = msd.result(), corr.result(), flow.result()
print("MSD:        ", msd.scalars())     # D/rate and its error, d0^2
print("correlation:", corr.scalars())    # xi and its error, d0
print("flow curve: ", flow.scalars())    # p, sigma and their errors, k

# %%
# Each result has a ``.plot()``: the transverse MSD against strain (diffusive
# at large strain, where D/rate is read off), the velocity correlation C(x)
# (its minimum is at x = xi) and the stress time series.

fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
msd.plot(ax=axes[0])
corr.plot(ax=axes[1])
flow.plot(ax=axes[2])
fig.tight_layout()
fig.savefig(os.path.join(args.out, "tutorial_observables.png"), dpi=100)

# %%
# 3. A table, and its scaling collapse
# ------------------------------------
# One scene gives one row: ``phi``, ``rate`` and the observables with their
# one-sigma errors.  A sweep over phi x rate (:func:`shearjam.sweep.run_sweep`,
# or ``shearjam sweep`` from the shell) writes such rows to ``results.csv``.
# Here is our row next to the reference data set's row at the same phi and
# rate (N = 1024 there, another packing and a longer run: expect close values,
# within a few errors, not equal ones):

table = pd.read_csv(args.table)
ours = pd.DataFrame([{"phi": phi, "rate": rate, "n": n, **msd.scalars(), **corr.scalars(),
                      **flow.scalars()}])
columns = ["phi", "rate", "n", "D_over_rate", "xi", "pressure", "pressure_err"]
same = table[(table.phi.round(4) == phi) & (table.rate == rate)]
print(pd.concat([ours[columns], same[columns]], keys=["this run", "reference"])
      .to_string(float_format="{:.4g}".format))

# %%
# :func:`shearjam.collapse.fit_collapse` fits the two-branch scaling form of
# the pressure, :math:`p\,|\phi-\phi_J|^{-\kappa} = F_\pm(\dot\gamma\,|\phi-\phi_J|^{-\mu})`,
# over the whole table:
# phi_J, kappa and mu with errors (see :doc:`/collapse` for the form, the
# objective and how the errors are calibrated).  The figure is the collapse: all
# points on two master curves (dashed), above phi_J (filled circles) and below it
# (open squares), coloured by phi.

fit_p = fit_collapse(table, "pressure", value_col="pressure", error_col="pressure_err", seed=0)
print(fit_p.report())
fit_p.plot()
plt.gcf().savefig(os.path.join(args.out, "tutorial_pressure_collapse.png"), dpi=100)

# %%
# The diffusion coefficient collapses with its own exponents nu and lambda:
# :math:`(D/\dot\gamma)\,|\phi-\phi_J|^{\nu} = G_\pm(\dot\gamma\,|\phi-\phi_J|^{-\lambda})`.
# With phi_J held at the value from the pressure (the D/rate data alone do not pin phi_J at this system size, see
# :doc:`/reference-data`) and the highest rate left out, as the paper does:

fit_d = fit_collapse(table, "diffusion", value_col="D_over_rate", error_col="D_over_rate_err",
                     fix={"phi_J": fit_p.values["phi_J"]}, rate_max=0.05, seed=0)
print(fit_d.report())
fit_d.plot()
plt.gcf().savefig(os.path.join(args.out, "tutorial_diffusion_collapse.png"), dpi=100)

# %%
# Next steps
# ----------
# - Your own table: any CSV with ``phi``, ``rate``, a value and its error
#   column fits the same way, or from the shell with
#   ``shearjam collapse table.csv --observable pressure`` (:doc:`/collapse`).
# - Your own trajectories: :doc:`/lammps-analysis`.
# - A sweep of your own, on local processes or a Dask cluster: :doc:`/sweeps`.
