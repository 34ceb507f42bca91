"""Where one thread's particle-step goes at N disks: sweep, list builds x their frequency, Python.

Scene: bench_step's (phi = 0.84, rate 1e-4, dt 0.1, 200 relaxation steps,
then ``--warmup`` sheared steps).  Then ``--steps`` steps of the driver on
one thread are timed, with the time spent inside the compiled
``run_steps`` calls counted apart (the rest is Python between the calls),
and the list builds counted.  On the state those steps left, the parts are
timed alone, alternately, ``--reps`` times (thread CPU, minimum): the step
as the loop takes it (the one sweep ``fused_step`` from the driver's
``_SWEEP_MIN_DISKS`` disks, 0 since the ninth round; below it the pair pass
and the move), a whole list build (``rebuild``, on a fresh
copy each time) and its parts (the finite check before it, the wrap, the
cell sort, the search), and the Gershgorin bound after it.  Printed per
particle-step: the step, the builds and bounds times builds per step, the
rest of ``run_steps`` (Verlet test, sample-free bookkeeping, what the
parts miss) and the Python between calls.  The last line is JSON.

    python benchmarks/bench_breakdown.py --n 1000000 --steps 200
    PYTHONPATH=/tmp/base python benchmarks/bench_breakdown.py --n 1000000   # another tree

Works with the kernels of this checkout and of the trees before the
double-buffered list build (``rebuild`` permuting in place).
"""

import argparse
import json
import os
import sys
import time

import numpy as np


def _min_cpu(f, reps, inner, prepare=None):
    """Least thread CPU seconds of one ``f()``: the minimum over ``reps`` timings of ``inner``
    calls each (with ``prepare``: one call, ``prepare()`` untimed before it)."""
    best = float("inf")
    for _ in range(reps):
        if prepare is not None:
            prepare()
            c0 = time.thread_time()
            f()
        else:
            c0 = time.thread_time()
            for _ in range(inner):
                f()
        best = min(best, (time.thread_time() - c0) / (1 if prepare is not None else inner))
    return best


def _rebuild_call(K, st, Lx, Ly, xy, skin):
    """A function doing one whole list build on a fresh copy of the state ``st`` (made untimed
    by the returned ``prepare``)."""
    box = []
    double = "pos_out" in K.rebuild.py_func.__code__.co_varnames

    def prepare():
        args = [a.copy() for a in (st.pos, st.base, st.du, st.radii, st.perm)]
        if double:     # the state written in its new order into second buffers
            args += [a.copy() for a in (st.pos, st.base, st.radii, st.perm)]  # touched pages
        else:          # permuted in place through a scratch array
            args += [st.pos.copy()]   # touched pages
        args += [st.iscr.copy(), st.cell_start.copy(), Lx, Ly, xy, skin]
        args += [a.copy() for a in st.pairs] + [st.band_pairs.copy(), st.rows.copy()]
        box[:] = [args]

    return (lambda: K.rebuild(*box[0])), prepare


