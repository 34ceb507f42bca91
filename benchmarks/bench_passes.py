"""Cost of each pass of the compiled step, in nanoseconds per disk (one thread).

Scene: bench_step's (phi = 0.84, rate 1e-4, dt 0.1, 200 relaxation steps,
50 sheared steps).  On that state the passes of one step are timed in this
process, alternately, and the minimum over ``--reps`` repetitions is
reported: the pair forces (``pair_forces_serial``: what the one-thread
loop runs, harmonic and Hertzian; ``pair_forces_blocked``: the pass in a
prange body, vectorised by LLVM; the threaded loop's vectorised pass and
serial scatter), the move with the Verlet test (serial: one thread; prange:
threads), the pair-list search and the Gershgorin bound of a rebuild.

With ``--baseline FILE`` (the ``shearjam/simulate/_kernels.py`` of another
checkout) its one-thread pair pass, move, pair search and Gershgorin bound
are timed in the same alternation, on the same state, and its forces are
compared with this checkout's bit for bit.  Kernel files of two layouts are
understood: ``pair_forces_serial``/``move_serial`` (since the vectorised
passes) and the older ``pair_forces``/``_update_rows``.

    python benchmarks/bench_passes.py --n 8192 --reps 300 --baseline /tmp/kbase/shearjam/simulate/_kernels.py

Prints a line per pass and a JSON object as the last line.
"""

import argparse
import importlib.util
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]

from bench_step import _sheared_copies, compile_kernels  # noqa: E402
from shearjam.simulate import _kernels as K  # noqa: E402


def _load_baseline(path, tmp):
    """The module at ``path``, loaded from a copy in ``tmp`` (its numba cache goes there)."""
    copy = Path(tmp) / "_kernels_baseline.py"
    shutil.copy(path, copy)
    spec = importlib.util.spec_from_file_location("_kernels_baseline", copy)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    new_layout = ("pair_forces_serial", "move_serial", "build_pairs_cells", "gershgorin")
    old_layout = ("pair_forces", "_update_rows", "build_pairs_cells")
    if not (all(hasattr(module, n) for n in new_layout)
            or all(hasattr(module, n) for n in old_layout)):
        raise SystemExit(f"bench_passes: error: {path} is not a shearjam kernel file "
                         f"(needs {', '.join(new_layout)} or {', '.join(old_layout)})")
    return module


