"""
Shear a random packing of soft disks and follow its stress on the fly.
======================================================================

Builds a bidisperse packing at phi = 0.86, relaxes it at rate 0, shears it at
rate 1e-3 with an on-the-fly accumulator (the same protocol the analysis
observables use), and writes ``stress_strain.csv`` and ``stress_strain.png``
into the current folder (or ``--out DIR``).  Run it::

    python examples/shear_a_packing.py            # N = 2048, strain 2
    python examples/shear_a_packing.py --quick    # N = 256, strain 0.2 (seconds)
"""

import argparse
import os
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from shearjam import OverdampedShear, SoftDisks, random_packing  # noqa: E402


class StressLog:
    """Accumulator: pressure and shear stress of every frame it is fed."""

    requires = frozenset({"pressure", "shear_stress"})

    def __init__(self):
        self.rows = []

    def update(self, frame):
        self.rows.append({"strain": frame.strain, "time": frame.time,
                          "pressure": frame.pressure, "shear_stress": frame.shear_stress})

    def to_frame(self):
        return pd.DataFrame(self.rows)


def main():
    parser = argparse.ArgumentParser(description=(__doc__ or "").strip().partition("\n")[0])
    parser.add_argument("--quick", action="store_true", help="tiny system, short run")
    parser.add_argument("--rate", type=float, default=1e-3, help="shear rate, 1/t0")
    parser.add_argument("--out", default=".", help="folder for the CSV and the figure")
    args = parser.parse_args()
    n, strain = (256, 0.2) if args.quick else (2048, 2.0)

    atoms = random_packing(n, 0.86, seed=1)
    atoms.calc = SoftDisks(k=1.0, alpha=2.0)
    OverdampedShear(atoms, 0.0).run(500)                 # remove the random overlaps

    dyn = OverdampedShear(atoms, args.rate, dt=0.1)
    log = dyn.observe(StressLog(), interval=20)
    t0 = time.perf_counter()
    dyn.run_strain(strain)
    wall = time.perf_counter() - t0

    table = log.to_frame()
    os.makedirs(args.out, exist_ok=True)
    csv = os.path.join(args.out, "stress_strain.csv")
    table.to_csv(csv + ".tmp", index=False)
    os.replace(csv + ".tmp", csv)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(table.strain, table.shear_stress, label=r"shear stress $\sigma$")
    ax.plot(table.strain, table.pressure, label="pressure $p$")
    ax.set_xlabel(r"strain $\gamma$")
    ax.set_ylabel("stress ($k$)")
    ax.set_title(f"N = {n}, phi = 0.86, rate = {args.rate:g}")
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "stress_strain.png"), dpi=120)

    late = table[table.strain > strain / 2]
    print(f"{dyn.nsteps} steps in {wall:.2f} s ({wall / (n * dyn.nsteps) * 1e9:.1f} ns per "
          f"particle-step, {dyn.n_rebuilds} list builds)")
    print(f"mean over the second half: p = {late.pressure.mean():.4g} k, "
          f"sigma = {late.shear_stress.mean():.4g} k")
    print(f"wrote stress_strain.csv and stress_strain.png in {args.out}")


if __name__ == "__main__":
    main()