def measure(n, steps, warmup, reps):
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_step import _sheared_copies, compile_kernels
    from shearjam.simulate import _kernels as K
    from shearjam.simulate import driver as D
    compile_kernels()
    dyn, = _sheared_copies(n, 0.84, 1e-4, 0.1, 0, 200, warmup, 1)
    dyn.run(1)
    inside = [0.0, 0.0, 0]
    real = K.run_steps

    def timed(*args):
        c0, t0 = time.thread_time(), time.perf_counter()
        out = real(*args)
        inside[0] += time.perf_counter() - t0
        inside[1] += time.thread_time() - c0
        inside[2] += 1
        return out

    builds0 = dyn.n_rebuilds
    D.K.run_steps = timed
    try:
        c0, t0 = time.process_time(), time.perf_counter()
        dyn.run(steps)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        D.K.run_steps = real
    builds = dyn.n_rebuilds - builds0

    st = dyn._state
    Lx, Ly = float(dyn.atoms.cell[0, 0]), float(dyn.atoms.cell[1, 1])
    xy = float(st.fstate[K.XY])
    skin = dyn.skin
    m = int(st.istate[K.NPAIRS])
    nbands, nrows = int(st.istate[K.NBANDS]), int(st.istate[K.NROWS])
    pi, pj, pcode, psr = (a[:m] for a in st.pairs)
    shift = np.zeros(2 * K.MAX_CODES)
    K.image_shifts(int(st.istate[K.IMAGE_KA]), int(st.istate[K.IMAGE_KB]), Lx, Ly, xy, shift)
    k, alpha = dyn._contact_law()
    state = [st.pos.copy(), np.zeros((n, 2)), st.du.copy()]
    flat = [a.reshape(-1) for a in state]
    counts = np.zeros((1, 16), np.int64)
    vir = np.zeros((K.MAX_BANDS, 3))
    sweep = n >= D._SWEEP_MIN_DISKS

    def step():
        if sweep:
            K.fused_step(*flat, pi, pj, pcode, psr, st.rows, nrows, nbands, shift, k, alpha,
                         0.1, 1e-5, 1.0, 0.01, counts)
        else:
            K.pair_forces_serial(flat[0], flat[1], pi, pj, pcode, psr, st.band_pairs, nbands,
                                 shift, k, alpha, vir, False)
            K.move_serial(*flat, 0.1, 1e-5, 1.0, 0.01, counts)

    pos = st.pos.copy()
    radii = st.radii.copy()
    rmax = float(radii.max())
    ncx, ncy = K.cell_grid(Lx, Ly, xy, 2.0 * rmax + skin)
    cell_start = np.empty(ncx * ncy + 1, np.int64)
    order = np.empty(n, np.int64)
    K.cell_sort(pos, Lx, Ly, xy, ncx, ncy, st.perm, order, cell_start)
    search = [a.copy() for a in st.pairs] + [st.band_pairs.copy(), st.rows.copy()]
    rowsum = np.empty(n)
    wrapped = pos.copy()
    rebuild, prepare = _rebuild_call(K, st, Lx, Ly, xy, skin)
    parts = {
        "step": (step, None),
        "finite_check": (lambda: K.first_nonfinite(pos), None),
        "wrap": (lambda: K._wrap_flat(wrapped.reshape(-1), Lx, Ly, xy), None),
        "largest_radius": (lambda: radii.max(), None),
        "cell_sort": (lambda: K.cell_sort(pos, Lx, Ly, xy, ncx, ncy, st.perm, order,
                                          cell_start), None),
        "search": (lambda: K.build_pairs_cells(pos, radii, cell_start, ncx, ncy, Lx, Ly, xy,
                                               skin, *search), None),
        "bound": (lambda: K.gershgorin(pos, pi, pj, pcode, psr, m, shift, k, alpha, rowsum),
                  None),
        "rebuild": (rebuild, prepare),
    }
    # at small N a timing of one call is tens of microseconds: time several in a row
    inner = max(1, 2_000_000 // n)
    best = dict.fromkeys(parts, float("inf"))
    for _ in range(reps):
        for name, (f, prep) in parts.items():
            best[name] = min(best[name], _min_cpu(f, 1 if prep is None else inner, inner, prep))
    per_disk = {name: t / n * 1e9 for name, t in best.items()}
    per_disk["permutation_and_rest"] = per_disk["rebuild"] - sum(
        per_disk[p] for p in ("wrap", "largest_radius", "cell_sort", "search"))
    rate = builds / steps
    build_ps = rate * (per_disk["rebuild"] + per_disk["finite_check"] + per_disk["bound"])
    inside_ps = inside[1] / (n * steps) * 1e9
    result = {
        "n": n, "steps": steps, "list_builds": builds, "builds_per_step": rate,
        "calls": inside[2], "wall_ns_per_particle_step": wall / (n * steps) * 1e9,
        "cpu_ns_per_particle_step": cpu / (n * steps) * 1e9,
        "run_steps_cpu_ns_per_particle_step": inside_ps,
        "python_ns_per_particle_step": (cpu - inside[1]) / (n * steps) * 1e9,
        "step_ns_per_particle_step": per_disk["step"],
        "builds_ns_per_particle_step": build_ps,
        "rest_of_run_steps_ns_per_particle_step": inside_ps - per_disk["step"] - build_ps,
        "parts_cpu_ns_per_disk": per_disk, "pairs_per_disk": m / n, "reps": reps,
        "step_kind": "one sweep" if sweep else "two passes",
        "load_avg_1min": os.getloadavg()[0],
    }
    return result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=8192)
    parser.add_argument("--steps", type=int, default=400, help="timed driver steps")
    parser.add_argument("--warmup", type=int, default=50, help="sheared steps before")
    parser.add_argument("--reps", type=int, default=8, help="alternating timings of each part")
    args = parser.parse_args(argv)
    if args.n < 64 or args.steps < 1 or args.reps < 1 or args.warmup < 0:
        print("bench_breakdown: error: need n >= 64, steps >= 1, reps >= 1, warmup >= 0",
              file=sys.stderr)
        return 2
    r = measure(args.n, args.steps, args.warmup, args.reps)
    print(f"N = {r['n']}, {r['steps']} steps, {r['list_builds']} builds "
          f"({r['builds_per_step']:.4f} per step), {r['calls']} compiled calls, "
          f"{r['pairs_per_disk']:.2f} pairs per disk (load {r['load_avg_1min']:.2f})")
    print(f"whole loop: {r['wall_ns_per_particle_step']:.2f} ns wall, "
          f"{r['cpu_ns_per_particle_step']:.2f} CPU per particle-step")
    for key in ("step", "builds", "rest_of_run_steps", "python"):
        print(f"  {key:20s} {r[key + '_ns_per_particle_step']:6.2f} ns CPU per particle-step")
    print("parts, thread CPU ns per disk (min of {}):".format(r["reps"]))
    for key, v in r["parts_cpu_ns_per_disk"].items():
        print(f"  {key:20s} {v:6.2f}")
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
