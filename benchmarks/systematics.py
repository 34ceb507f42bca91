"""Systematic errors against system size and warm-up strain, and collapse errors against sweep cost.

Three studies (tables in docs/errors.md, through ``error_report.py --systematics JSON``):

``size``
    p, sigma, D/rate and xi against N (1024 to 8192) at fixed phi, rate
    (high rate and short strains, so it stays affordable), one seed each;
    ``dev_sigma`` = (value - value at the largest N) / combined error.
``warmup``
    the same scalars against the warm-up strain discarded before production
    (N = 1024, two seeds each, mean and the error of that mean).
``dt``
    p, sigma, D/rate and xi against the time step (0.4 ... 0.025 where stable and allowed),
    the dt -> 0 extrapolation and the bias of the paper's dt = 0.1, at N = 1024
    (``error_report.dt_scan``, which section 3 of docs/errors.md runs at N = 64).
``collapse``
    the error of phi_J, nu and lambda of the D/rate collapse against the
    total core-hours of a sweep.  Synthetic data (:func:`shearjam.collapse.synthetic_table`,
    known phi_J = 0.8433 and the paper's exponents, 130 points on 11 curves,
    rates 1e-7 to 1e-2), whose per-point relative error follows the measured
    law ``rel_err = A / sqrt(strain * seeds)`` with A = 0.03 sqrt(10) (3 % at
    strain 10, one seed).  A sweep of strain S and n seeds costs
    ``sum over points of S / (rate dt) * N * c`` core-seconds, with N = 1024,
    dt = 0.1 and c = the measured cost per particle-step of this machine's
    kernel.  Each sweep size is drawn ``--draws`` times; the rms deviation
    from the truth is the error.

    python benchmarks/systematics.py              # ~3 CPU-minutes
    python benchmarks/systematics.py --quick      # seconds

Prints markdown tables and a JSON object as the last line (``--out`` writes it too).
"""

import argparse
import json
import os
import tempfile
import time

import numpy as np

from shearjam.sweep.runner import run_scene
from shearjam.sweep.scene import Scene

SCALARS = ("D_over_rate", "xi", "pressure", "shear_stress")


def _run(work, n, phi, rate, seed, warmup, production):
    sc = Scene(n=n, phi=phi, rate=rate, seed=seed, dt=0.1, warmup_strain=warmup,
               production_strain=production, observables=("msd", "corr", "stress"),
               relax_steps=2000, checkpoint_strain=production)
    res = run_scene(sc, os.path.join(work, f"{sc.name}_n{n}_w{warmup}"), progress=False)
    return res["observables"], res["provenance"]["wall_s"], sc.total_steps


def size_scan(work, sizes, phi, rate, warmup, production):
    rows = []
    for n in sizes:
        obs, wall, steps = _run(work, n, phi, rate, 0, warmup, production)
        rows.append(dict({k: obs.get(k, np.nan) for k in SCALARS},
                         **{f"{k}_err": obs.get(f"{k}_err", np.nan) for k in SCALARS},
                         n=n, wall_s=wall, particle_steps=n * steps))
    ref = rows[-1]
    for r in rows:
        for k in SCALARS:
            comb = np.hypot(r[f"{k}_err"], ref[f"{k}_err"]) if r is not ref else np.nan
            r[f"{k}_dev_sigma"] = float((r[k] - ref[k]) / comb) if r is not ref else 0.0
    return rows


def warmup_scan(work, warmups, n, phi, rate, production, seeds):
    rows = []
    for w in warmups:
        got = [_run(work, n, phi, rate, s, w, production)[0] for s in range(seeds)]
        row = {"warmup_strain": w, "seeds": seeds}
        for k in SCALARS:
            v = np.array([g.get(k, np.nan) for g in got], float)
            e = np.array([g.get(f"{k}_err", np.nan) for g in got], float)
            row[k] = float(np.mean(v))
            # error of the seed mean from the runs' own errors
            row[f"{k}_err"] = float(np.sqrt(np.sum(e ** 2)) / seeds)
        rows.append(row)
    return rows


