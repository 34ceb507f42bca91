"""
Analyse a LAMMPS dump of a sheared run: MSD and D/rate, C(x) and xi, the figures.
=================================================================================

Without a file argument, writes a synthetic dump first: particles doing random
walks of known diffusivity D on top of the affine shear flow, in a box whose
tilt grows and flips as in LAMMPS, with image flags and total velocities.  The
recovered D/rate is compared with the known value.

Usage::

    python examples/analyse_lammps_dump.py --quick          # synthetic, seconds
    python examples/analyse_lammps_dump.py dump.shear --rate 1e-3 --timestep 0.1
"""

import argparse
import os
import tempfile

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from shearjam.analysis import (TransverseMSD, VelocityCorrelation, accumulate,  # noqa: E402
                               write_lammps_dump)
from shearjam.analysis.synthetic import sheared_random_walks  # noqa: E402


def synthetic_dump(path, quick):
    rate, frame_time, diffusivity = 0.02, 2.5, 0.01
    n, frames = (64, 1200) if quick else (400, 4000)
    walks = sheared_random_walks(n, frames, box_length=12.0, rate=rate, frame_time=frame_time,
                                 diffusivity=diffusivity, seed=1)
    write_lammps_dump(path, walks)
    return rate, frame_time, diffusivity / rate


def main():
    parser = argparse.ArgumentParser(description=(__doc__ or "").strip().partition("\n")[0])
    parser.add_argument("file", nargs="?")
    parser.add_argument("--rate", type=float)
    parser.add_argument("--timestep", type=float)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default=".", help="folder for the figure")
    args = parser.parse_args()

    expected = None
    tmp = tempfile.TemporaryDirectory()
    if args.file is None:
        args.file = os.path.join(tmp.name, "synthetic.dump")
        args.rate, args.timestep, expected = synthetic_dump(args.file, args.quick)
        velocities = "nonaffine"      # the synthetic walkers dump non-affine velocities
    else:
        if args.rate is None or args.timestep is None:
            parser.error("give --rate and --timestep with a dump file")
        velocities = "total"

    # one streaming pass, several observables
    msd = TransverseMSD(rate=args.rate)
    corr = VelocityCorrelation(rate=args.rate)
    accumulate(args.file, msd, corr, timestep=args.timestep, rate=args.rate,
               velocities=velocities)
    msd, corr = msd.result(), corr.result()
    print(msd)
    print(corr)
    if expected is not None:
        z = (msd.D_over_rate - expected) / msd.D_over_rate_err
        print(f"known D/rate = {expected:.4g}: recovered within {abs(z):.1f} reported errors")
        if abs(z) > 4:
            raise SystemExit("the recovered D/rate is more than 4 errors off the known value")

    fig, ax = plt.subplots(1, 2, figsize=(8, 3.2))
    msd.plot(ax=ax[0])
    corr.plot(ax=ax[1])
    fig.tight_layout()
    figure = os.path.join(args.out, "lammps_dump_analysis.png")
    fig.savefig(figure, dpi=120)
    print(f"figure: {figure}")
    tmp.cleanup()


if __name__ == "__main__":
    main()
