"""Does a run with a target error stop where its pilot said, with its errors at the target?

For each case: a short pilot scene writes its ``convergence.csv`` and
``result.json``; the strain at which every requested scalar reaches the
relative error ``target`` is predicted from it
(:func:`shearjam.analysis.convergence.predict_strain`: ``A = rel_err
sqrt(strain)`` of the pilot's last record, as ``shearjam sweep --estimate
--target-error`` does), with a 68 % interval from the effective degrees of
freedom of the pilot's error (``strain_interval``); then the same scene
(another seed: a fresh run, as a sweep would make) runs with
``target_error``, the pilot (``run_scene(..., pilot=...)``: the stop uses the
error law pooled over pilot and run, the quantity the prediction is made
from) and a production strain 4x the prediction, checkpointing every
``--checkpoint`` strain.  ``--rule own`` runs without the pilot (the stop
then needs the run's current and fitted errors both at the target).  The
D/rate window is fixed at (1, 2) strain in both runs (``max_msd_strain`` 2),
and the pilot's D/rate records below strain 8 (narrower windows) are left
out of its prediction.

Asked (issue 10): the stop within 20 % of the predicted strain, and every
final relative error at most the target (``errors_at_target``: the run's own
errors; ``pooled_at_target``: the pooled one the stop uses).  The stop is
read at checkpoints, so it is known to ``checkpoint / predicted`` (< 1 %
here); the prediction itself scatters as the pilot's error estimate, twice
(relative sd ~sqrt(2 / dof)), which its interval states.

    python benchmarks/check_target_error.py              # ~5 CPU-minutes, N = 1024
    python benchmarks/check_target_error.py --quick      # seconds, N = 64
    python benchmarks/check_target_error.py --rule own   # without the pilot in the run
    python benchmarks/check_target_error.py --pilot 128 --cases stress --targets 0.003 --seeds 8   # ~10 CPU-minutes
    python benchmarks/check_target_error.py --pilot 128 --pilots 4 --cases stress --targets 0.003 --seeds 8

Prints a markdown table and a JSON object as the last line.
"""

import argparse
import json
import os
import tempfile
import time

import numpy as np
import pandas as pd

from shearjam.analysis.convergence import pilot_amplitudes, pool_laws, predict_strain, strain_interval
from shearjam.sweep.runner import load_result, run_scene
from shearjam.sweep.scene import Scene

#: (label, observables, target relative error)
CASES_FULL = [("stress", ("stress",), 0.01), ("stress", ("stress",), 0.005),
              ("msd+corr+stress", ("msd", "corr", "stress"), 0.01)]
CASES_QUICK = [("stress", ("stress",), 0.03)]
#: the scalars each case's prediction is made for (all its error-carrying ones)
CASE_SCALARS = {"stress": ("pressure", "shear_stress"),
                "msd+corr+stress": ("D_over_rate", "xi", "pressure", "shear_stress")}


MSD_WINDOW_HI = 2.0


def scene(n, phi, rate, seed, observables, production_strain, checkpoint_strain):
    return Scene(n=n, phi=phi, rate=rate, seed=seed, dt=0.1, warmup_strain=2.0,
                 production_strain=production_strain, observables=observables, relax_steps=2000,
                 checkpoint_strain=checkpoint_strain, max_msd_strain=MSD_WINDOW_HI)


