"""Mean pressure over successive strain windows of a long run: is there a slow drift?

One relaxed start (N = 1024, phi 0.84, seed 1, 2000 relaxation steps),
sheared at rate 0.1 to a strain of 400 three ways: dt 0.1 with tilt remaps,
dt 0.1 without them (``tilt_remap=False``), dt 0.05.  Prints, per run, the
mean p in 8 windows of strain 50 and the fraction of same-species contacts
(a demixing indicator), and, last, one JSON line.

Usage::

    python benchmarks/check_long_strain_drift.py     # a few minutes on one core
"""

import json

import numpy as np

from shearjam import OverdampedShear, SoftDisks, random_packing


def same_species_fraction(atoms):
    c = atoms.calc.get_contacts(atoms)
    z = atoms.numbers
    return float(np.mean(z[c[:, 0]] == z[c[:, 1]])) if len(c) else float("nan")


def main():
    start = random_packing(1024, 0.84, seed=1)
    start.calc = SoftDisks()
    OverdampedShear(start, 0.0, dt=0.1).run(2000)
    start.info["shear_strain"] = 0.0
    out = {}
    for label, kw, dt in (("remap dt 0.1", {}, 0.1), ("no remap dt 0.1", {"tilt_remap": False}, 0.1),
                          ("remap dt 0.05", {}, 0.05)):
        atoms = start.copy()
        atoms.calc = SoftDisks()
        dyn = OverdampedShear(atoms, 0.1, dt=dt, **kw)
        rows = []

        def sample():
            rows.append((dyn.frame(["pressure"]).pressure,
                         same_species_fraction(atoms) if len(rows) % 20 == 0 else np.nan))

        dyn.attach(sample, interval=int(round(0.05 / (0.1 * dt))))
        dyn.run_strain(400.0)
        a = np.array(rows)
        windows = np.array_split(a, 8)
        out[label] = {"p": [float(w[:, 0].mean()) for w in windows],
                      "same_species": [float(np.nanmean(w[:, 1])) for w in windows]}
        print(f"{label:>16}: p " + " ".join(f"{v:.5f}" for v in out[label]["p"]))
        print(f"{'':>16}  same-species contacts " + " ".join(f"{v:.3f}" for v in out[label]["same_species"]))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
