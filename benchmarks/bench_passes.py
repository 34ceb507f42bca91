"""Cost of each pass of the compiled step, in nanoseconds per disk (one thread).

Scene: bench_step's (phi = 0.84, rate 1e-4, dt 0.1, 200 relaxation steps,
50 sheared steps).  On that state the passes of one step are timed in this
process, alternately, and the minimum over ``--reps`` repetitions is
reported: the pair forces (``pair_forces_serial``: what the one-thread
loop runs, harmonic and Hertzian; ``pair_forces_threads``: the threaded
loop's pass, even bands then odd bands, on ``--threads`` threads, checked
bit for bit against the serial one), the move with the Verlet test (serial:
one thread; prange: threads), a whole step without samples both ways
(``step_two_passes``: the pass, then the move; ``step_one_sweep``: the
one-sweep step of the loop from 32768 disks, and on ``--threads`` threads
``step_one_sweep_threads``: every threaded step), the pair-list search and the
Gershgorin bound of a rebuild, and a whole list build (``rebuild``: wrap,
cell sort, permutations and search; CPU only, on a fresh copy each time).  Wall and thread CPU time are both
reported (minimum of each).

With ``--baseline FILE`` (the ``shearjam/simulate/_kernels.py`` of another
checkout) its one-thread pair pass, move, pair search and Gershgorin bound
are timed in the same alternation, on the same state, and its forces are
compared with this checkout's bit for bit (it gets the same list in its
float64 records).  Kernel files of three layouts are
understood: this checkout's pair records (image codes, ``image_shifts``;
then the baseline's one-sweep step, Gershgorin bound and whole list build are
timed too, and its forces and bound must equal these bit for bit), ``pair_forces_serial``/
``move_serial`` with float64 image records (since the vectorised passes)
and the older ``pair_forces``/``_update_rows``.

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


def _rebuild_cpu(kernels, st, Lx, Ly, xy, skin):
    """Thread CPU seconds of one whole list build (wrap, cell sort, permutations, search) by
    ``kernels`` on a fresh copy of the driver state ``st``."""
    state = [a.copy() for a in (st.pos, st.base, st.du, st.radii, st.perm)]
    if "pos_out" in kernels.rebuild.py_func.__code__.co_varnames:
        # the state written in its new order into second buffers
        scratch = [a.copy() for a in (st.pos, st.base, st.radii, st.perm)]  # touched pages
    else:
        scratch = [st.pos.copy()]        # the in-place permutation's scratch (touched)
    args = state + scratch + [st.iscr.copy(), st.cell_start.copy()]
    args += [Lx, Ly, xy, skin] + [a.copy() for a in st.pairs] + [st.band_pairs.copy(),
                                                                  st.rows.copy()]
    t0 = time.thread_time()
    kernels.rebuild(*args)
    return time.thread_time() - t0


def same_layout_baseline(baseline, passes, env):
    """Add the passes of a baseline with this checkout's pair records (image codes) to
    ``passes``; ``env``: measure_passes' locals.  Its pair forces must be these bit for bit."""
    e = env
    n = e["n"]
    flat = e["flat"]
    args = e["kernel_args"]
    old_forces = np.zeros((n, 2))
    old_moved = [a.copy() for a in e["moved"]]
    old_fused = [a.copy() for a in e["moved"]]
    counts1 = np.zeros((1, 3), np.int64)

    def baseline_pair_forces():
        old_forces[:] = 0.0
        baseline.pair_forces_serial(flat, old_forces.reshape(-1), *args, 2.0, e["vir"], False)

    def baseline_move():
        baseline.move_serial(*(a.reshape(-1) for a in old_moved), 0.1, 1e-5, 1.0, 0.01, counts1)

    search = [a.copy() for a in e["search"]]

    def baseline_list_search():
        baseline.build_pairs_cells(e["pos"], e["radii"], e["cell_start"], e["ncx"], e["ncy"],
                                   e["Lx"], e["Ly"], e["xy"], e["dyn"].skin, *search)

    fused_args = (e["pi"], e["pj"], e["pcode"], e["psr"], e["rows"], e["nrows"], e["nbands"],
                  e["shift"], 1.0, 2.0, 0.1, 1e-5, 1.0, 0.01, counts1)

    def baseline_step_one_sweep():
        baseline.fused_step(*(a.reshape(-1) for a in old_fused[:3]), *fused_args)

    rowsum = np.empty(n)
    bound_args = (e["pos"], e["pi"], e["pj"], e["pcode"], e["psr"], e["m"], e["shift"], 1.0, 2.0)

    def baseline_gershgorin():
        baseline.gershgorin(*bound_args, rowsum)

    passes.update(baseline_pair_forces=baseline_pair_forces, baseline_move=baseline_move,
                  baseline_list_search=baseline_list_search,
                  baseline_step_one_sweep=baseline_step_one_sweep,
                  baseline_gershgorin=baseline_gershgorin)
    if baseline.gershgorin(*bound_args, rowsum) != K.gershgorin(*bound_args, np.empty(n)):
        raise SystemExit("bench_passes: the baseline's Gershgorin bound differs from this checkout's")
    baseline_pair_forces()
    e["serial"]()
    if not np.array_equal(old_forces, e["forces"]):
        raise SystemExit("bench_passes: the baseline's forces differ from this checkout's")


