"""Cost of one OverdampedShear step per particle (compiled fast path).

Scene: random bidisperse packing at phi = 0.84, relaxed briefly at rate 0,
then sheared at rate 1e-4 with dt = 0.1 (the paper's protocol).  Prints the
numba compile (or cache-load) time, nanoseconds per particle-step after a
warm-up (wall and process CPU time), the number of Verlet-list builds, peak
memory and threads, and a JSON object as the last line of stdout.

    python benchmarks/bench_step.py --n 8192 --steps 2000 --threads 1

``measure(n, steps, threads, ...)`` returns the same dict (used by
bench_vs_lammps.py).

With ``--record`` it measures the cost of sampling inside the compiled loop
instead: the bare loop against the same loop with the stress recorded every
``--interval`` steps and the non-affine displacement every ``--interval``
steps (``OverdampedShear.record``), both drivers started from the same
state and timed alternately in segments (so machine load hits both alike);
it prints the ratio recorded / bare for each N.

    python benchmarks/bench_step.py --record --n 1024 8192 --steps 2000

With ``--baseline DIR`` (another checkout of shearjam, e.g. the code before a
change) this checkout and the baseline are timed alternately, ``--reps``
times each, the baseline by running its own ``benchmarks/bench_step.py``
with ``PYTHONPATH=DIR`` in a subprocess (this one runs in a subprocess too,
so both pay the same start-up); the minimum of each and the ratio
new / baseline are printed with the load average of every timing.

    python benchmarks/bench_step.py --n 8192 --steps 3000 --reps 3 --baseline /tmp/kbase
"""

import argparse
import json
import os
import resource
import sys
import time


def _peak_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def compile_kernels():
    """Compile (or load from numba's cache) the step kernels; returns seconds."""
    t0 = time.perf_counter()
    from shearjam.simulate import OverdampedShear, SoftDisks, random_packing
    atoms = random_packing(64, 0.84, seed=0)
    atoms.calc = SoftDisks()
    OverdampedShear(atoms, 1e-4, check_stability=False).run(2)
    return time.perf_counter() - t0


