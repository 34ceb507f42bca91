"""SHA-1 of a sheared trajectory's end state, to compare two checkouts bit for bit.

Scene: random bidisperse packing of ``--n`` disks at phi = 0.84 (seed 0;
with ``--radii`` a radius per atom, 0.5-0.7 d0 at random), 200 relaxation
steps, then ``--steps`` steps at rate 1e-4, dt 0.1, on ``--threads`` (1;
the end state must not depend on them: compare the lines), harmonic
(``--alpha 2``) or Hertzian (2.5) contacts; with ``--split S`` the sheared
steps run as runs of S steps with a ``state_dict`` round trip between them.
Prints the SHA-1 of the positions, of the non-affine displacements and of
both with the number of list builds, then a JSON line.  Run it with
``PYTHONPATH=`` each tree and compare the lines:

    PYTHONPATH=$PWD python benchmarks/check_same_bits.py --n 300000 --steps 300 --alpha 2.5
    PYTHONPATH=/tmp/base python benchmarks/check_same_bits.py --n 300000 --steps 300 --alpha 2.5
"""

import argparse
import hashlib
import json
import sys

import numpy as np


def end_state(n, steps, alpha, radii=False, split=0, threads=1):
    from shearjam.simulate import OverdampedShear, SoftDisks, random_packing
    atoms = random_packing(n, 0.84, seed=0)
    if radii:
        atoms.set_array("radius", np.random.default_rng(1).uniform(0.5, 0.7, n))
    atoms.calc = SoftDisks(alpha=alpha)
    OverdampedShear(atoms, 0.0, dt=0.1).run(200)
    dyn = OverdampedShear(atoms, 1e-4, dt=0.1, threads=threads)
    left = steps
    used = 0                         # threads of the compiled loop (the most any run took)
    while left:
        dyn.run(min(split or left, left))
        left -= min(split or left, left)
        used = max(used, dyn._threads_used)
        if split:
            dyn = OverdampedShear.from_state_dict(dyn.state_dict(), threads=threads)
    builds = dyn.n_rebuilds          # kept by the state dict
    pos = np.ascontiguousarray(dyn.atoms.positions)
    nad = np.ascontiguousarray(dyn.nonaffine_displacement)
    both = hashlib.sha1(pos.tobytes() + nad.tobytes() + str(builds).encode()).hexdigest()
    return {"n": n, "steps": steps, "alpha": alpha, "radii": radii, "split": split,
            "threads": threads, "threads_used": int(used),
            "builds": builds, "positions_sha1": hashlib.sha1(pos.tobytes()).hexdigest(),
            "nonaffine_sha1": hashlib.sha1(nad.tobytes()).hexdigest(), "sha1": both}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=300_000)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--alpha", type=float, default=2.0)
    parser.add_argument("--radii", action="store_true", help="a random radius per atom")
    parser.add_argument("--split", type=int, default=0,
                        help="runs of this many steps with a state_dict round trip between")
    parser.add_argument("--threads", type=int, default=1, help="threads of the compiled loop")
    args = parser.parse_args(argv)
    if args.n < 2 or args.steps < 0 or args.split < 0 or args.threads < 1:
        print("check_same_bits: error: need n >= 2, steps >= 0, split >= 0, threads >= 1",
              file=sys.stderr)
        return 2
    r = end_state(args.n, args.steps, args.alpha, args.radii, args.split, args.threads)
    print(f"N = {r['n']}, {r['steps']} steps, alpha {r['alpha']}, {r['threads_used']} "
          f"thread(s), {r['builds']} builds: "
          f"positions {r['positions_sha1']}, non-affine {r['nonaffine_sha1']}, all {r['sha1']}")
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