def measure_passes(n, reps, baseline=None):
    """ns per disk of each pass (dict), on bench_step's scene of n disks."""
    compile_kernels()
    dyn, = _sheared_copies(n, 0.84, 1e-4, 0.1, 0, 200, 50, 1)
    dyn.run(1)
    st = dyn._state
    m = int(st.istate[K.NPAIRS])
    Lx, Ly = float(dyn.atoms.cell[0, 0]), float(dyn.atoms.cell[1, 1])
    xy = float(st.fstate[K.XY])
    pos = st.pos.copy()
    pi, pj, pox, pnb, psr = (a.copy() for a in st.pairs)
    fxs, fys = (np.empty(len(pi)) for _ in range(2))
    vir = np.zeros((1, 3))
    forces = np.zeros((n, 2))
    moved = [pos.copy(), np.zeros((n, 2)), st.nad.copy(), st.ref.copy()]
    counts = np.zeros((1, 3), np.int64)
    flat = pos.reshape(-1)
    K.set_threads(1)

    def vectorised():
        K.pair_factors(flat, pi, pj, pox, pnb, psr, m, Ly, xy, 1.0, 2.0, fxs, fys, vir, False)

    def scatter():
        K.scatter_pair_forces(forces.reshape(-1), pi, pj, fxs, fys, m)

    def blocked():
        forces[:] = 0.0
        K.pair_forces_blocked(flat, forces.reshape(-1), pi, pj, pox, pnb, psr, m, Ly, xy, 1.0,
                              2.0, fxs[:K.PAIR_BLOCK], fys[:K.PAIR_BLOCK], vir, False)

    def serial():
        forces[:] = 0.0
        K.pair_forces_serial(flat, forces.reshape(-1), pi, pj, pox, pnb, psr, m, Ly, xy, 1.0,
                             2.0, vir, False)

    def move_serial():
        K.move_serial(*(a.reshape(-1) for a in moved), 0.1, 1e-5, 1.0, 0.01, counts)

    def zero():
        forces[:] = 0.0

    def move():
        K.move(*(a.reshape(-1) for a in moved), 0.1, 1e-5, 1.0, 0.01, counts)

    rmax = float(st.radii.max())
    ncx, ncy = K.cell_grid(Lx, Ly, xy, 2.0 * rmax + dyn.skin)
    cell_start = np.empty(ncx * ncy + 1, np.int64)
    K.cell_sort(pos, Lx, Ly, xy, ncx, ncy, np.arange(n), np.empty(n, np.int64), cell_start)
    search = [np.empty(len(pi) + 16, np.uint32), np.empty(len(pi) + 16, np.uint32)] + \
        [np.empty(len(pi) + 16) for _ in range(3)]

    def list_search():
        K.build_pairs_cells(pos, st.radii, cell_start, ncx, ncy, Lx, Ly, xy, dyn.skin, *search)

    def serial_hertzian():
        forces[:] = 0.0
        K.pair_forces_serial(flat, forces.reshape(-1), pi, pj, pox, pnb, psr, m, Ly, xy, 1.0,
                             2.5, vir, False)

    rowsum = np.empty(n)

    def gershgorin():
        K.gershgorin(pos, pi, pj, pox, pnb, psr, m, Ly, xy, 1.0, 2.0, rowsum)

    passes = {"pair_forces_serial": serial, "pair_forces_serial_hertzian": serial_hertzian,
              "gershgorin": gershgorin, "pair_forces_blocked": blocked,
              "pair_factors_vectorised": vectorised, "scatter": scatter, "zero_forces": zero,
              "move_serial": move_serial, "move": move, "list_search": list_search}
    if baseline is not None:
        old_forces = np.zeros((n, 2))
        old_moved = [a.copy() for a in moved]
        old_search = [a.copy() for a in search]
        if hasattr(baseline, "pair_forces_serial"):
            def baseline_pair_forces():
                old_forces[:] = 0.0
                baseline.pair_forces_serial(flat, old_forces.reshape(-1), pi, pj, pox, pnb, psr, m,
                                            Ly, xy, 1.0, 2.0, vir, False)

            def baseline_pair_forces_hertzian():
                old_forces[:] = 0.0
                baseline.pair_forces_serial(flat, old_forces.reshape(-1), pi, pj, pox, pnb, psr, m,
                                            Ly, xy, 1.0, 2.5, vir, False)

            def baseline_move():
                baseline.move_serial(*(a.reshape(-1) for a in old_moved), 0.1, 1e-5, 1.0, 0.01,
                                     counts)

            def baseline_gershgorin():
                baseline.gershgorin(pos, pi, pj, pox, pnb, psr, m, Ly, xy, 1.0, 2.0, rowsum)

            passes.update(baseline_pair_forces_hertzian=baseline_pair_forces_hertzian,
                          baseline_gershgorin=baseline_gershgorin)
        else:
            pi32, pj32 = pi.astype(np.int32), pj.astype(np.int32)
            old_search = [a.astype(np.int32) for a in search[:2]] + old_search[2:]

            def baseline_pair_forces():
                old_forces[:] = 0.0
                baseline.pair_forces(pos, old_forces, pi32, pj32, pox, pnb, psr, m, Ly, xy, 1.0,
                                     2.0)

            def baseline_move():
                baseline._update_rows(0, n, *old_moved, 0.1, 1e-5, 1.0, 0.0, -1)

        def baseline_list_search():
            baseline.build_pairs_cells(pos, st.radii, cell_start, ncx, ncy, Lx, Ly, xy, dyn.skin,
                                       *old_search)

        passes.update(baseline_pair_forces=baseline_pair_forces, baseline_move=baseline_move,
                      baseline_list_search=baseline_list_search)
        baseline_pair_forces()
        serial()
        if not np.array_equal(old_forces, forces):
            raise SystemExit("bench_passes: the baseline's forces differ from this checkout's")
    for f in passes.values():
        f()
    best = dict.fromkeys(passes, float("inf"))
    for _ in range(reps):
        for name, f in passes.items():
            t0 = time.perf_counter()
            f()
            best[name] = min(best[name], time.perf_counter() - t0)
    result = {name: t / n * 1e9 for name, t in best.items()}
    result.update(n=n, pairs_per_disk=m / n, reps=reps, load_avg_1min=os.getloadavg()[0])
    return result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=8192, help="number of disks")
    parser.add_argument("--reps", type=int, default=300, help="alternating repetitions (min kept)")
    parser.add_argument("--baseline", default=None, help="an older _kernels.py to time alongside")
    args = parser.parse_args(argv)
    if args.n < 64 or args.reps < 1:
        print("bench_passes: error: need n >= 64 and reps >= 1", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="bench_passes_") as tmp:
        baseline = _load_baseline(args.baseline, tmp) if args.baseline else None
        r = measure_passes(args.n, args.reps, baseline)
    print(f"N = {r['n']}, {r['pairs_per_disk']:.2f} pairs per disk, min of {r['reps']} "
          f"(load average {r['load_avg_1min']:.1f})")
    for name, value in r.items():
        if name not in ("n", "pairs_per_disk", "reps", "load_avg_1min"):
            print(f"  {name:26s} {value:7.2f} ns per disk")
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