def check(n, phi, rate, label, observables, target, pilot_strain, checkpoint, work, seed=0, rule="pooled",
          pilots=None):
    """One pilot (seed ``seed``) or the given pilot folders, then one target run (seed + 100)."""
    lo = {"D_over_rate": 4 * MSD_WINDOW_HI}
    if pilots is None:
        pilot_dir = os.path.join(work, f"pilot_{label}_{target}")
        run_scene(scene(n, phi, rate, seed, observables, pilot_strain, pilot_strain), pilot_dir, progress=False)
        conv = pd.read_csv(os.path.join(pilot_dir, "convergence.csv"))
        laws = pilot_amplitudes(conv, load_result(pilot_dir)["observables"], lo)
        pred = predict_strain(conv, target, min_strain=lo, dof={k: v["dof"] for k, v in laws.items()})
        pilot_arg = pilot_dir
    else:
        laws = pool_laws([pilot_amplitudes(pd.read_csv(os.path.join(d, "convergence.csv")),
                                           load_result(d)["observables"], lo) for d in pilots])
        per = {k: (v["amplitude"] / target) ** 2 for k, v in laws.items() if k in CASE_SCALARS[label]}
        limiting = max(per, key=per.get)
        lo68, hi68 = strain_interval(per[limiting], laws[limiting]["dof"])
        pred = {"strain": per[limiting], "limiting": limiting, "strain_lo68": lo68, "strain_hi68": hi68,
                "seconds_per_strain": float("nan")}
        pilot_arg = list(pilots)
    limit = 4.0 * pred["strain"]
    t0 = time.perf_counter()
    res = run_scene(scene(n, phi, rate, seed + 100, observables, limit, checkpoint),
                    os.path.join(work, f"target_{label}_{target}"), progress=False, target_error=target,
                    pilot=pilot_arg if rule == "pooled" else None)
    wall = time.perf_counter() - t0
    prov, obs = res["provenance"], res["observables"]
    stopped = prov["production_steps_done"] * 0.1 * rate
    rel = {k: obs[f"{k}_err"] / abs(obs[k]) for k in obs
           if f"{k}_err" in obs and f"{k}_n_eff" in obs and np.isfinite(obs.get(f"{k}_err", np.nan))}
    worst = max(rel, key=rel.get)
    pooled = prov.get("target_pooled_rel_err") or {}
    # the pooled stop requires the run's own errors at the target too since this session's fix;
    # older JSON rows with rule "pooled" are the pooled law alone
    return {"case": label, "target": target, "pilot_strain": pilot_strain,
            "rule": "pooled_and_own" if rule == "pooled" else rule,
            "pilots": 1 if pilots is None else len(pilots),
            "predicted_strain": pred["strain"], "limiting": pred["limiting"],
            "pilot_dof": laws.get(pred["limiting"], {}).get("dof", float("nan")),
            "predicted_lo68": pred["strain_lo68"], "predicted_hi68": pred["strain_hi68"],
            "pooled_rel_err": pooled.get(pred["limiting"], float("nan")),
            "predicted_wall_s": pred["strain"] * pred["seconds_per_strain"],
            "stopped_strain": stopped, "stop_over_predicted": stopped / pred["strain"],
            "within_20pct": bool(abs(stopped / pred["strain"] - 1) <= 0.2),
            "target_reached": bool(prov["target_reached"]), "worst": worst, "worst_rel_err": rel[worst],
            "errors_at_target": bool(all(v <= target for v in rel.values())),
            # the stop's own quantity: the law pooled over pilot and run (pooled rule only)
            "pooled_at_target": bool(pooled) and bool(all(v <= target for v in pooled.values())),
            "stopped_by": "target" if prov["target_reached"] else "production_strain",
            "wall_s": round(wall, 1), "rel_errors": rel}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 64, one case (seconds)")
    ap.add_argument("--seeds", type=int, default=4, help="independent pilot/target pairs per case (default 4)")
    ap.add_argument("--first-seed", type=int, default=0, help="seed of the first pilot (default 0; targets +100)")
    ap.add_argument("--pilot", type=float, default=None, help="pilot production strain (default 8; quick 2)")
    ap.add_argument("--cases", nargs="*", default=None, help="case labels to run (default all)")
    ap.add_argument("--targets", nargs="*", type=float, default=None,
                    help="target relative errors, replacing each chosen case's own")
    ap.add_argument("--pilots", type=int, default=1,
                    help="pilots per case (seeds 1000 on), pooled: every target run of the case uses them all "
                         "(default 1: one pilot per target run, seed = the target's - 100)")
    ap.add_argument("--rule", choices=("pooled", "own"), default="pooled",
                    help="stop on the law pooled over pilot and run (default), or on the run's own current "
                         "and smoothed errors (the rule without a pilot)")
    args = ap.parse_args(argv)
    n, phi, rate = (64, 0.84, 5e-2) if args.quick else (1024, 0.84, 1e-2)
    cases = CASES_QUICK if args.quick else CASES_FULL
    pilot, checkpoint = (2.0, 0.5) if args.quick else (8.0, 1.0)
    if args.pilot is not None:
        pilot = args.pilot
    if args.cases is not None:
        cases = [c for c in cases if c[0] in args.cases]
    if args.targets is not None:
        cases = list({(label, obs, t): None for label, obs, _ in cases for t in args.targets})
    seeds = 1 if args.quick else args.seeds
    t0 = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory() as work:
        for label, observables, target in cases:
            pilots = None
            if args.pilots > 1:
                pilots = [os.path.join(work, f"pilot{k}_{label}_{target}") for k in range(args.pilots)]
                for k, folder in enumerate(pilots):
                    run_scene(scene(n, phi, rate, 1000 + k, observables, pilot, pilot), folder, progress=False)
            for s in range(args.first_seed, args.first_seed + seeds):
                rows.append(dict(check(n, phi, rate, label, observables, target, pilot, checkpoint,
                                       os.path.join(work, f"s{s}"), seed=s, rule=args.rule, pilots=pilots),
                                 seed=s))
    keys = ["case", "rule", "target", "seed", "pilots", "pilot_strain", "pilot_dof", "predicted_strain", "predicted_lo68",
            "predicted_hi68", "limiting", "stopped_strain", "stop_over_predicted", "within_20pct", "stopped_by",
            "worst", "worst_rel_err", "errors_at_target", "pooled_rel_err", "pooled_at_target", "wall_s"]
    print(f"N = {n}, phi = {phi}, rate = {rate}, dt 0.1, warm-up 2, pilot production strain {pilot}, "
          f"checkpoints every {checkpoint} strain\n")
    print("| " + " | ".join(keys) + " |\n|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join(f"{r[k]:.3g}" if isinstance(r[k], float) else str(r[k]) for k in keys) + " |")
    ratios = np.array([r["stop_over_predicted"] for r in rows])
    summary = {"rows": len(rows), "within_20pct": int(sum(r["within_20pct"] for r in rows)),
               "errors_at_target": int(sum(r["errors_at_target"] for r in rows)),
               "pooled_at_target": int(sum(r["pooled_at_target"] for r in rows)),
               "stopped_by_target": int(sum(r["target_reached"] for r in rows)),
               "median_ratio": float(np.median(ratios)), "rms_log_ratio": float(np.sqrt(np.mean(np.log(ratios) ** 2)))}
    print(f"\nwithin 20 %: {summary['within_20pct']} of {len(rows)}; errors at target: "
          f"{summary['errors_at_target']}; median stop/predicted {summary['median_ratio']:.3g}")
    print(json.dumps({"benchmark": "check_target_error", "n": n, "phi": phi, "rate": rate, "summary": summary,
                      "wall_s": round(time.perf_counter() - t0, 1), "rows": rows}))


if __name__ == "__main__":
    main()
