"""Seed-to-seed scatter against the reported per-run error, on our simulator at N = 1024.

For each (phi, rate), ``--seeds`` independent scenes (own packing, own
seed) are run with the same settings; for D/rate, xi, p and sigma the
standard deviation of the estimates over the seeds is compared with the mean
error the runs report (``ratio = scatter / mean_err``; 1 = calibrated).

How well 8 seeds can tell: the scatter of 8 values is itself uncertain by
about 27 % (its square is sigma^2 chi^2_7 / 7), so a perfectly calibrated
error gives a ratio inside [1/1.3, 1.3] in only ~66 % of rows; each row's 68 %
interval of the ratio (from chi^2_7) is printed with it.  Pooling the four
(phi, rate) rows of one observable, ``sum (v_i - mean)^2 / mean_err^2`` is
chi^2 with 28 degrees of freedom: ``pooled_ratio`` is known to about 13 %.

    python benchmarks/calibrate_on_simulator.py                  # ~5 CPU-minutes
    python benchmarks/calibrate_on_simulator.py --quick          # seconds (N = 64, 3 seeds)
    python benchmarks/calibrate_on_simulator.py --out docs/errors/simulator.json
    python benchmarks/calibrate_on_simulator.py --warmup-strain 330 10    # steady state at rate 1e-2

The warm-up matters for xi at rate 1e-2: seeds started from fresh packings
agree better over their first 160-320 strain than their errors say (ratio
0.61 and 0.47 there, 24 and 16 seeds), while later windows and whole 640-strain
runs agree with them (docs/errors.md, section 2b): ``--warmup-strain``
(one per rate, in the order of ``--rates``) measures the steady state.

Prints a markdown table per observable pooled and per row, then a JSON object
as the last line (also written to ``--out``).
"""

import argparse
import json
import os
import pickle
import sys
import tempfile
import time

import numpy as np
from scipy import stats

from shearjam.simulate import OverdampedShear
from shearjam.sweep import runner
from shearjam.sweep.runner import run_scene
from shearjam.sweep.scene import Scene

SCALARS = ("D_over_rate", "xi", "pressure", "shear_stress")

FULL = dict(n=1024, seeds=8, phis=(0.80, 0.88), rates=(1e-2, 1e-3),
            warmup_strain={1e-2: 10.0, 1e-3: 10.0}, production_strain={1e-2: 160.0, 1e-3: 20.0})
QUICK = dict(n=64, seeds=3, phis=(0.88,), rates=(5e-2,),
             warmup_strain={5e-2: 1.0}, production_strain={5e-2: 4.0})


def scene(n, phi, rate, seed, warmup_strain, production_strain):
    """The scene of one seed (dt 0.1, the paper's, and the library's default samplings)."""
    return Scene(n=n, phi=phi, rate=rate, seed=seed, dt=0.1, warmup_strain=warmup_strain,
                 production_strain=production_strain, observables=("msd", "corr", "stress"),
                 relax_steps=2000, checkpoint_strain=production_strain)


def ratio_interval(ratio, dof, level=0.68):
    """Interval of the true scatter/error ratio given a measured one with ``dof`` degrees of freedom."""
    lo, hi = stats.chi2.ppf([0.5 + 0.5 * level, 0.5 - 0.5 * level], dof)
    return float(ratio * np.sqrt(dof / lo)), float(ratio * np.sqrt(dof / hi))


def run_keeping_accumulators(sc):
    """Run ``sc`` as the scene runner does (warm-up, then production sampled) and return its accumulators.

    No files: the accumulators themselves are what ``--store`` keeps, so that
    the same runs can be analysed again by later estimators.
    """
    state = runner._initial_state(sc)
    driver = OverdampedShear.from_state_dict(state["driver"])
    for steps, accumulators in ((sc.warmup_steps, None), (sc.production_steps, runner.make_accumulators(sc))):
        if accumulators is not None:
            runner._sample(driver, sc, accumulators)
        done = 0
        while done < steps:
            block = min(runner._block_steps(sc), steps - done)
            driver.run(block)
            done += block
    return accumulators