def collapse_cost(sweeps, draws, cost_per_particle_step, n=1024, dt=0.1, base_noise=0.03, base_strain=10.0):
    from shearjam.collapse import fit_collapse, synthetic_table
    grid = synthetic_table("diffusion", n_points=130, noise=base_noise, seed=11)
    truth = grid.attrs["truth"]
    steps_per_strain = float(np.sum(1.0 / (grid["rate"].to_numpy() * dt)))
    rows = []
    for strain, seeds in sweeps:
        noise = base_noise * np.sqrt(base_strain / (strain * seeds))
        core_h = strain * seeds * steps_per_strain * n * cost_per_particle_step / 3600.0
        est, err = [], []
        for d in range(draws):
            df = synthetic_table("diffusion", n_points=130, noise=noise, seed=11, noise_seed=2000 + d)
            res = fit_collapse(df, "diffusion", error_col="value_err", seed=d)
            est.append([res.values[k] for k in ("phi_J", "nu", "lambda")])
            err.append([res.stderr[k] for k in ("phi_J", "nu", "lambda")])
        est, err = np.array(est), np.array(err)
        row = {"strain": strain, "seeds": seeds, "point_rel_err": float(noise), "core_hours": float(core_h),
               "draws": draws}
        for j, k in enumerate(("phi_J", "nu", "lambda")):
            row[f"{k}_rms_error"] = float(np.sqrt(np.mean((est[:, j] - truth[k]) ** 2)))
            row[f"{k}_mean_stderr"] = float(np.mean(err[:, j]))
        rows.append(row)
    return rows, truth


def _md(rows, keys):
    out = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        out.append("| " + " | ".join(f"{r[k]:.4g}" if isinstance(r[k], float) else str(r[k]) for k in keys) + " |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--draws", type=int, default=8, help="synthetic sweeps per size (default 8)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--studies", nargs="*", default=["size", "warmup", "dt", "collapse"],
                    help="which studies to run (default all)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.quick:
        sizes, warmups, phi, rate, prod, seeds, sweeps, draws = (64, 128), (0.5, 2.0), 0.84, 5e-2, 2.0, 1, \
            [(10.0, 1), (40.0, 1)], 2
    else:
        sizes, warmups, phi, rate, prod, seeds, sweeps, draws = (1024, 2048, 4096, 8192), (0.5, 1, 2, 5, 10, 20), \
            0.84, 1e-2, 10.0, 2, [(10.0, 1), (40.0, 1), (40.0, 4), (160.0, 4), (160.0, 16)], args.draws
    out = {"benchmark": "systematics"}
    with tempfile.TemporaryDirectory() as work:
        if "size" in args.studies or "collapse" in args.studies:
            size = size_scan(work, sizes, phi, rate, 2.0, prod)
            print(f"size scan: phi {phi}, rate {rate}, warm-up 2, production {prod}, seed 0")
            print(_md(size, ["n"] + [c for k in SCALARS for c in (k, f"{k}_err", f"{k}_dev_sigma")] + ["wall_s"]))
            out["size"] = {"phi": phi, "rate": rate, "warmup": 2.0, "production": prod, "rows": size}
        if "warmup" in args.studies:
            warm = warmup_scan(work, warmups, sizes[0], phi, rate, prod, seeds)
            print(f"\nwarm-up scan: N {sizes[0]}, phi {phi}, rate {rate}, production {prod}, {seeds} seeds")
            print(_md(warm, ["warmup_strain"] + [c for k in SCALARS for c in (k, f"{k}_err")]))
            out["warmup"] = {"n": sizes[0], "phi": phi, "rate": rate, "production": prod, "seeds": seeds,
                             "rows": warm}
        if "dt" in args.studies:
            import sys
            sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
            import error_report
            dts = (0.2, 0.1) if args.quick else (0.4, 0.2, 0.1, 0.05, 0.025)
            table, extrap, _ = error_report.dt_scan(dict(n=sizes[0], phis=(phi,), rates=(rate,), dts=dts,
                                                         dt_strain=prod), work)
            print(f"\ndt scan: N {sizes[0]}, phi {phi}, rate {rate}, warm-up 1, production {prod}, seed 0")
            print(table.to_string(index=False))
            out["dt"] = {"n": sizes[0], "phi": phi, "rate": rate, "production": prod,
                         "rows": json.loads(table.to_json(orient="records")), "extrapolation": extrap}
    if "collapse" in args.studies:
        cost = float(np.median([r["wall_s"] / r["particle_steps"] for r in size]))
        coll, truth = collapse_cost(sweeps, draws, cost)
        print(f"\ncollapse against sweep cost (synthetic, truth {truth}); cost {cost:.3g} s per particle-step")
        keys = ["strain", "seeds", "point_rel_err", "core_hours"] + [f"{k}_{s}" for k in ("phi_J", "nu", "lambda")
                                                                    for s in ("rms_error", "mean_stderr")]
        print(_md(coll, keys))
        out["collapse"] = {"truth": truth, "cost_per_particle_step_s": cost, "rows": coll}
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    line = json.dumps(out)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(line + "\n")
    print(line)


if __name__ == "__main__":
    main()
