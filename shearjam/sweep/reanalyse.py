"""Re-derive a finished sweep's scalars from its committed series with the current analysis.

A scene's ``result.json`` holds the scalars its run computed, with the
analysis code of that day.  When the analysis changes, the steps that work
on the stored series can be redone without rerunning the simulation:

``D_over_rate`` (and its window)
    the weighted mean of Delta^2 / (2 gamma) over the lags of ``msd.csv`` in
    the window 1 <= gamma <= ``max_msd_strain``, lags capped at a quarter of
    the steady run, equal weight per unit log strain (the value rule of
    :class:`~shearjam.analysis.TransverseMSD`);
``xi``, ``xi_at_half_box``, ``xi_significant``
    the minimum of C(x)/C(0) of ``corr.csv`` located as
    :class:`~shearjam.analysis.VelocityCorrelation` locates it, and the flags
    of :class:`~shearjam.analysis.correlation.VelocityCorrelationResult`.

What needs the time blocks of the run, which are not stored, cannot be
redone and is kept from the run, marked as such in the provenance: the
errors ``D_over_rate_err`` and ``xi_err`` (blocking / jackknife over time
blocks), and everything that needs ``stress.csv`` when that file is not in
the folder (``pressure``, ``shear_stress`` and their errors), and the mobile
fraction (it needs the per-frame counts).

``python -m shearjam.sweep.reanalyse DIR`` rewrites each scene's
``result.json`` (the previous values under ``provenance.reanalysis.previous``)
and ``DIR/results.csv``, and prints one line per changed value.
"""

import datetime
import os
import sys

import numpy as np
import pandas as pd

from .._atomic import atomic_write_csv, atomic_write_json
from .._provenance import code_revision
from ..analysis.msd import lags_in_window, log_strain_weights
from ..errors import InputError
from .folder import RESULT_FILE, RESULTS_FILE, collect_results, file_checksums, load_result

__all__ = ["msd_value", "xi_from_correlation", "reanalyse_scene", "reanalyse_sweep", "RECOMPUTED"]

#: scalars re-derived from the series
RECOMPUTED = ("D_over_rate", "D_over_rate_window_lo", "D_over_rate_window_hi", "D_over_rate_window_capped",
              "xi", "xi_at_half_box", "xi_significant")
#: scalars that need the run's time blocks (never stored): kept from the run
NEED_BLOCKS = ("D_over_rate_err", "xi_err", "mobile_fraction", "mobile_fraction_err", "mean_cluster_size")
#: scalars computed from stress.csv
FROM_STRESS = ("pressure", "pressure_err", "shear_stress", "shear_stress_err")
#: the TransverseMSD default: the window's longest lag is at most 1/MIN_BLOCKS of the steady run
MIN_BLOCKS = 4


def msd_value(msd, max_strain=100.0, min_blocks=MIN_BLOCKS):
    """D/rate from a stored MSD table (``msd.csv``), by the current estimator's value rule.

    Parameters
    ----------
    msd : pandas.DataFrame
        Columns ``strain``, ``lag_frames``, ``msd`` (d0^2), ``n_origins``;
        the lag of one frame must be present (its origins count the steady
        frames).
    max_strain : float
        Upper end of the window 1 <= gamma <= max_strain.
    min_blocks : int
        Lags of at most 1/min_blocks of the steady run are used.

    Returns
    -------
    dict
        ``D_over_rate`` (d0^2), ``D_over_rate_window_lo``/``_hi`` (strain),
        ``D_over_rate_window_capped``.
    """
    frames = msd["lag_frames"].to_numpy(float)
    strain = msd["strain"].to_numpy(float)
    first = np.flatnonzero(frames == 1)
    if not first.size:
        raise InputError("the MSD table has no lag of one frame: cannot count the steady frames")
    n_frames = int(msd["n_origins"].to_numpy()[first[0]]) + 1
    spacing = float(strain[first[0]])
    cand, capped = lags_in_window(strain, frames, True, (1.0, float(max_strain)), n_frames, min_blocks,
                                  spacing)
    nan = float("nan")
    if not cand.size:
        return {"D_over_rate": nan, "D_over_rate_window_lo": nan, "D_over_rate_window_hi": nan,
                "D_over_rate_window_capped": capped}
    g = strain[cand]
    w = log_strain_weights(g)
    ratio = msd["msd"].to_numpy(float)[cand] / (2.0 * g)
    return {"D_over_rate": float(np.dot(w, ratio)), "D_over_rate_window_lo": float(g[0]),
            "D_over_rate_window_hi": float(g[-1]), "D_over_rate_window_capped": capped}


def xi_from_correlation(corr, box_length, xi_err=float("nan")):
    """xi and its flags from a stored C(x) table (``corr.csv``), as the current analysis finds them.

    Parameters
    ----------
    corr : pandas.DataFrame
        Columns ``x`` (d0), ``C``, ``C_norm``, ``C_norm_err``.
    box_length : float
        Box side L (d0).
    xi_err : float
        The run's error of xi (kept: it needs the time blocks).

    Returns
    -------
    dict
        ``xi`` (d0), ``xi_at_half_box``, ``xi_significant``.
    """
    # the analysis' own minimum finder and flags, so the rule is never written twice
    from ..analysis.correlation import VelocityCorrelationResult, _minimum
    x = corr["x"].to_numpy(float)
    c = corr["C_norm"].to_numpy(float)
    xi = _minimum(c, x)
    res = VelocityCorrelationResult(corr, xi=xi, xi_err=xi_err, half_box=box_length / 2, n_frames=0,
                                    n_blocks=0)
    return {"xi": float(xi), "xi_at_half_box": res.xi_at_half_box, "xi_significant": res.xi_significant}


