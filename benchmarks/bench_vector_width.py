"""The sqrt/divide part of the pair force 4-wide (ymm) against 8-wide (zmm), ns per pair.

The one-thread pair pass computes the forces of four pairs at once as LLVM
vector IR (``_kernels._lane_forces(4, ...)``).  On a CPU with AVX-512 an
8-wide version (``_lane_forces(8, ...)``) compiles to 512-bit
``vsqrtpd``/``vdivpd`` on zmm registers; this script times both on the same
separations (``--pairs`` random pairs, cache-resident, minimum of ``--reps``
alternating repetitions), checks that they give the same bits and reports
which registers the 8-wide loop used.

    python benchmarks/bench_vector_width.py --pairs 4096 --reps 2000

Prints the two figures and a JSON object as the last line.
"""

import argparse
import json
import os
import re
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from shearjam.simulate import _kernels as K  # noqa: E402

_forces8 = K._lane_forces(8, False)
_forces4 = K._harmonic_forces4


@njit(cache=False)
def _run4(dx, dy, sr, out):
    for p in range(0, dx.shape[0], 4):
        f = _forces4(1.0, (sr[p], sr[p + 1], sr[p + 2], sr[p + 3]),
                     (dx[p], dx[p + 1], dx[p + 2], dx[p + 3]),
                     (dy[p], dy[p + 1], dy[p + 2], dy[p + 3]))
        for q in range(4):
            out[2 * (p + q)] = f[q]
            out[2 * (p + q) + 1] = f[4 + q]


@njit(cache=False)
def _run8(dx, dy, sr, out):
    for p in range(0, dx.shape[0], 8):
        f = _forces8(1.0, (sr[p], sr[p + 1], sr[p + 2], sr[p + 3], sr[p + 4], sr[p + 5],
                           sr[p + 6], sr[p + 7]),
                     (dx[p], dx[p + 1], dx[p + 2], dx[p + 3], dx[p + 4], dx[p + 5], dx[p + 6],
                      dx[p + 7]),
                     (dy[p], dy[p + 1], dy[p + 2], dy[p + 3], dy[p + 4], dy[p + 5], dy[p + 6],
                      dy[p + 7]))
        for q in range(8):
            out[2 * (p + q)] = f[q]
            out[2 * (p + q) + 1] = f[8 + q]


def measure(pairs, reps):
    """ns per pair of both widths (dict)."""
    rng = np.random.default_rng(0)
    dx, dy = rng.normal(size=pairs), rng.normal(size=pairs)
    sr = np.full(pairs, 1.2)
    out4, out8 = np.zeros(2 * pairs), np.zeros(2 * pairs)
    _run4(dx, dy, sr, out4)
    _run8(dx, dy, sr, out8)
    if not np.array_equal(out4, out8):
        raise SystemExit("bench_vector_width: the two widths give different forces")
    best = {"ns_per_pair_4wide": np.inf, "ns_per_pair_8wide": np.inf}
    for _ in range(reps):
        for name, run, out in (("ns_per_pair_4wide", _run4, out4),
                               ("ns_per_pair_8wide", _run8, out8)):
            t0 = time.perf_counter()
            run(dx, dy, sr, out)
            best[name] = min(best[name], time.perf_counter() - t0)
    asm = "\n".join(_run8.inspect_asm().values())
    result = {name: t / pairs * 1e9 for name, t in best.items()}
    result.update(pairs=pairs, reps=reps, load_avg_1min=os.getloadavg()[0],
                  zmm_sqrt_div_in_8wide=len(re.findall(r"v(sqrt|div)pd\s+%zmm", asm)),
                  ymm_sqrt_div_in_8wide=len(re.findall(r"v(sqrt|div)pd\s+%ymm", asm)))
    return result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=4096, help="pairs (a multiple of 8)")
    parser.add_argument("--reps", type=int, default=2000, help="alternating repetitions")
    args = parser.parse_args(argv)
    if args.pairs < 8 or args.pairs % 8 or args.reps < 1:
        print("bench_vector_width: error: need pairs a positive multiple of 8 and reps >= 1",
              file=sys.stderr)
        return 2
    r = measure(args.pairs, args.reps)
    print(f"{r['pairs']} pairs, min of {r['reps']} (load average {r['load_avg_1min']:.1f}): "
          f"4-wide {r['ns_per_pair_4wide']:.3f} ns per pair, 8-wide "
          f"{r['ns_per_pair_8wide']:.3f} (8-wide loop: {r['zmm_sqrt_div_in_8wide']} zmm, "
          f"{r['ymm_sqrt_div_in_8wide']} ymm sqrt/div instructions)")
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
