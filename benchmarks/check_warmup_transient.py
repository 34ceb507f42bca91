"""How long does a sheared packing remember its start?  p and sigma against strain from a relaxed start.

A scene starts from a relaxed random packing and discards ``warmup_strain``
(1 in the reference data and in the paper, which analyses "shear strain
larger than unity") before it measures.  This script shears several seeds of
the same state point from such a start to a long strain and prints the mean
pressure and shear stress in strain windows (log-spaced), averaged over
seeds, with the seed-to-seed standard error, and, against the plateau (the
mean over the last window), the relative bias a scene would carry if it
measured from strain 1 over the reference data's production strain.

It also prints the layering order parameter (:func:`layering`) at the end
of each window: where p and sigma decay, the disks order into layers
parallel to the flow (shear-induced layering), which slide over each other
at lower stress.

The transient is physical, not a property of this code: LAMMPS running the
exported deck from the same start shows the same decay (for phi 0.84, rate
0.1, N = 1024 over 4 seeds, mean p in strain 0-50 / 350-400 was 0.0397 /
0.0338 in LAMMPS and 0.0398 / 0.0337 here; see docs/errors.md).

Usage::

    python benchmarks/check_warmup_transient.py                  # about 5 CPU-minutes
    python benchmarks/check_warmup_transient.py --quick          # under a minute
    python benchmarks/check_warmup_transient.py --phi 0.84 --rates 0.1 0.01 --seeds 6

Prints a table per state point and, last, one JSON line.
"""

import argparse
import json
import time

import numpy as np

from shearjam.simulate import OverdampedShear, SoftDisks, random_packing

#: production strain of the reference data per rate (data/reference_sweep.toml)
REFERENCE_PRODUCTION = {1e-1: 30.0, 3e-2: 30.0, 1e-2: 30.0, 3e-3: 30.0, 1e-3: 20.0,
                        3e-4: 10.0, 1e-4: 10.0}


def relaxed(n, phi, seed):
    atoms = random_packing(n, phi, seed=seed)
    atoms.calc = SoftDisks()
    OverdampedShear(atoms, 0.0, dt=0.1).run(1000)
    atoms.info["shear_strain"] = 0.0
    return atoms


def layering(atoms):
    """Layers parallel to the flow: max over n of S(k = 2 pi n / Ly along y) / N.

    About 1/N for a liquid; O(1) when the disks sit in flat layers that slide
    over each other (shear-induced layering, spacing about d0).
    """
    y = atoms.get_positions()[:, 1]
    ly = atoms.cell.array[1, 1]
    ky = 2 * np.pi * np.arange(1, int(ly / 0.5)) / ly
    s_of_k = np.abs(np.exp(1j * np.outer(ky, y)).sum(axis=1)) ** 2 / len(atoms)
    return float(s_of_k.max() / len(atoms))


def stress_against_strain(start, rate, dt, strain, sample_strain, layer_strains=()):
    """p and sigma sampled every ``sample_strain`` inside the compiled loop, from strain 0.

    Also returns :func:`layering` at each strain of ``layer_strains``.
    """
    atoms = start.copy()
    atoms.calc = SoftDisks()
    dyn = OverdampedShear(atoms, rate, dt=dt)
    p, s, g = [], [], []

    def keep(batch):
        p.extend(batch.pressure)
        s.extend(batch.shear_stress)
        g.extend(batch.strain)

    dyn.record("stress", max(1, int(round(sample_strain / (rate * dt)))), keep)
    layers, done = [], 0
    for target in list(layer_strains) + [strain]:
        steps = int(round(target / (rate * dt))) - done
        if steps > 0:
            dyn.run(steps)
            done += steps
        layers.append(layering(atoms))
    dyn.flush_records()
    return np.asarray(g), np.asarray(p), np.asarray(s), np.asarray(layers[:len(layer_strains)])


def window_means(g, v, edges):
    return np.array([v[(g >= lo) & (g < hi)].mean() for lo, hi in zip(edges[:-1], edges[1:])])


