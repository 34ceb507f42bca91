"""Cost of a scene's observables, each alone and all four, relative to the bare loop.

For each N (default 1024 and 8192) and shear rate (default 1e-1, 1e-2, 1e-4)
a random packing at phi = 0.84 is relaxed briefly and sheared for a short
warm-up; from that one state (``state_dict``) the production is run for a
fixed strain with no observable (the bare loop), with each observable alone
and with all four, sampled at the reference data's intervals
(``data/reference_sweep.toml``: msd 0.016, corr 0.1, stress 0.02, mobile 0.5
strain).  The observables are wired as ``shearjam run`` wires them (the
observable registry and :func:`shearjam.analysis.sampling.attach`: compiled
records where the driver offers them -- all four on the compiled path: stress,
displacements, the velocity grid of C(x), mobile clusters -- one frame per
sampled step otherwise).  Each accumulator's convergence records (a result
at strains 0.5, 1, 2, 4, ...) are part of its cost and are timed too.
Every configuration is timed ``--repeat`` times, interleaved, and the fastest
run kept (the machine may be shared); the ratios to the bare loop of the same
run are printed, for wall time and for the process's CPU time (the steadier
figure on a busy machine: the loop is single-threaded), with a JSON object as
the last line.

    python benchmarks/bench_observables.py                  # about 2-4 minutes on 1 core
    python benchmarks/bench_observables.py --n 1024 --rates 1e-1,1e-4 --repeat 2

``--wiring observe`` (or a checkout without the registry, e.g.
``PYTHONPATH=/path/to/old/shearjam``) attaches each accumulator with its own
``driver.observe`` (one frame per accumulator and sample: the code path before
the registry), to measure the "before" figures with the same script.

Targets (issue 8): all four <= 1.15x the bare loop at rate 1e-4 and <= 1.5x
at rate 1e-1, at both sizes.
"""

import argparse
import json
import time

#: The reference data's sampling intervals, strain.
INTERVALS = {"msd": 0.016, "corr": 0.1, "stress": 0.02, "mobile": 0.5}

#: Production strain timed per rate: several samples of every observable
#: (mobile: 0.5) where affordable, and at least ~1000 steps.
STRAIN = {1e-1: 20.0, 1e-2: 2.0, 1e-4: 0.5}

TARGETS = {1e-4: 1.15, 1e-1: 1.5}


def _accumulators(names, rate, seed=0):
    if not names:                       # the bare loop
        return {}
    try:
        from shearjam.analysis import observables
    except ImportError:       # before the registry: the four classes as the runner built them
        import shearjam.analysis as ana
        make = {"msd": lambda: ana.TransverseMSD(rate=rate, discard_strain=0.0, window=(1.0, 100.0)),
                "corr": lambda: ana.VelocityCorrelation(rate=rate, discard_strain=0.0, seed=seed),
                "stress": lambda: ana.FlowCurve(rate=rate, discard_strain=0.0, stiffness=1.0),
                "mobile": lambda: ana.MobileClusters(rate=rate, discard_strain=0.0, threshold=10.0)}
        return {name: make[name]() for name in names}
    settings = observables.Settings(rate=rate, discard_strain=0.0, seed=seed)
    return observables.make_accumulators(names, settings)


def _wire(dyn, accs, intervals, wiring):
    if wiring == "registry":
        try:
            from shearjam.analysis.sampling import attach
        except ImportError:
            wiring = "observe"
        else:
            return attach(dyn, accs, intervals)
    for name, acc in accs.items():
        dyn.observe(acc, intervals[name])
    return {name: "observe" for name in accs}


def _state(n, rate, dt, seed=0):
    from shearjam.simulate import OverdampedShear, SoftDisks, random_packing
    atoms = random_packing(n, 0.84, seed=seed)
    atoms.calc = SoftDisks()
    OverdampedShear(atoms, 0.0, dt=dt).run(300)
    atoms.info["shear_strain"] = 0.0
    dyn = OverdampedShear(atoms, rate, dt=dt)
    dyn.run(101)                        # off the sampling grid, as a production start is
    return dyn.state_dict()