def scalars_of(accumulators):
    """The scene's observables from its accumulators, as the runner writes them to result.json."""
    out = {}
    for acc in accumulators.values():
        for key, value in acc.result().scalars().items():
            out[key] = float(value)
    return out


def run_point(cfg, phi, rate, work, store=None):
    """Scalars of every seed at one (phi, rate): list of dicts (observables and wall seconds).

    With ``store`` (a folder), each seed's accumulators are pickled there and
    a seed already stored is not run again but analysed with the current
    estimators (a campaign can be resumed, split over processes, and re-analysed).
    """
    runs = []
    for seed in range(cfg["first_seed"], cfg["first_seed"] + cfg["seeds"]):
        sc = scene(cfg["n"], phi, rate, seed, cfg["warmup_strain"][rate], cfg["production_strain"][rate])
        if store is None:
            res = run_scene(sc, os.path.join(work, f"{sc.name}"), progress=False)
            runs.append(dict(res["observables"], wall_s=res["provenance"]["wall_s"], seed=seed))
            continue
        path = os.path.join(store, f"{sc.name}.pkl")
        if os.path.exists(path):
            with open(path, "rb") as fh:
                kept = pickle.load(fh)
        elif cfg.get("analyse_only"):
            continue
        else:
            t0 = time.perf_counter()
            kept = {"accumulators": run_keeping_accumulators(sc)}
            kept["wall_s"] = time.perf_counter() - t0
            with open(path + ".tmp", "wb") as fh:
                pickle.dump(kept, fh)
            os.replace(path + ".tmp", path)
        runs.append(dict(scalars_of(kept["accumulators"]), wall_s=kept["wall_s"], seed=seed))
    return runs


def summarise(runs, phi, rate):
    rows = []
    for name in SCALARS:
        v = np.array([r.get(name, np.nan) for r in runs], float)
        e = np.array([r.get(f"{name}_err", np.nan) for r in runs], float)
        ok = np.isfinite(v) & np.isfinite(e)
        k = int(ok.sum())
        row = {"phi": phi, "rate": rate, "observable": name, "seeds": k}
        if k > 1:
            scatter = float(np.std(v[ok], ddof=1))
            mean_err = float(np.mean(e[ok]))
            ratio = scatter / mean_err
            lo, hi = ratio_interval(ratio, k - 1)
            row.update(mean=float(np.mean(v[ok])), scatter=scatter, mean_err=mean_err,
                       ratio=ratio, ratio_lo68=lo, ratio_hi68=hi,
                       chi2=float(np.sum((v[ok] - v[ok].mean()) ** 2) / mean_err ** 2), dof=k - 1,
                       within_1_3=bool(1 / 1.3 <= ratio <= 1.3),
                       # one run with an ill-defined value (a flat xi minimum) can dominate the mean error
                       ratio_median_err=scatter / float(np.median(e[ok])),
                       values=[float(x) for x in v], errors=[float(x) for x in e])
        rows.append(row)
    return rows


def pooled(rows):
    out = []
    for name in SCALARS:
        mine = [r for r in rows if r["observable"] == name and "chi2" in r]
        if not mine:
            continue
        chi2, dof = sum(r["chi2"] for r in mine), sum(r["dof"] for r in mine)
        ratio = float(np.sqrt(chi2 / dof))
        lo, hi = ratio_interval(ratio, dof)
        out.append({"observable": name, "rows": len(mine), "dof": dof, "pooled_ratio": ratio,
                    "ratio_lo68": lo, "ratio_hi68": hi,
                    "rows_within_1_3": sum(r["within_1_3"] for r in mine)})
    return out