def study(n, phi, rate, seeds, strain, dt):
    edges = np.unique(np.r_[0.0, 1.0, np.geomspace(2.0, strain, 8)])
    # the plateau is the last window; the windows before it show the approach
    prod = REFERENCE_PRODUCTION.get(rate, 10.0)
    pw, sw, p_ref, s_ref, lay = [], [], [], [], []
    t0 = time.perf_counter()
    for seed in seeds:
        g, p, s, layer = stress_against_strain(relaxed(n, phi, seed), rate, dt, strain,
                                               sample_strain=min(0.05, strain / 2000),
                                               layer_strains=edges[1:])
        lay.append(layer)
        pw.append(window_means(g, p, edges))
        sw.append(window_means(g, s, edges))
        ref = (g > 1.0) & (g <= 1.0 + prod)   # the reference scene's own production window
        p_ref.append(p[ref].mean())
        s_ref.append(s[ref].mean())
    pw, sw, lay = np.array(pw), np.array(sw), np.array(lay)
    k = len(seeds)
    bias = {}
    for name, windows, ref_window in (("pressure", pw, p_ref), ("shear_stress", sw, s_ref)):
        plateau = windows[:, -1]
        rel = (np.array(ref_window) - plateau) / plateau
        bias[name] = {"relative_bias": float(rel.mean()),
                      "relative_bias_err": float(rel.std(ddof=1) / np.sqrt(k)),
                      "plateau": float(plateau.mean()),
                      "plateau_err": float(plateau.std(ddof=1) / np.sqrt(k))}
    wall = time.perf_counter() - t0
    return {"n": n, "phi": phi, "rate": rate, "dt": dt, "seeds": list(seeds), "strain": strain,
            "window_edges": edges.tolist(),
            "pressure": pw.mean(0).tolist(), "pressure_err": (pw.std(0, ddof=1) / np.sqrt(k)).tolist(),
            "shear_stress": sw.mean(0).tolist(),
            "shear_stress_err": (sw.std(0, ddof=1) / np.sqrt(k)).tolist(),
            "layering_at_window_end": lay.mean(0).tolist(),
            "reference_window": [1.0, 1.0 + prod], "bias": bias, "wall_s": wall}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1024)
    ap.add_argument("--phi", type=float, nargs="+", default=[0.80, 0.84, 0.88])
    ap.add_argument("--rates", type=float, nargs="+", default=[0.1, 0.01])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--strain", type=float, default=None,
                    help="strain of each run (default 200 at rate >= 0.1, 100 below)")
    ap.add_argument("--dt", type=float, default=0.1)
    ap.add_argument("--quick", action="store_true", help="N = 256, 3 seeds, strain 60")
    args = ap.parse_args(argv)
    if args.quick:
        args.n, args.seeds, args.strain, args.phi, args.rates = 256, 3, 60.0, [0.84], [0.1]
    rows = []
    for phi in args.phi:
        for rate in args.rates:
            strain = args.strain or (200.0 if rate >= 0.1 else 100.0)
            r = study(args.n, phi, rate, range(1, args.seeds + 1), strain, args.dt)
            rows.append(r)
            print(f"N={r['n']} phi={phi} rate={rate:g} ({args.seeds} seeds, {r['wall_s']:.0f} s)")
            e = r["window_edges"]
            for i in range(len(e) - 1):
                print(f"  strain {e[i]:7.1f}-{e[i + 1]:<7.1f} p {r['pressure'][i]:.5f} "
                      f"+- {r['pressure_err'][i]:.5f}   sigma {r['shear_stress'][i]:.5f} "
                      f"+- {r['shear_stress_err'][i]:.5f}   layering {r['layering_at_window_end'][i]:.3f}")
            for name, b in r["bias"].items():
                print(f"  {name}: strain {r['reference_window'][0]:g}-{r['reference_window'][1]:g} "
                      f"against the last window: {100 * b['relative_bias']:+.1f} "
                      f"+- {100 * b['relative_bias_err']:.1f} %")
    print(json.dumps({"rows": rows}))


if __name__ == "__main__":
    main()
