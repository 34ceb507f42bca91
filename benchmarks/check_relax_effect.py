"""Does the relaxation tolerance change a scene's results?  Same scenes, two tolerances.

Runs each scene (``shearjam.sweep.run_scene``, all four observables) twice:
relaxed to max|F| < 1e-6 with the old cap of 20 000 steps (what every scene
did before: it hits the cap at max|F| ~ 5e-4) and to the new default
tolerance 1e-2, then prints the observables side by side with the
difference in units of the combined statistical error.

Usage::

    python benchmarks/check_relax_effect.py              # 3 seeds, N = 512, about a minute
    python benchmarks/check_relax_effect.py --seeds 1

Prints a table and, last, one JSON line.
"""

import argparse
import json
import math
import tempfile
import warnings

from shearjam.errors import ConvergenceWarning
from shearjam.sweep import Scene, run_scene

KEYS = ("pressure", "shear_stress", "D_over_rate", "xi")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=512)
    parser.add_argument("--phi", type=float, default=0.84)
    parser.add_argument("--rate", type=float, default=1e-2)
    parser.add_argument("--strain", type=float, default=30.0)
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args(argv)
    rows = []
    for seed in range(1, args.seeds + 1):
        out = {}
        for label, tol in (("old", 1e-6), ("new", 1e-2)):
            scene = Scene(n=args.n, phi=args.phi, rate=args.rate, seed=seed, production_strain=args.strain,
                          observables=("msd", "corr", "stress", "mobile"), relax_force_tol=tol,
                          relax_steps=20000)
            with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                res = run_scene(scene, tmp, progress=False)
            out[label] = res
        row = {"seed": seed}
        for key in ("relax_steps", "relax_max_force", "wall_s"):
            row[key] = {lab: out[lab]["provenance"][key] for lab in out}
        for key in KEYS:
            a, b = out["old"]["observables"], out["new"]["observables"]
            err = math.hypot(a.get(key + "_err", math.nan), b.get(key + "_err", math.nan))
            row[key] = {"old": a[key], "new": b[key], "err": err, "z": (b[key] - a[key]) / err}
        rows.append(row)
        print(f"seed {seed}: relaxation {row['relax_steps']['old']} steps (max|F| "
              f"{row['relax_max_force']['old']:.2g}) -> {row['relax_steps']['new']} steps "
              f"(max|F| {row['relax_max_force']['new']:.2g}); wall {row['wall_s']['old']:.2f} -> "
              f"{row['wall_s']['new']:.2f} s")
        for key in KEYS:
            r = row[key]
            print(f"    {key:>13}: {r['old']:.5g} -> {r['new']:.5g}  (diff {r['new'] - r['old']:+.3g}, "
                  f"combined error {r['err']:.2g}, {r['z']:+.2f} sigma)")
    print(json.dumps({"n": args.n, "phi": args.phi, "rate": args.rate, "strain": args.strain, "rows": rows}))


if __name__ == "__main__":
    main()
