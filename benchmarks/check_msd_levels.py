"""Are the steps of the multiple-level MSD at level boundaries noise or bias?

Level ``l`` of :class:`~shearjam.analysis.TransverseMSD` averages the squared
displacement over the origins on a grid of ``m**l`` frames, with sampled (not
averaged) positions, so it should be an unbiased estimate of the all-origins
MSD; its lags share their origins, so a level fluctuates as a whole and one
run's curve shows steps where a level begins.  This script checks both on
random walks (``a = 0``) and persistent walks (AR(1) velocities ``v' = a v +
noise``, ``a = 0.9``: correlation time 10 frames):

1. on one trajectory, the accumulator equals the grid-origins estimator
   computed here directly (so the many-seed statistics can use the latter);
2. over many seeds, the mean of ``level / exact - 1`` (exact: the all-origins
   MSD of the same trajectory) with its standard error, per lag: a bias shows
   as a mean many standard errors from zero; ``sd`` is the scatter of one run.

The last line of stdout is one JSON object with all figures.

Usage::

    python benchmarks/check_msd_levels.py            # m = 4 and 16, 1000 seeds (about 30 s)
    python benchmarks/check_msd_levels.py --quick    # 100 seeds
"""

import argparse
import json

import numpy as np
from scipy.signal import lfilter

from shearjam.analysis import TransverseMSD
from shearjam.frame import Frame


def persistent_walk(rng, n_frames, n_particles, a):
    """Positions (n_frames, n_particles) of walks with stationary AR(1) unit-noise velocities."""
    noise = rng.normal(0.0, 1.0, (n_frames, n_particles))
    noise[0] /= np.sqrt(1.0 - a * a)                    # start in the stationary state
    v = lfilter([1.0], [1.0, -a], noise, axis=0)
    return np.concatenate([np.zeros((1, n_particles)), np.cumsum(v[:-1], axis=0)])


def level_of(lag, m):
    level = 0
    while lag % m ** (level + 1) == 0 and lag // m ** (level + 1) >= 1:
        level += 1
    return level


def grid_msd(y, lag, m):
    """The estimator of the level holding ``lag``: all origins on its grid of ``m**l`` frames."""
    stride = m ** level_of(lag, m)
    ys = y[::stride]
    j = lag // stride
    return float(np.mean((ys[j:] - ys[:-j]) ** 2))


def exact_msd(y, lag):
    return float(np.mean((y[lag:] - y[:-lag]) ** 2))


def accumulator_msd(y, m):
    acc = TransverseMSD(discard_strain=0.0, lags_per_level=m, window=(0.01, 1e9))
    n = y.shape[1]
    for k in range(y.shape[0]):
        acc.update(Frame(positions=np.zeros((n, 2)), box=(10.0, 10.0, 0.0), strain=0.01 * k,
                         nonaffine_displacement=np.column_stack([np.zeros(n), y[k]])))
    table = acc.result().msd
    return dict(zip(table["lag_frames"].tolist(), table["msd"].tolist()))


def check(m, n_frames, n_particles, seeds, a):
    lags = sorted({j * m ** l for l in range(1, 8) for j in (1, 2, m - 1)
                   if j * m ** l <= n_frames // 3})
    y = persistent_walk(np.random.default_rng(10 ** 6), n_frames, n_particles, a)
    ours = accumulator_msd(y, m)
    identity = max(abs(ours[lag] / grid_msd(y, lag, m) - 1.0) for lag in lags)
    rel = np.empty((seeds, len(lags)))
    for s in range(seeds):
        y = persistent_walk(np.random.default_rng(s), n_frames, n_particles, a)
        rel[s] = [grid_msd(y, lag, m) / exact_msd(y, lag) - 1.0 for lag in lags]
    mean, sd = rel.mean(0), rel.std(0, ddof=1)
    se = sd / np.sqrt(seeds)
    rows = [dict(lag=lag, level=level_of(lag, m), mean=float(mu), se=float(e), sd=float(d),
                 z=float(mu / e)) for lag, mu, e, d in zip(lags, mean, se, sd)]
    return dict(m=m, n_frames=n_frames, n_particles=n_particles, seeds=seeds, a=a,
                accumulator_vs_grid_estimator=identity, lags=rows)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    seeds = 100 if args.quick else 1000
    cases = [(4, 4096), (16, 12288)]
    out = []
    for m, n_frames in cases:
        for a in (0.0, 0.9):
            res = check(m, n_frames, 8, seeds, a)
            out.append(res)
            print(f"m={m} frames={n_frames} N=8 a={a} seeds={seeds}: accumulator = grid estimator "
                  f"to {res['accumulator_vs_grid_estimator']:.1e}")
            print(f"  {'lag':>6} {'level':>5} {'mean(level/exact-1)':>20} {'se':>8} {'z':>6} "
                  f"{'sd (one run)':>12}")
            for r in res["lags"]:
                print(f"  {r['lag']:6d} {r['level']:5d} {r['mean']:+20.5f} {r['se']:8.5f} "
                      f"{r['z']:+6.2f} {r['sd']:12.4f}")
    worst = max(abs(r["z"]) for res in out for r in res["lags"])
    print(f"largest |z| over all lags: {worst:.2f}")
    print(json.dumps({"cases": out, "max_abs_z": worst}))


if __name__ == "__main__":
    main()