def _md(rows, keys):
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        cells = []
        for k in keys:
            x = r.get(k, "")
            cells.append(f"{x:.3g}" if isinstance(x, float) else str(x))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 64, 3 seeds, one state point (seconds)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per state point (default 8)")
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first_seed .. first_seed + seeds - 1")
    ap.add_argument("--groups", type=int, default=1,
                    help="also report the seeds split, in seed order, into this many equal groups (rows per group)")
    ap.add_argument("--store", default=None,
                    help="folder keeping each run's accumulators: stored runs are re-analysed, not re-run")
    ap.add_argument("--analyse-only", action="store_true",
                    help="with --store: analyse the stored runs only, run nothing")
    ap.add_argument("--out", default=None, help="also write the JSON object to this file")
    ap.add_argument("--phis", type=float, nargs="*", default=None, help="state points' phi (default 0.80 0.88)")
    ap.add_argument("--rates", type=float, nargs="*", default=None, help="rates (default 1e-2 1e-3)")
    ap.add_argument("--warmup-strain", type=float, nargs="*", default=None,
                    help="warm-up strain per rate, in the order of --rates (default 10 for each)")
    ap.add_argument("--production-strain", type=float, nargs="*", default=None,
                    help="production strain per rate, in the order of --rates (default 160 at 1e-2, 20 at 1e-3)")
    args = ap.parse_args(argv)
    cfg = dict(QUICK if args.quick else FULL)
    for key in ("phis", "rates"):
        if getattr(args, key) is not None:
            cfg[key] = tuple(getattr(args, key))
    if args.seeds is not None:
        cfg["seeds"] = args.seeds
    cfg["first_seed"] = args.first_seed
    cfg["analyse_only"] = bool(args.analyse_only)
    if args.store:
        os.makedirs(args.store, exist_ok=True)
    for key in ("warmup_strain", "production_strain"):
        given = getattr(args, key)
        if given is not None:
            if len(given) != len(cfg["rates"]):
                print(f"calibrate_on_simulator: --{key.replace('_', '-')} wants one value per rate "
                      f"({len(cfg['rates'])}), got {len(given)}", file=sys.stderr)
                return 2
            cfg[key] = dict(zip(cfg["rates"], given))
    t0 = time.perf_counter()
    rows, walls, group_rows = [], {}, []
    with tempfile.TemporaryDirectory() as work:
        for phi in cfg["phis"]:
            for rate in cfg["rates"]:
                t1 = time.perf_counter()
                runs = run_point(cfg, phi, rate, work, args.store)
                walls[f"{phi}_{rate}"] = round(time.perf_counter() - t1, 1)
                rows += summarise(runs, phi, rate)
                size = len(runs) // args.groups
                if args.groups > 1 and size > 1:
                    for g in range(args.groups):
                        part = summarise(runs[g * size:(g + 1) * size], phi, rate)
                        group_rows += [dict(r, group=g, first_seed=runs[g * size]["seed"]) for r in part]
                print(f"# phi {phi} rate {rate}: {walls[f'{phi}_{rate}']} s", file=sys.stderr)
    pool = pooled(rows)
    print(f"N = {cfg['n']}, {cfg['seeds']} seeds per (phi, rate), dt 0.1; warm-up / production strain "
          f"per rate: {cfg['warmup_strain']} / {cfg['production_strain']}\n")
    print(_md(pool, ["observable", "rows", "dof", "pooled_ratio", "ratio_lo68", "ratio_hi68", "rows_within_1_3"]))
    print()
    print(_md(rows, ["phi", "rate", "observable", "seeds", "mean", "scatter", "mean_err", "ratio",
                     "ratio_lo68", "ratio_hi68", "within_1_3"]))
    if group_rows:
        print(f"\nThe same seeds in {args.groups} groups (in seed order):\n")
        print(_md(group_rows, ["phi", "rate", "observable", "group", "first_seed", "seeds", "scatter",
                               "mean_err", "ratio", "ratio_lo68", "ratio_hi68", "within_1_3"]))
    result = {"benchmark": "calibrate_on_simulator", "config": {k: (v if not isinstance(v, dict) else
                                                                   {str(a): b for a, b in v.items()})
                                                               for k, v in cfg.items()},
              "wall_s": round(time.perf_counter() - t0, 1), "point_wall_s": walls,
              "pooled": pool, "rows": rows, "group_rows": group_rows}
    line = json.dumps(result)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(line + "\n")
    print(line)


if __name__ == "__main__":
    sys.exit(main())
