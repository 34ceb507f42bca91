"""Finite-size study: how xi and D/rate depend on the box side L at fixed (phi, rate).

The paper asks whether, above jamming in the quasi-static regime, the
rigid-cluster size xi and the diffusivity D/rate grow with the system size
(xi limited by L), while below jamming and in plastic flow they stop
depending on L once L/2 is well above xi.  A finite-size study is one sweep
folder per N (``DIR/N<n>/``, each with its ``results.csv`` or finished scene
folders, as ``data/finite-size`` holds them); this module joins them into one
table, fits the exponent of each observable against L per (phi, rate) and
draws the figure.

``python -m shearjam.sweep.finite_size DIR --out OUT`` writes
``OUT/finite_size.csv`` (one row per N, phi, rate: seeds combined),
``OUT/finite_size_slopes.csv`` (per phi, rate and observable: the exponent
of L and a verdict) and ``OUT/finite_size.png``, and prints the slopes.
"""

import argparse
import os
import re
import sys

import numpy as np
import pandas as pd

from ..analysis.relations import fit_line_both_errors
from ..errors import InputError
from .figures import XI_BOX_FRACTION, aggregate_seeds, assign_regime
from .folder import RESULTS_FILE, collect_results

__all__ = ["finite_size_table", "size_exponents", "finite_size_figure", "write_finite_size"]

#: observables whose L dependence is studied: (column, error column, label with units)
OBSERVABLES = (("xi", "xi_err", r"$\xi$ ($d_0$)"),
               ("D_over_rate", "D_over_rate_err", r"$D/\dot\gamma$ ($d_0^2$)"))
_N_FOLDER = re.compile(r"^N(\d+)$")


def _read_block(folder):
    """The results of one N's sweep folder: ``results.csv``, or collected from its scenes."""
    path = os.path.join(folder, RESULTS_FILE)
    if os.path.exists(path):
        table = pd.read_csv(path)
    else:
        table = collect_results(folder, write=False)
    return table


def finite_size_table(root):
    """One row per (N, phi, rate), seeds combined, from the folders ``root/N<n>/``.

    Parameters
    ----------
    root : str
        Folder with one sweep output folder per system size, named ``N<n>``.

    Returns
    -------
    pandas.DataFrame
        Columns ``n``, ``L`` (d0), ``phi``, ``rate``, ``n_seeds``, the
        observables and their one-sigma errors (combined over seeds by
        :func:`~shearjam.sweep.figures.aggregate_seeds`: the larger of the
        propagated error and the seeds' standard error), ``xi_box_limited``
        (xi above L/4) and ``regime`` (:func:`~shearjam.sweep.figures.assign_regime`).

    Raises
    ------
    shearjam.errors.InputError
        ``root`` is not a folder, holds no ``N<n>`` folder with results, or a
        table lacks the columns needed.
    """
    if not os.path.isdir(root):
        raise InputError(f"finite-size study: {root!r} is not a folder")
    blocks = []
    for name in sorted(os.listdir(root)):
        match = _N_FOLDER.match(name)
        folder = os.path.join(root, name)
        if not match or not os.path.isdir(folder):
            continue
        table = _read_block(folder)
        if table.empty:
            continue
        missing = [c for c in ("phi", "rate", "L", "xi", "D_over_rate") if c not in table]
        if missing:
            raise InputError(f"finite-size study: {folder} results lack the column(s) {', '.join(missing)}")
        n = int(match.group(1))
        if "n" in table and not (table["n"] == n).all():
            raise InputError(f"finite-size study: {folder} holds scenes with n != {n}")
        agg = aggregate_seeds(table)
        agg.insert(0, "n", n)
        blocks.append(agg)
    if not blocks:
        raise InputError(f"finite-size study: no N<n> folder with finished scenes in {root!r}")
    out = pd.concat(blocks, ignore_index=True).sort_values(["phi", "rate", "n"], ignore_index=True)
    out["xi_box_limited"] = out["xi"] > XI_BOX_FRACTION * out["L"]
    out["regime"] = assign_regime(out).to_numpy()
    return out