def _time_one(state, names, rate, dt, steps, wiring):
    from shearjam.simulate import OverdampedShear
    dyn = OverdampedShear.from_state_dict(state)
    accs = _accumulators(names, rate)
    intervals = {name: max(1, int(round(INTERVALS[name] / (rate * dt)))) for name in names}
    how = _wire(dyn, accs, intervals, wiring)
    t0, c0 = time.perf_counter(), time.process_time()
    dyn.run(steps)
    if hasattr(dyn, "flush_records"):
        dyn.flush_records()
    wall = (time.perf_counter() - t0, time.process_time() - c0)
    empty = []
    for name, acc in accs.items():      # did each observable really accumulate something?
        try:
            acc.result()
        except Exception:               # too short a strain for one sample (mobile at 0.5)
            empty.append(name)
    return wall, how, empty


def _warm_compilers(dt, wiring):
    state = _state(64, 1e-2, dt)
    _time_one(state, list(INTERVALS), 1e-2, dt, 1100, wiring)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", default="1024,8192", help="comma-separated N (default 1024,8192)")
    parser.add_argument("--rates", default="1e-1,1e-2,1e-4", help="comma-separated rates")
    parser.add_argument("--repeat", type=int, default=2, help="timed runs per configuration (min kept)")
    parser.add_argument("--strain-scale", type=float, default=1.0,
                        help="multiply the timed strains (smaller: quicker, noisier)")
    parser.add_argument("--wiring", choices=("registry", "observe"), default="registry",
                        help="how accumulators are attached (observe: the path before the registry)")
    args = parser.parse_args(argv)
    dt = 0.1
    sizes = [int(v) for v in args.n.split(",")]
    rates = [float(v) for v in args.rates.split(",")]
    configs = [("bare", [])] + [(name, [name]) for name in INTERVALS] + [("all", list(INTERVALS))]
    _warm_compilers(dt, args.wiring)
    out = {"wiring": args.wiring, "intervals": INTERVALS, "results": []}
    print(f"{'N':>6} {'rate':>7} {'steps':>7} {'bare s':>8} " + " ".join(f"{c:>7}" for c, _ in configs[1:])
          + "   (wall-time ratios to bare; then process CPU-time ratios)")
    for n in sizes:
        for rate in rates:
            strain = STRAIN.get(rate, 1.0) * args.strain_scale
            steps = max(1, int(round(strain / (rate * dt))))
            state = _state(n, rate, dt)
            best, best_cpu = {}, {}
            how = {}
            empty = set()
            for _ in range(args.repeat):
                for label, names in configs:
                    (wall, cpu), wired, none = _time_one(state, names, rate, dt, steps, args.wiring)
                    best[label] = min(best.get(label, float("inf")), wall)
                    best_cpu[label] = min(best_cpu.get(label, float("inf")), cpu)
                    how.update(wired)
                    empty.update(none)
            ratios = {label: best[label] / best["bare"] for label, _ in configs[1:]}
            cpu_ratios = {label: best_cpu[label] / best_cpu["bare"] for label, _ in configs[1:]}
            print(f"{n:>6} {rate:>7.0e} {steps:>7} {best['bare']:>8.3f} "
                  + " ".join(f"{ratios[c]:>6.2f}x" for c, _ in configs[1:])
                  + "   cpu: " + " ".join(f"{cpu_ratios[c]:>5.2f}x" for c, _ in configs[1:]), flush=True)
            target = TARGETS.get(rate)
            out["results"].append({"n": n, "rate": rate, "strain": strain, "steps": steps,
                                   "bare_s": best["bare"], "wall_s": best, "ratio": ratios,
                                   "cpu_s": best_cpu, "cpu_ratio": cpu_ratios,
                                   "wired": how, "no_samples": sorted(empty), "target_all": target,
                                   "meets_target": None if target is None else ratios["all"] <= target,
                                   "meets_target_cpu": None if target is None else cpu_ratios["all"] <= target})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