def measure(n, steps, threads=1, phi=0.84, rate=1e-4, dt=0.1, *, seed=0, relax_steps=200,
            warmup_steps=None):
    """Time ``steps`` steps of the fast path at N = n; returns the benchmark dict.

    The packing is relaxed for ``relax_steps`` at rate 0, then
    ``warmup_steps`` sheared steps (default steps/10, within 20..200) are run
    untimed.
    """
    compile_s = compile_kernels()
    from shearjam.simulate import OverdampedShear, SoftDisks, random_packing
    from shearjam.simulate import _kernels
    if threads > 1:                       # the threaded kernel compiles on first use
        t0 = time.perf_counter()
        atoms = random_packing(256, phi, seed=0)
        atoms.calc = SoftDisks()
        OverdampedShear(atoms, rate, threads=threads, check_stability=False).run(2)
        compile_s += time.perf_counter() - t0
    if warmup_steps is None:
        warmup_steps = max(20, min(200, steps // 10))
    atoms = random_packing(n, phi, seed=seed)
    atoms.calc = SoftDisks()
    OverdampedShear(atoms, 0.0, dt=dt).run(relax_steps)
    dyn = OverdampedShear(atoms, rate, dt=dt, threads=threads)
    dyn.run(warmup_steps)
    builds0 = dyn.n_rebuilds
    c0 = time.process_time()
    t0 = time.perf_counter()
    dyn.run(steps)
    elapsed = time.perf_counter() - t0
    cpu = time.process_time() - c0
    return {
        "n": int(n),
        "steps": int(steps),
        "threads": int(threads),
        # the threads the driver ran on (one when the load leaves no free core per thread)
        "threads_used": int(dyn._threads_used),
        "ns_per_particle_step": elapsed / (n * steps) * 1e9,
        # CPU time of this process: on a shared, loaded machine a better
        # estimate of the cost on a free core than the wall time
        "cpu_ns_per_particle_step": cpu / (n * steps) * 1e9,
        "compile_s": compile_s,
        "peak_rss_mb": _peak_rss_mb(),
        "wall_s": elapsed,
        "list_builds": dyn.n_rebuilds - builds0,
        "phi": phi, "rate": rate, "dt": dt,
        "numba_threads_available": _kernels.numba.config.NUMBA_NUM_THREADS,
        "load_avg_1min": os.getloadavg()[0],
    }


def _sheared_copies(n, phi, rate, dt, seed, relax_steps, warmup_steps, copies):
    """``copies`` drivers on one relaxed, sheared-in packing of n disks (identical states)."""
    from shearjam.simulate import OverdampedShear, SoftDisks, random_packing
    atoms = random_packing(n, phi, seed=seed)
    atoms.calc = SoftDisks()
    OverdampedShear(atoms, 0.0, dt=dt).run(relax_steps)
    OverdampedShear(atoms, rate, dt=dt).run(warmup_steps)
    out = []
    for _ in range(copies):
        a = atoms.copy()
        a.calc = SoftDisks()
        out.append(OverdampedShear(a, rate, dt=dt))
    return out


def measure_recording(n, steps, interval=10, phi=0.84, rate=1e-4, dt=0.1, *, seed=0,
                      relax_steps=200, segments=5, threads=1):
    """Bare loop vs the loop recording stress and displacement every ``interval`` steps.

    Returns a dict with ns per particle-step of both (sum over the timed
    segments, run alternately) and their ratio.
    """
    compile_s = compile_kernels()
    bare, rec = _sheared_copies(n, phi, rate, dt, seed, relax_steps, 50, 2)
    samples = [0, 0]

    def count(slot):
        def callback(batch):
            samples[slot] += len(batch)
        return callback

    rec.record("stress", interval, count(0))
    rec.record("nonaffine_displacement", interval, count(1))
    for dyn in (bare, rec):
        dyn.threads = threads
        dyn.run(20)                       # compile / warm the recording kernels
    seg = max(1, steps // segments)
    times = [0.0, 0.0]
    cpu = [0.0, 0.0]
    for _ in range(segments):
        for slot, dyn in enumerate((bare, rec)):
            c0 = time.process_time()
            t0 = time.perf_counter()
            dyn.run(seg)
            times[slot] += time.perf_counter() - t0
            cpu[slot] += time.process_time() - c0
    work = n * seg * segments
    return {
        "n": int(n), "steps": int(seg * segments), "interval": int(interval),
        "threads": int(threads),
        "bare_ns_per_particle_step": times[0] / work * 1e9,
        "recorded_ns_per_particle_step": times[1] / work * 1e9,
        "ratio": times[1] / times[0],
        # process CPU time: on a loaded machine closer to the cost on a free core
        "bare_cpu_ns_per_particle_step": cpu[0] / work * 1e9,
        "recorded_cpu_ns_per_particle_step": cpu[1] / work * 1e9,
        "cpu_ratio": cpu[1] / cpu[0],
        "stress_samples": samples[0], "displacement_samples": samples[1],
        "compile_s": compile_s, "load_avg_1min": os.getloadavg()[0],
    }


def run_checkout(tree, n, steps, threads, phi, rate, dt):
    """bench_step.py of the checkout ``tree`` in a subprocess; returns its JSON dict."""
    import subprocess
    from pathlib import Path
    cmd = [sys.executable, str(Path(tree) / "benchmarks" / "bench_step.py"), "--n", str(n),
           "--steps", str(steps), "--threads", str(threads), "--phi", str(phi), "--rate",
           str(rate), "--dt", str(dt)]
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def measure_against(baseline, n, steps, threads, phi, rate, dt, reps):
    """This checkout and ``baseline`` alternately, ``reps`` times; dict of both series."""
    from pathlib import Path
    here = str(Path(__file__).resolve().parent.parent)
    series = {"new": [], "baseline": []}
    for _ in range(reps):
        for code, tree in (("new", here), ("baseline", baseline)):
            r = run_checkout(tree, n, steps, threads, phi, rate, dt)
            series[code].append({key: r[key] for key in (
                "ns_per_particle_step", "cpu_ns_per_particle_step", "list_builds",
                "load_avg_1min")})
            # the threads the driver chose (one on a busy machine: then not a threaded figure)
            series[code][-1]["threads_used"] = r.get("threads_used", r["threads"])
    best = {code: min(x["ns_per_particle_step"] for x in v) for code, v in series.items()}
    return {"n": int(n), "steps": int(steps), "threads": int(threads), "reps": int(reps),
            "baseline": str(baseline), "series": series,
            "new_ns_per_particle_step": best["new"],
            "baseline_ns_per_particle_step": best["baseline"],
            "ratio_new_over_baseline": best["new"] / best["baseline"]}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[8192], help="number(s) of disks")
    parser.add_argument("--steps", type=int, default=2000, help="timed steps")
    parser.add_argument("--threads", type=int, default=1, help="threads of the compiled loop")
    parser.add_argument("--phi", type=float, default=0.84)
    parser.add_argument("--rate", type=float, default=1e-4)
    parser.add_argument("--dt", type=float, default=0.1)
    parser.add_argument("--record", action="store_true",
                        help="measure the cost of record() (stress and displacement) instead")
    parser.add_argument("--interval", type=int, default=10, help="record interval (--record)")
    parser.add_argument("--baseline", default=None,
                        help="another shearjam checkout to time alternately with this one")
    parser.add_argument("--reps", type=int, default=3, help="alternating repetitions (--baseline)")
    args = parser.parse_args(argv)
    if min(args.n) < 2 or args.steps < 1 or args.threads < 1 or args.interval < 1:
        print("bench_step: error: need n >= 2, steps >= 1, threads >= 1, interval >= 1",
              file=sys.stderr)
        return 2
    if args.record:
        rows = []
        for n in args.n:
            r = measure_recording(n, args.steps, args.interval, args.phi, args.rate, args.dt,
                                  threads=args.threads)
            rows.append(r)
            print(f"N = {n}: bare {r['bare_ns_per_particle_step']:.2f} ns, recorded (stress + "
                  f"displacement every {r['interval']} steps) "
                  f"{r['recorded_ns_per_particle_step']:.2f} ns per particle-step wall: "
                  f"ratio {r['ratio']:.3f} (CPU {r['bare_cpu_ns_per_particle_step']:.2f} / "
                  f"{r['recorded_cpu_ns_per_particle_step']:.2f} ns: {r['cpu_ratio']:.3f})")
        print(json.dumps({"record_cost": rows}))
        return 0
    if args.baseline is not None:
        if args.reps < 1:
            print("bench_step: error: need reps >= 1", file=sys.stderr)
            return 2
        rows = []
        for n in args.n:
            r = measure_against(args.baseline, n, args.steps, args.threads, args.phi, args.rate,
                                args.dt, args.reps)
            rows.append(r)
            for code in ("new", "baseline"):
                text = ", ".join(f"{x['ns_per_particle_step']:.2f} (CPU "
                                 f"{x['cpu_ns_per_particle_step']:.2f}, {x['list_builds']} builds,"
                                 f" load {x['load_avg_1min']:.2f}, {x['threads_used']} thread(s))"
                                 for x in r["series"][code])
                print(f"N = {n} {code:8s}: {text}")
            print(f"N = {n}: min new {r['new_ns_per_particle_step']:.2f} ns, baseline "
                  f"{r['baseline_ns_per_particle_step']:.2f} ns per particle-step: ratio "
                  f"{r['ratio_new_over_baseline']:.3f}")
        print(json.dumps({"against_baseline": rows}))
        return 0
    if len(args.n) != 1:
        print("bench_step: error: give one --n without --record or --baseline", file=sys.stderr)
        return 2
    r = measure(args.n[0], args.steps, args.threads, args.phi, args.rate, args.dt)
    print(f"N = {r['n']}, {r['steps']} steps, {r['threads']} thread(s) asked, "
          f"{r['threads_used']} used, phi = {r['phi']}, "
          f"rate = {r['rate']}, dt = {r['dt']}")
    print(f"numba compile / cache load: {r['compile_s']:.2f} s")
    print(f"time per particle-step:     {r['ns_per_particle_step']:.2f} ns wall, "
          f"{r['cpu_ns_per_particle_step']:.2f} ns CPU ({r['wall_s']:.3f} s, "
          f"{r['list_builds']} list builds)")
    print(f"peak memory:                {r['peak_rss_mb']:.0f} MB (load average {r['load_avg_1min']:.2f})")
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