def size_exponents(table, min_sizes=3, significance=2.0):
    """Exponent of L of each observable at each (phi, rate): X ~ L^s, fitted in log-log.

    Parameters
    ----------
    table : pandas.DataFrame
        From :func:`finite_size_table`.
    min_sizes : int
        Fewest system sizes for a fit (fewer: NaN and a note).
    significance : float
        A slope counts as growth when ``slope > significance * slope_err``.

    Returns
    -------
    pandas.DataFrame
        One row per (phi, rate, observable): ``n_sizes``, ``L_min``, ``L_max``,
        ``slope`` and ``slope_err`` (weighted least squares of ln X against ln L;
        the error scaled by sqrt(chi2_red) when that exceeds 1, since seeds and
        sizes scatter beyond their error bars near jamming), ``chi2_red``,
        ``ratio`` and ``ratio_err`` (X at the largest L over X at the smallest),
        ``box_limited`` (how many sizes have xi > L/4), ``verdict``
        (``"grows with L"``, ``"shrinks with L"``, ``"independent of L"``) and
        ``regime``.
    """
    rows = []
    for (phi, rate), group in table.groupby(["phi", "rate"], sort=True):
        group = group.sort_values("L")
        for column, err, _ in OBSERVABLES:
            row = {"phi": phi, "rate": rate, "observable": column, "regime": group["regime"].iloc[0]}
            ok = group[np.isfinite(group[column]) & (group[column] > 0)
                       & np.isfinite(group[err]) & (group[err] > 0)]
            row.update(n_sizes=len(ok), L_min=float(group.L.min()), L_max=float(group.L.max()),
                       box_limited=int(group["xi_box_limited"].sum()) if column == "xi" else 0)
            if len(ok) < min_sizes:
                row.update(slope=np.nan, slope_err=np.nan, chi2_red=np.nan, ratio=np.nan, ratio_err=np.nan,
                           verdict=f"fewer than {min_sizes} sizes")
                rows.append(row)
                continue
            x = np.log(ok["L"].to_numpy(float))
            y = np.log(ok[column].to_numpy(float))
            sy = ok[err].to_numpy(float) / ok[column].to_numpy(float)
            a, b, cov, chi2 = fit_line_both_errors(x, y, np.zeros_like(x), sy, intercept0=float(y.mean()),
                                                   slope0=0.0)
            dof = len(ok) - 2
            chi2_red = chi2 / dof if dof > 0 else np.nan
            slope_err = float(np.sqrt(cov[1, 1]) * max(1.0, np.sqrt(chi2_red) if dof > 0 else 1.0))
            first, last = ok.iloc[0], ok.iloc[-1]
            ratio = last[column] / first[column]
            ratio_err = ratio * np.hypot(last[err] / last[column], first[err] / first[column])
            if b > significance * slope_err:
                verdict = "grows with L"
            elif b < -significance * slope_err:
                verdict = "shrinks with L"
            else:
                verdict = "independent of L"
            row.update(slope=float(b), slope_err=slope_err, chi2_red=float(chi2_red), ratio=float(ratio),
                       ratio_err=float(ratio_err), verdict=verdict)
            rows.append(row)
    return pd.DataFrame(rows)


def finite_size_figure(table):
    """xi and D/rate against L, one line per (phi, rate); xi = L/4 and L/2 marked.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from .._plotting import pyplot
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    phis = sorted(table.phi.unique())
    rates = sorted(table.rate.unique())
    cmap = plt.get_cmap("viridis")
    markers = "osD^v<>"
    L = np.array(sorted(table.L.unique()), float)
    for ax, (column, err, label) in zip(axes, OBSERVABLES):
        for i, phi in enumerate(phis):
            for j, rate in enumerate(rates):
                g = table[(table.phi == phi) & (table.rate == rate)].sort_values("L")
                if g.empty:
                    continue
                ax.errorbar(g.L, g[column], yerr=g[err], marker=markers[j % len(markers)], ms=5, capsize=2,
                            color=cmap(i / max(1, len(phis) - 1)), ls="-" if j == 0 else "--",
                            label=rf"$\phi$ = {phi:g}, $\dot\gamma$ = {rate:.0e}")
                if column == "xi":
                    box = g[g.xi_box_limited]
                    ax.plot(box.L, box[column], "x", color="k", ms=9)
        if column == "xi" and len(L):
            ax.plot(L, L / 4, "k:", lw=1, label="L/4 (box-limited above)")
            ax.plot(L, L / 2, "k-.", lw=1, label="L/2")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(r"box side $L$ ($d_0$)")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=6.5, ncol=1, loc="best")
    axes[0].set_title(r"rigid-cluster size $\xi$ against $L$ (x: $\xi > L/4$)", fontsize=9)
    axes[1].set_title(r"$D/\dot\gamma$ against $L$", fontsize=9)
    fig.tight_layout()
    return fig


def write_finite_size(root, out, dpi=130):
    """Write the table, the exponents and the figure of a finite-size study into ``out``.

    Returns
    -------
    (pandas.DataFrame, pandas.DataFrame)
        The table of :func:`finite_size_table` and the exponents of
        :func:`size_exponents`.
    """
    from .._atomic import atomic_write_csv
    table = finite_size_table(root)
    slopes = size_exponents(table)
    os.makedirs(out, exist_ok=True)
    atomic_write_csv(os.path.join(out, "finite_size.csv"), table)
    atomic_write_csv(os.path.join(out, "finite_size_slopes.csv"), slopes)
    fig = finite_size_figure(table)
    tmp = os.path.join(out, ".finite_size.png.tmp")
    fig.savefig(tmp, dpi=dpi, format="png")
    os.replace(tmp, os.path.join(out, "finite_size.png"))
    return table, slopes


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m shearjam.sweep.finite_size",
                                     description="xi and D/rate against the box side L (finite-size study)")
    parser.add_argument("root", help="folder with one sweep output folder per size, named N<n>")
    parser.add_argument("--out", required=True, help="folder for finite_size.csv, _slopes.csv and .png")
    args = parser.parse_args(argv)
    try:
        table, slopes = write_finite_size(args.root, args.out)
    except InputError as exc:
        print(f"finite_size: error: {exc}", file=sys.stderr)
        return 2
    sizes = ", ".join(str(n) for n in sorted(table.n.unique()))
    print(f"N = {sizes}; {len(table)} (N, phi, rate) points; exponent s of X ~ L^s:")
    with pd.option_context("display.width", 160, "display.max_columns", 20):
        print(slopes[["phi", "rate", "observable", "regime", "n_sizes", "slope", "slope_err", "chi2_red",
                      "box_limited", "verdict"]].to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