def measure_passes(n, reps, baseline=None, threads=2):
    """ns per disk of each pass (dict), on bench_step's scene of n disks."""
    compile_kernels()
    dyn, = _sheared_copies(n, 0.84, 1e-4, 0.1, 0, 200, 50, 1)
    dyn.run(1)
    st = dyn._state
    m = int(st.istate[K.NPAIRS])
    nbands = int(st.istate[K.NBANDS])
    Lx, Ly = float(dyn.atoms.cell[0, 0]), float(dyn.atoms.cell[1, 1])
    xy = float(st.fstate[K.XY])
    pos = st.pos.copy()
    radii = st.radii.copy()
    pi, pj, pcode, psr = (a[:m].copy() for a in st.pairs)
    bands = st.band_pairs.copy()
    plist = st.pair_list(Lx, Ly)
    shift = plist.shifts()
    vir = np.zeros((K.MAX_BANDS, 3))
    forces = np.zeros((n, 2))
    moved = [pos.copy(), np.zeros((n, 2)), st.du.copy()]
    counts1 = np.zeros((1, 3), np.int64)
    counts = np.zeros((threads, 3), np.int64)
    splits = np.zeros((2, threads + 1), np.int64)
    flat = pos.reshape(-1)
    kernel_args = (pi, pj, pcode, psr, bands, nbands, shift, 1.0)

    def serial():
        forces[:] = 0.0
        K.pair_forces_serial(flat, forces.reshape(-1), *kernel_args, 2.0, vir, False)

    def serial_hertzian():
        forces[:] = 0.0
        K.pair_forces_serial(flat, forces.reshape(-1), *kernel_args, 2.5, vir, False)

    def threaded():
        forces[:] = 0.0
        K.pair_forces_threads(flat, forces.reshape(-1), *kernel_args, 2.0, vir, False, splits)

    def move_serial():
        K.move_serial(*(a.reshape(-1) for a in moved), 0.1, 1e-5, 1.0, 0.01, counts1)

    def zero():
        forces[:] = 0.0

    def move():
        K.move(*(a.reshape(-1) for a in moved), 0.1, 1e-5, 1.0, 0.01, counts)

    rmax = float(st.radii.max())
    ncx, ncy = K.cell_grid(Lx, Ly, xy, 2.0 * rmax + dyn.skin)
    cell_start = np.empty(ncx * ncy + 1, np.int64)
    K.cell_sort(pos, Lx, Ly, xy, ncx, ncy, np.arange(n), np.empty(n, np.int64), cell_start)
    search = [a.copy() for a in st.pairs] + [bands.copy(), st.rows.copy()]

    def list_search():
        K.build_pairs_cells(pos, radii, cell_start, ncx, ncy, Lx, Ly, xy, dyn.skin, *search)

    rowsum = np.empty(n)

    def gershgorin():
        K.gershgorin(pos, pi, pj, pcode, psr, m, shift, 1.0, 2.0, rowsum)

    # a whole step (no samples) both ways, each on its own copy of the state (they move it)
    two_state = [a.copy() for a in moved]
    fused_state = [a.copy() for a in moved]
    nrows = int(st.istate[K.NROWS])
    rows = st.rows.copy()

    def step_two_passes():
        flat2 = [a.reshape(-1) for a in two_state]
        K.pair_forces_serial(flat2[0], flat2[1], *kernel_args, 2.0, vir, False)
        K.move_serial(*flat2, 0.1, 1e-5, 1.0, 0.01, counts1)

    def step_fused():
        K.fused_step(*(a.reshape(-1) for a in fused_state), pi, pj, pcode, psr, rows, nrows,
                     nbands, shift, 1.0, 2.0, 0.1, 1e-5, 1.0, 0.01, counts1)

    passes = {"pair_forces_serial": serial, "pair_forces_serial_hertzian": serial_hertzian,
              "step_two_passes": step_two_passes, "step_one_sweep": step_fused,
              "gershgorin": gershgorin, "zero_forces": zero, "move_serial": move_serial,
              "list_search": list_search}
    # timed after the one-thread passes: once started, numba's worker threads spin for a
    # while after each region and would slow the one-thread passes timed beside them
    threaded_passes = {}
    if threads > 1:
        K.set_threads(threads)
        sweep_state = [a.copy() for a in moved]

        def step_sweep_threads():
            K.fused_step_threads(*(a.reshape(-1) for a in sweep_state), pi, pj, pcode, psr,
                                 bands, rows, nrows, nbands, shift, 1.0, 2.0, 0.1, 1e-5, 1.0,
                                 0.01, counts, splits)

        threaded_passes = {f"pair_forces_threads{threads}": threaded,
                           f"move_threads{threads}": move,
                           f"step_one_sweep_threads{threads}": step_sweep_threads}
    if baseline is not None:
        # the same list in the float64 records of the earlier kernels (same pairs, same order)
        na = pcode.astype(np.int64) % (2 * plist.ka + 1) - plist.ka
        pnb64 = (pcode.astype(np.int64) // (2 * plist.ka + 1) - plist.kb).astype(np.float64)
        pox = na * Lx
        old_forces = np.zeros((n, 2))
        # the earlier move keeps a running total and its value at the build
        old_moved = [pos.copy(), np.zeros((n, 2)), st.nad, st.base.copy()]
        cap = len(st.pairs[0])
        old_search = [np.empty(cap, np.uint32), np.empty(cap, np.uint32)] + \
            [np.empty(cap) for _ in range(3)]
        old_vir = np.zeros((1, 3))
        if hasattr(baseline, "image_shifts"):
            same_layout_baseline(baseline, passes, locals())
        elif hasattr(baseline, "pair_forces_serial"):
            def baseline_pair_forces():
                old_forces[:] = 0.0
                baseline.pair_forces_serial(flat, old_forces.reshape(-1), pi, pj, pox, pnb64, psr,
                                            m, Ly, xy, 1.0, 2.0, old_vir, False)

            def baseline_pair_forces_hertzian():
                old_forces[:] = 0.0
                baseline.pair_forces_serial(flat, old_forces.reshape(-1), pi, pj, pox, pnb64, psr,
                                            m, Ly, xy, 1.0, 2.5, old_vir, False)

            def baseline_move():
                baseline.move_serial(*(a.reshape(-1) for a in old_moved), 0.1, 1e-5, 1.0, 0.01,
                                     counts1)

            def baseline_gershgorin():
                baseline.gershgorin(pos, pi, pj, pox, pnb64, psr, m, Ly, xy, 1.0, 2.0, rowsum)

            passes.update(baseline_pair_forces_hertzian=baseline_pair_forces_hertzian,
                          baseline_gershgorin=baseline_gershgorin)
        else:
            pi32, pj32 = pi.astype(np.int32), pj.astype(np.int32)
            old_search = [a.astype(np.int32) for a in old_search[:2]] + old_search[2:]

            def baseline_pair_forces():
                old_forces[:] = 0.0
                baseline.pair_forces(pos, old_forces, pi32, pj32, pox, pnb64, psr, m, Ly, xy, 1.0,
                                     2.0)

            def baseline_move():
                baseline._update_rows(0, n, *old_moved, 0.1, 1e-5, 1.0, 0.0, -1)

        def baseline_list_search():
            baseline.build_pairs_cells(pos, radii, cell_start, ncx, ncy, Lx, Ly, xy, dyn.skin,
                                       *old_search)

        if not hasattr(baseline, "image_shifts"):
            passes.update(baseline_pair_forces=baseline_pair_forces, baseline_move=baseline_move,
                          baseline_list_search=baseline_list_search)
            baseline_pair_forces()
            serial()
            # the image shift is one sum now (na Lx + nb xy), so wrapped pairs round differently
            if not np.allclose(old_forces, forces, rtol=1e-9, atol=1e-12):
                raise SystemExit("bench_passes: the baseline's forces differ from this "
                                 "checkout's")
    if threads > 1:
        serial()
        one = forces.copy()
        threaded()
        if not np.array_equal(one, forces):
            raise SystemExit("bench_passes: the threaded pair pass differs from the serial one")
    for f in passes.values():
        f()
    rebuild_cpu = min(_rebuild_cpu(K, st, Lx, Ly, xy, dyn.skin)
                      for _ in range(max(3, min(reps, 10))))
    best = dict.fromkeys(list(passes) + list(threaded_passes), float("inf"))
    best_cpu = dict(best)
    for group in (passes, threaded_passes):
        for _ in range(reps):
            for name, f in group.items():
                c0 = time.thread_time()
                t0 = time.perf_counter()
                f()
                best[name] = min(best[name], time.perf_counter() - t0)
                best_cpu[name] = min(best_cpu[name], time.thread_time() - c0)
    result = {name: t / n * 1e9 for name, t in best.items()}
    # CPU time of this thread: at large N one pass outlasts a time slice of a shared core,
    # and the wall minimum then includes time spent descheduled
    result["cpu"] = {name: t / n * 1e9 for name, t in best_cpu.items()}
    result["cpu"]["rebuild"] = rebuild_cpu / n * 1e9
    if baseline is not None and hasattr(baseline, "image_shifts"):
        # whole builds of both, alternately (each on a fresh copy of the state)
        times = {"rebuild": [], "baseline_rebuild": []}
        for _ in range(max(3, min(reps, 10))):
            times["rebuild"].append(_rebuild_cpu(K, st, Lx, Ly, xy, dyn.skin))
            times["baseline_rebuild"].append(_rebuild_cpu(baseline, st, Lx, Ly, xy, dyn.skin))
        for name, t in times.items():
            result["cpu"][name] = min(t) / n * 1e9
    result.update(n=n, pairs_per_disk=m / n, bands=nbands, reps=reps,
                  load_avg_1min=os.getloadavg()[0])
    return result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=8192, help="number of disks")
    parser.add_argument("--reps", type=int, default=300, help="alternating repetitions (min kept)")
    parser.add_argument("--baseline", default=None, help="an older _kernels.py to time alongside")
    parser.add_argument("--threads", type=int, default=2,
                        help="threads of the threaded passes (1: time none)")
    args = parser.parse_args(argv)
    if args.n < 64 or args.reps < 1 or args.threads < 1:
        print("bench_passes: error: need n >= 64, reps >= 1 and threads >= 1", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="bench_passes_") as tmp:
        baseline = _load_baseline(args.baseline, tmp) if args.baseline else None
        r = measure_passes(args.n, args.reps, baseline, args.threads)
    print(f"N = {r['n']}, {r['pairs_per_disk']:.2f} pairs per disk, {r['bands']} bands, "
          f"min of {r['reps']} "
          f"(load average {r['load_avg_1min']:.1f})")
    for name, value in r.items():
        if name in r["cpu"]:
            print(f"  {name:30s} {value:7.2f} ns per disk (CPU {r['cpu'][name]:7.2f})")
    for name in ("rebuild", "baseline_rebuild"):
        if name in r["cpu"]:
            print(f"  {name + ' (whole list build)':30s}         ns per disk "
                  f"(CPU {r['cpu'][name]:7.2f})")
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