def reanalyse_scene(folder, revision=None, write=True):
    """Re-derive one finished scene's scalars from its series (see the module notes).

    Parameters
    ----------
    folder : str
        A finished scene folder (``result.json``, ``scene.toml``, ``msd.csv``, ``corr.csv``).
    revision : str, optional
        The analysis revision recorded (default: the git commit of this checkout).
    write : bool
        Rewrite ``result.json`` (atomically).

    Returns
    -------
    dict
        The new result (same layout as ``result.json``).
    """
    result = load_result(folder, verify=False)
    if result is None:
        raise InputError(f"{folder} holds no {RESULT_FILE}: not a finished scene")
    obs = dict(result["observables"])
    prov = dict(result["provenance"])
    scene = result["scene"]
    previous = dict(prov.get("reanalysis", {}).get("previous", {}))
    new = {}
    msd_path = os.path.join(folder, "msd.csv")
    if os.path.exists(msd_path):
        new.update(msd_value(pd.read_csv(msd_path), max_strain=scene.get("max_msd_strain", 100.0)))
    corr_path = os.path.join(folder, "corr.csv")
    if os.path.exists(corr_path):
        new.update(xi_from_correlation(pd.read_csv(corr_path), obs["L"], obs.get("xi_err", float("nan"))))
    for key, value in new.items():
        if key not in previous:  # the run's value, kept across repeated reanalyses
            previous[key] = obs.get(key)
    obs.update(new)
    present = [name for name in prov.get("series", []) if os.path.isfile(os.path.join(folder, name))]
    missing = [name for name in prov.get("series", []) if name not in present]
    missing += [name for name in prov.get("series_not_committed", []) if name not in missing]
    kept = [k for k in NEED_BLOCKS if k in obs]
    if "stress.csv" in missing:
        kept += [k for k in FROM_STRESS if k in obs]
    prov.update(series=present, checksums=file_checksums(folder, present), analysis_revision=revision
                or code_revision(), reanalysed=sorted(new), kept_from_run=kept)
    if missing:
        prov["series_not_committed"] = missing
    prov["reanalysis"] = {
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "recomputed_from": [n for n in ("msd.csv", "corr.csv") if n in present],
        "kept_because": {"D_over_rate_err, xi_err, mobile_fraction": "need the run's time blocks, not stored",
                         **({"pressure, shear_stress and errors": "stress.csv not committed"}
                            if "stress.csv" in missing else {})},
        "previous": previous}
    out = {**result, "observables": obs, "provenance": prov}
    if write:
        atomic_write_json(os.path.join(folder, RESULT_FILE), out)
    return out


def reanalyse_sweep(sweep_dir, revision=None, write=True):
    """Reanalyse every finished scene of a sweep folder; return a table of the changes.

    Returns
    -------
    pandas.DataFrame
        One row per (scene, scalar) whose value changed: ``scene``,
        ``scalar``, ``before``, ``after``.  With ``write``, each
        ``result.json`` and ``sweep_dir/results.csv`` are rewritten.
    """
    revision = revision or code_revision()
    rows = []
    names = sorted(d for d in os.listdir(sweep_dir) if os.path.isfile(os.path.join(sweep_dir, d, RESULT_FILE)))
    if not names:
        raise InputError(f"{sweep_dir} holds no finished scene folder")
    for name in names:
        folder = os.path.join(sweep_dir, name)
        before = load_result(folder, verify=False)["observables"]
        after = reanalyse_scene(folder, revision=revision, write=write)["observables"]
        for key in RECOMPUTED:
            old, new = before.get(key), after.get(key)
            # rounding of a sum in another order is not a change
            same = old == new or (isinstance(old, float) and isinstance(new, float)
                                  and np.isclose(old, new, rtol=1e-12, atol=0, equal_nan=True))
            if not same:
                rows.append({"scene": name, "scalar": key, "before": old, "after": new})
    if write:
        table = collect_results(sweep_dir, write=False)
        keys = [k for k in ("phi", "rate", "seed") if k in table]
        atomic_write_csv(os.path.join(sweep_dir, RESULTS_FILE), table.sort_values(keys, kind="stable"))
    return pd.DataFrame(rows, columns=["scene", "scalar", "before", "after"])


def main(argv=None):
    """``python -m shearjam.sweep.reanalyse DIR [--dry-run]``."""
    import argparse
    parser = argparse.ArgumentParser(prog="python -m shearjam.sweep.reanalyse", description=__doc__.split("\n")[0])
    parser.add_argument("sweep_dir")
    parser.add_argument("--dry-run", action="store_true", help="print the changes, write nothing")
    args = parser.parse_args(argv)
    try:
        changes = reanalyse_sweep(args.sweep_dir, write=not args.dry_run)
    except (InputError, OSError) as exc:
        print(f"shearjam reanalyse: error: {exc}", file=sys.stderr)
        return 2
    with pd.option_context("display.max_rows", None, "display.width", 200):
        print(changes.to_string(index=False))
    print(f"{changes.scene.nunique()} scene(s) changed, {len(changes)} value(s)"
          + (" (dry run: nothing written)" if args.dry_run else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
