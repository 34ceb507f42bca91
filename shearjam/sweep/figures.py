"""The paper's figures, drawn from a sweep's output folder.

Every function takes the sweep folder (``results.csv`` plus each scene's
``msd.csv``, ``corr.csv``, ``stress.csv``, ``snapshot.npz``) and returns a
matplotlib Figure; :func:`write_figures` draws them all into a folder.

=====================  =====================================================
file                   paper figure
=====================  =====================================================
``snapshots.png``      Fig. 1: mobile (filled) and immobile (open) disks
``msd.png``            Fig. 2: transverse MSD vs strain, (a) by phi (b) by rate
``diffusion.png``      Fig. 3: (a) D/rate vs rate, (b) its scaling collapse
``correlation.png``    Fig. 4: C(x)/C(0), (a) by phi (b) by rate
``xi.png``             Fig. 5: (a) xi collapse, (b) D/rate vs xi with the fitted slope
``flow_curves.png``    Fig. 6: p and sigma vs rate
``flow_collapse.png``  Fig. 7: collapses of p and sigma
=====================  =====================================================
"""

import os

import numpy as np
import pandas as pd

from ..analysis.relations import fit_diffusion_vs_xi
from ..system import wrap_positions

__all__ = ["write_figures", "aggregate_seeds", "fit_diffusion_vs_xi", "PAPER", "xi_cut", "assign_regime",
           "diffusion_xi_slopes", "XI_FLOOR", "XI_BOX_FRACTION", "REGIME"]

#: The paper's values (N = 8192), printed beside our fits.
PAPER = {"phi_J": 0.8433, "nu": 1.0, "lambda": 4.0, "kappa_p": 1.1, "mu_p": 3.5,
         "kappa_sigma": 1.2, "mu_sigma": 3.3}

#: xi below this (d0): the minimum of C(x) is the nearest-neighbour anticorrelation (the first
#: neighbour shell, at about 1 d0), not the size of a cluster; it is the high-rate floor of xi
XI_FLOOR = 1.5
#: xi above this fraction of the box side L is limited by the box (C(x) is periodic in L, so a
#: minimum beyond L/4 is shaped by the images; xi at L/2 is not measured at all)
XI_BOX_FRACTION = 0.25
#: regimes of D/rate against xi: quasi-static when rate < x_c |phi - phi_J|^lambda, plastic above.
#: The paper's values (crossover rate/|dphi|^lambda ~ 1e4, phi_J = 0.8433, lambda = 4), fixed in
#: advance so that the assignment does not depend on the fit it is used to test.
REGIME = {"phi_J": 0.8433, "lambda": 4.0, "x_c": 1e4}

_VALUE_ERR = [("D_over_rate", "D_over_rate_err"), ("xi", "xi_err"),
              ("pressure", "pressure_err"), ("shear_stress", "shear_stress_err")]


def _plt():
    from .._plotting import pyplot
    return pyplot()


def _file(observable, extra=False):
    """The file an observable writes in a scene folder (from the observable registry)."""
    from ..analysis import observables
    entry = observables.get(observable)
    return entry.extra_names[0] if extra else entry.series


def aggregate_seeds(table):
    """One row per (phi, rate): the mean over seeds, errors combined.

    The error of the mean of m independent seeds is
    ``sqrt(sum err_i^2) / m``, or the standard error of the seeds' scatter
    when that is larger (so that the errors of badly converged runs are not
    trusted blindly).
    """
    rows = []
    for (phi, rate), group in table.groupby(["phi", "rate"], sort=True):
        row = {"phi": phi, "rate": rate, "n_seeds": len(group)}
        m = len(group)
        for value, err in _VALUE_ERR:
            if value not in group:
                continue
            v = group[value].to_numpy(float)
            row[value] = float(np.mean(v))
            if err in group:
                e = group[err].to_numpy(float)
                combined = np.sqrt(np.sum(e ** 2)) / m
                scatter = np.std(v, ddof=1) / np.sqrt(m) if m > 1 else 0.0
                row[err] = float(max(combined, scatter))
        if "mobile_fraction" in group:
            row["mobile_fraction"] = float(group["mobile_fraction"].mean())
        if "L" in group:
            row["L"] = float(group["L"].iloc[0])
        rows.append(row)
    return pd.DataFrame(rows)


def xi_cut(table, floor=XI_FLOOR, box_fraction=XI_BOX_FRACTION):
    """Why each row's xi is left out of the xi collapse: ``""`` (kept), ``"floor"`` or ``"box"``.

    ``floor``: xi < ``floor`` d0 (the minimum of C(x) is the nearest-neighbour
    anticorrelation, the high-rate floor of xi); ``box``: xi > ``box_fraction`` L
    (limited by the box; needs the column ``L``, d0), or flagged ``xi_at_half_box``.

    Returns
    -------
    pandas.Series of str, aligned with ``table``.
    """
    xi = table["xi"].to_numpy(float)
    out = np.full(len(table), "", dtype=object)
    if "L" in table:
        box = xi > box_fraction * table["L"].to_numpy(float)
        if "xi_at_half_box" in table:
            box |= table["xi_at_half_box"].fillna(False).astype(bool).to_numpy()
        out[box] = "box"
    out[xi < floor] = "floor"
    return pd.Series(out, index=table.index, name="xi_cut")


def assign_regime(table, phi_J=REGIME["phi_J"], lam=REGIME["lambda"], x_c=REGIME["x_c"]):
    """Regime of each row: ``"plastic"``, ``"quasi-static below"`` or ``"quasi-static above"``.

    Plastic when rate >= x_c |phi - phi_J|^lam (the crossover of the paper's
    collapse, rate / |dphi|^lambda ~ 1e4); otherwise quasi-static, below or
    above jamming by the sign of phi - phi_J.

    Returns
    -------
    pandas.Series of str, aligned with ``table``.
    """
    dphi = table["phi"].to_numpy(float) - phi_J
    plastic = table["rate"].to_numpy(float) >= x_c * np.abs(dphi) ** lam
    out = np.where(plastic, "plastic", np.where(dphi < 0, "quasi-static below", "quasi-static above"))
    return pd.Series(out, index=table.index, name="regime")


def diffusion_xi_slopes(table, rate_max=None, **regime):
    """Slope of log D/rate against log xi, overall and per regime, with and without the xi cut.

    Parameters
    ----------
    table : pandas.DataFrame
        Aggregated sweep table (``phi``, ``rate``, ``D_over_rate``, ``xi``,
        their errors, ``L``).
    rate_max : float, optional
        Leave out faster rates (the paper: rate 0.1).
    **regime :
        ``phi_J``, ``lam``, ``x_c`` of :func:`assign_regime`.

    Returns
    -------
    pandas.DataFrame
        One row per (``regime``: all / quasi-static below / quasi-static above /
        plastic, ``points``: all / xi cut): ``n_points``, ``slope``,
        ``slope_err``, ``c``, ``c_err`` (D/rate = c xi with the slope held at
        1), ``chi2_red``; NaN with a ``note`` where fewer than 3 points.
    """
    from ..errors import InputError
    t = table if rate_max is None else table[table.rate <= rate_max]
    t = t.assign(regime=assign_regime(t, **regime), xi_cut=xi_cut(t))
    rows = []
    for name in ("all", "quasi-static below", "quasi-static above", "plastic"):
        sub = t if name == "all" else t[t.regime == name]
        for points, part in (("all", sub), ("xi cut", sub[sub.xi_cut == ""])):
            row = {"regime": name, "points": points}
            try:
                row.update(fit_diffusion_vs_xi(part))
            except InputError as exc:
                row.update(n_points=int(len(part)), slope=np.nan, slope_err=np.nan, c=np.nan, c_err=np.nan,
                           chi2_red=np.nan, note=str(exc))
            rows.append(row)
    return pd.DataFrame(rows)


# ----------------------------------------------------------------------------- helpers
def _scene_folder(sweep_dir, row):
    from .scene import scene_name
    return os.path.join(sweep_dir, scene_name(row.phi, row.rate, row.seed))


def _read_series(sweep_dir, row, name):
    path = os.path.join(_scene_folder(sweep_dir, row), name)
    if not os.path.exists(path):
        return None
    if name.endswith(".npz"):
        return dict(np.load(path))
    return pd.read_csv(path)


def _colors(values, cmap="viridis"):
    plt = _plt()
    values = sorted(set(values))
    cm = plt.get_cmap(cmap)
    n = max(1, len(values) - 1)
    return {v: cm(i / n) for i, v in enumerate(values)}


def _nearest(values, target):
    values = np.asarray(sorted(set(values)))
    return float(values[np.argmin(np.abs(values - target))])


def _positive(table, *columns):
    """Rows where every column is finite and > 0 (log axes)."""
    keep = np.ones(len(table), dtype=bool)
    for col in columns:
        if col not in table:
            return table.iloc[0:0]
        v = table[col].to_numpy(float)
        keep &= np.isfinite(v) & (v > 0)
    return table[keep]


def _has_data(ax, table, what="no finite positive values"):
    if len(table):
        return True
    ax.text(0.5, 0.5, what, ha="center", va="center", transform=ax.transAxes)
    return False


def _one_seed(table):
    # series plots use one scene per (phi, rate): the smallest seed
    return table.sort_values("seed").drop_duplicates(["phi", "rate"])


# ----------------------------------------------------------------------------- figures
def snapshots_figure(sweep_dir, table, phis=(0.80, 0.84, 0.85, 0.90)):
    """Fig. 1: mobile (filled) and immobile (open) disks at the lowest rate, four phi."""
    plt = _plt()
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle
    t = _one_seed(table)
    rate = t.rate.min()
    at_rate = t[t.rate == rate]
    chosen = []
    for target in phis:
        phi = _nearest(at_rate.phi, target)
        if phi not in chosen:
            chosen.append(phi)
    fig, axes = plt.subplots(1, len(chosen), figsize=(3.2 * len(chosen), 3.8), squeeze=False)
    for ax, phi, label in zip(axes[0], chosen, "abcdefgh"):
        row = at_rate[at_rate.phi == phi].iloc[0]
        snap = _read_series(sweep_dir, row, _file("mobile", extra=True))
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"({label}) phi = {phi:.3f}", fontsize=9, pad=14)
        if snap is None:
            ax.text(0.5, 0.5, "no snapshot\n(observable 'mobile' off)", ha="center", va="center",
                    transform=ax.transAxes)
            continue
        pos, radii, mobile = snap["positions"], snap["radii"], snap["mobile"].astype(bool)
        lx, ly, xy = snap["box"]
        # The square [0, Lx) x [0, Ly) is also a unit cell of the sheared lattice
        # a = (Lx, 0), b = (xy, Ly): map every disk into it, then draw the
        # lattice images that overlap its edges, so contacts stay contacts.
        wrapped, _ = wrap_positions(pos, (lx, ly, xy))
        x, y = np.mod(wrapped[:, 0], lx), wrapped[:, 1]
        filled, empty = [], []
        for i in range(-1, 2):
            for j in range(-1, 2):
                xi, yi = x + i * lx + j * xy, y + j * ly
                near = ((xi + radii > 0) & (xi - radii < lx) & (yi + radii > 0) & (yi - radii < ly))
                for cx, cy, r, m in zip(xi[near], yi[near], radii[near], mobile[near]):
                    (filled if m else empty).append(Circle((cx, cy), r))
        ax.add_collection(PatchCollection(empty, facecolor="none", edgecolor="0.35", linewidth=0.4))
        ax.add_collection(PatchCollection(filled, facecolor="0.15", edgecolor="k", linewidth=0.3))
        ax.set_xlim(0, lx)
        ax.set_ylim(0, ly)
        if label == "a":  # the shear: top layer to the right, bottom to the left
            for yfrac, sign in ((1.035, 1), (-0.035, -1)):
                ax.annotate("", xy=(0.5 + 0.3 * sign, yfrac), xytext=(0.5 - 0.3 * sign, yfrac),
                            xycoords="axes fraction", arrowprops=dict(arrowstyle="->", lw=1.2),
                            annotation_clip=False)
        ax.set_xlabel(f"mobile fraction {mobile.mean():.3f}", fontsize=8, labelpad=12)
    fig.suptitle(f"mobile particles: |v - u| > 10 d0 rate, rate = {rate:g}", fontsize=9)
    fig.tight_layout()
    return fig


def _series_panels(sweep_dir, table, fname, xcol, ycol, xlabel, ylabel, logx, logy, phi_fixed=0.84,
                   guide=None):
    plt = _plt()
    t = _one_seed(table)
    rate0 = t.rate.min()
    phi0 = _nearest(t.phi, phi_fixed)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6))
    colors = _colors(t.phi)
    for _, row in t[t.rate == rate0].sort_values("phi").iterrows():
        s = _read_series(sweep_dir, row, fname)
        if s is not None:
            ax1.plot(s[xcol], s[ycol], "-", color=colors[row.phi], label=f"{row.phi:.3f}")
    rcolors = _colors(np.log10(t.rate), "plasma")
    for _, row in t[t.phi == phi0].sort_values("rate").iterrows():
        s = _read_series(sweep_dir, row, fname)
        if s is not None:
            ax2.plot(s[xcol], s[ycol], "-", color=rcolors[np.log10(row.rate)], label=f"{row.rate:g}")
    for ax, title in ((ax1, f"(a) rate = {rate0:g}"), (ax2, f"(b) phi = {phi0:.3f}")):
        if not ax.lines:
            ax.text(0.5, 0.5, f"no {fname}", ha="center", va="center", transform=ax.transAxes)
        if logx:
            ax.set_xscale("log", nonpositive="mask")
        if logy:
            ax.set_yscale("log", nonpositive="mask")
        if guide is not None:
            guide(ax)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=9)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6, ncol=2, title="phi" if ax is ax1 else "rate", title_fontsize=7)
    fig.tight_layout()
    return fig


def msd_figure(sweep_dir, table):
    """Fig. 2: transverse MSD against strain gamma = rate tau, (a) by phi, (b) by rate."""
    def guide(ax):
        g = np.logspace(0, 2, 10)
        ax.plot(g, g * 0.1, "k--", lw=0.8, label="~ gamma")
    return _series_panels(sweep_dir, table, _file("msd"), "strain", "msd", "strain gamma",
                          "transverse MSD Delta^2 (d0^2)", True, True, guide=guide)


def correlation_figure(sweep_dir, table):
    """Fig. 4: normalised velocity correlation C(x)/C(0), (a) by phi, (b) by rate."""
    def guide(ax):
        ax.axhline(0, color="0.6", lw=0.6)
    fig = _series_panels(sweep_dir, table, _file("corr"), "x", "C_norm", "x (d0)", "C(x)/C(0)",
                         False, False, guide=guide)
    # the paper's grey arrow: xi of phi = 0.84 (nearest) at the lowest rate
    t = _one_seed(table)
    if "xi" in t and len(t):
        at = t[t.rate == t.rate.min()]
        row = at[at.phi == _nearest(at.phi, 0.84)]
        xi = float(row.xi.iloc[0]) if len(row) else float("nan")
        if np.isfinite(xi):
            ax = fig.axes[0]
            ax.annotate("xi", xy=(xi, 0), xytext=(xi, 0.35), ha="center", fontsize=7, color="0.4",
                        arrowprops=dict(arrowstyle="->", color="0.5", lw=1.0))
    return fig


def _collapse_panel(ax, fit, title):
    if fit is None:
        ax.text(0.5, 0.5, "collapse fit failed\n(see the printed report)", ha="center", va="center",
                transform=ax.transAxes)
    else:
        fit.plot(ax)
    ax.set_title(title, fontsize=9)


def _slope_guide(ax, fit, slope, label, ls=":"):
    """A line of ``slope`` (log-log) through the collapsed points at the largest X (the plastic end)."""
    if fit is None or not np.isfinite(slope):
        return
    d = fit.collapsed[fit.collapsed.included]
    d = d[(d.X > 0) & (d.Y_scaling > 0)]
    if len(d) < 3:
        return
    lx = np.log(d.X.to_numpy(float))
    top = lx >= np.quantile(lx, 0.8)
    x0, y0 = np.exp(lx[top].mean()), np.exp(np.log(d.Y_scaling.to_numpy(float)[top]).mean())
    xs = np.exp(np.linspace(lx.max() - 0.5 * (lx.max() - lx.min()), lx.max(), 10))
    ax.plot(xs, y0 * (xs / x0) ** slope, ls, color="0.3", lw=1.2, label=label)
    ax.legend(fontsize=6, ncol=2, title="phi", title_fontsize=7)


def _ratio(fit, top, bottom):
    if fit is None or top not in fit.values or bottom not in fit.values:
        return float("nan")
    return float(fit.values[top]) / float(fit.values[bottom])


def diffusion_figure(sweep_dir, table, fit=None):
    """Fig. 3: (a) D/rate against rate by phi, (b) the collapse |dphi|^nu D/rate vs rate/|dphi|^lambda."""
    plt = _plt()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6))
    _by_phi(ax1, table, "D_over_rate", "D_over_rate_err")
    ax1.set_ylabel("D / rate (d0^2)")
    ax1.set_title("(a) diffusivity over rate", fontsize=9)
    _collapse_panel(ax2, fit, "(b) collapse of D/rate" + _held_note(fit))
    _slope_guide(ax2, fit, -_ratio(fit, "nu", "lambda"), "slope -nu/lambda")
    fig.tight_layout()
    return fig


def _by_phi(ax, table, value, err):
    colors = _colors(table.phi)
    table = _positive(table, value)
    if not _has_data(ax, table):
        return
    for phi, g in table.groupby("phi"):
        g = g.sort_values("rate")
        ax.errorbar(g.rate, g[value], yerr=g[err] if err in g else None, fmt="o-", ms=3, lw=0.8,
                    color=colors[phi], label=f"{phi:.3f}", capsize=1.5)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("rate (1/t0)")
    ax.legend(fontsize=6, ncol=2, title="phi", title_fontsize=7)


def _mark_cut_in_collapse(ax, fit, table):
    """Draw the xi points left out of the fit (grey crosses) in the fit's collapse coordinates."""
    if fit is None or "xi" not in table:
        return
    cut = table[xi_cut(table) != ""]
    cut = _positive(cut, "xi")
    phi_j, nu, lam = (fit.values.get(k) for k in ("phi_J", "nu", "lambda"))
    if not len(cut) or None in (phi_j, nu, lam):
        return
    dphi = np.abs(cut.phi.to_numpy(float) - phi_j)
    keep = dphi > 0
    x = cut.rate.to_numpy(float)[keep] / dphi[keep] ** lam
    y = cut.xi.to_numpy(float)[keep] * dphi[keep] ** nu
    ax.plot(x, y, "x", color="0.55", ms=4, label="left out (xi cut)")
    ax.legend(fontsize=6, ncol=2, title="phi", title_fontsize=7)


def xi_figure(sweep_dir, table, fit=None, slope=None, slopes=None):
    """Fig. 5: (a) xi collapse, (b) D/rate against xi with the fitted relation.

    Points outside the xi cut (xi < XI_FLOOR d0, nearest-neighbour
    anticorrelation; xi > L/4, box-limited) are drawn as grey crosses in (a)
    and open symbols in (b), over shaded bands; (a) shows the fit that left
    them out.
    """
    plt = _plt()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6))
    _collapse_panel(ax1, fit, "(a) collapse of xi" + _held_note(fit))
    _mark_cut_in_collapse(ax1, fit, table)
    _slope_guide(ax1, fit, -_ratio(fit, "nu", "lambda"), "slope -nu/lambda")
    if fit is not None and "L" in table and {"phi_J", "nu"} <= set(fit.values):
        # the paper's shading: beyond the box, |dphi|^nu L/2, for the densest phi
        phi_max = table.phi.max()
        edge = abs(phi_max - fit.values["phi_J"]) ** fit.values["nu"] * table.L.max() / 2
        ax1.axhspan(edge, max(edge * 10, ax1.get_ylim()[1]), color="0.9", zorder=0)
    colors = _colors(table.phi)
    table = _positive(table, "xi", "D_over_rate")
    table = table.assign(xi_cut=xi_cut(table))
    for phi, g in table.groupby("phi"):
        for kept, part in ((True, g[g.xi_cut == ""]), (False, g[g.xi_cut != ""])):
            if not len(part):
                continue
            ax2.errorbar(part.xi, part.D_over_rate, xerr=part.get("xi_err"), yerr=part.get("D_over_rate_err"),
                         fmt="o", ms=3, color=colors[phi], mfc=colors[phi] if kept else "none",
                         label=f"{phi:.3f}" if kept or not (g.xi_cut == "").any() else None,
                         capsize=1.5, elinewidth=0.6)
    if _has_data(ax2, table):
        ax2.set_xscale("log")
        ax2.set_yscale("log")
    ax2.set_xlabel("xi (d0)")
    ax2.set_ylabel("D / rate (d0^2)")
    if slope is not None and len(table):
        xs = np.logspace(np.log10(table.xi.min()), np.log10(table.xi.max()), 20)
        ax2.plot(xs, slope["c"] * xs, "k:", label=f"D/rate = {slope['c']:.3g} xi")
        ax2.plot(xs, np.exp(slope["log_prefactor"]) * xs ** slope["slope"], "k-", lw=0.8,
                 label=f"fit, all: slope {slope['slope']:.2f} +- {slope['slope_err']:.2f}")
    if slopes is not None and len(table):
        row = slopes[(slopes.regime == "all") & (slopes.points == "xi cut")]
        if len(row) and np.isfinite(row.slope.iloc[0]):
            r = row.iloc[0]
            xs = np.logspace(np.log10(XI_FLOOR), np.log10(table.xi.max()), 20)
            ax2.plot(xs, np.exp(r.log_prefactor) * xs ** r.slope, "-", color="tab:red", lw=0.8,
                     label=f"fit, xi cut: slope {r.slope:.2f} +- {r.slope_err:.2f}")
    if len(table):
        lo, hi = ax2.get_xlim()
        ax2.axvspan(min(lo, XI_FLOOR), XI_FLOOR, color="0.93", zorder=0)
        if "L" in table:
            # the paper's shaded region: xi beyond half the box is not measured; beyond L/4 box-limited
            big = table.L.max()
            ax2.axvspan(XI_BOX_FRACTION * big, big / 2, color="0.93", zorder=0)
            ax2.axvspan(big / 2, max(big, hi), color="0.82", zorder=0)
        ax2.set_xlim(lo, hi)
    ax2.legend(fontsize=6, ncol=2)
    ax2.set_title("(b) D/rate against xi (open: outside the xi cut)", fontsize=9)
    fig.tight_layout()
    return fig


def _held_note(fit):
    """`` (phi_J held at V)`` when the fit held phi_J, else ``""``."""
    if fit is None or fit.vary.get("phi_J", True):
        return ""
    return f" (phi_J held at {fit.values['phi_J']:.4g})"


def flow_curves_figure(sweep_dir, table):
    """Fig. 6: flow curves, (a) pressure and (b) shear stress against rate."""
    plt = _plt()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6))
    _by_phi(ax1, table, "pressure", "pressure_err")
    _by_phi(ax2, table, "shear_stress", "shear_stress_err")
    ax1.set_ylabel("pressure p (k/d0)")
    ax2.set_ylabel("shear stress sigma (k/d0)")
    for ax in (ax1, ax2):
        r = np.logspace(np.log10(table.rate.min()), np.log10(table.rate.max()), 5)
        low = table[table.phi == table.phi.min()].sort_values("rate")
        col = "pressure" if ax is ax1 else "shear_stress"
        if len(low):
            ax.plot(r, low[col].iloc[0] * r / low.rate.iloc[0], "k:", lw=0.8, label="~ rate")
    ax1.set_title("(a) pressure", fontsize=9)
    ax2.set_title("(b) shear stress", fontsize=9)
    fig.tight_layout()
    return fig


def flow_collapse_figure(sweep_dir, table, fit_p=None, fit_s=None):
    """Fig. 7: collapses of (a) the pressure and (b) the shear stress."""
    plt = _plt()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6))
    _collapse_panel(ax1, fit_p, "(a) collapse of p" + _held_note(fit_p))
    _collapse_panel(ax2, fit_s, "(b) collapse of sigma" + _held_note(fit_s))
    _slope_guide(ax1, fit_p, _ratio(fit_p, "kappa", "mu"), "slope kappa/mu")
    _slope_guide(ax2, fit_s, _ratio(fit_s, "kappa", "mu"), "slope kappa/mu")
    fig.tight_layout()
    return fig


def write_figures(sweep_dir, fig_dir, table=None, fits=None, slope=None, slopes=None, dpi=130):
    """Draw every figure of the paper into ``fig_dir``; return the paths written.

    Parameters
    ----------
    sweep_dir : str
        The sweep's output folder.
    fig_dir : str
        Where the PNG files go (created).
    table : pandas.DataFrame, optional
        The per-scene table (default: ``sweep_dir/results.csv``).
    fits : dict, optional
        ``{"diffusion": CollapseResult, "length": ..., "pressure": ..., "stress": ...}``.
    slope : dict, optional
        The result of :func:`fit_diffusion_vs_xi` (all points).
    slopes : pandas.DataFrame, optional
        The result of ``shearjam.sweep.figures.diffusion_xi_slopes`` (the xi-cut slope is drawn too).
    """
    from .atomic import atomic_write_bytes
    import io
    plt = _plt()
    if table is None:
        table = pd.read_csv(os.path.join(sweep_dir, "results.csv"))
    fits = fits or {}
    agg = aggregate_seeds(table)
    os.makedirs(fig_dir, exist_ok=True)
    jobs = {
        "snapshots.png": lambda: snapshots_figure(sweep_dir, table),
        "msd.png": lambda: msd_figure(sweep_dir, table),
        "diffusion.png": lambda: diffusion_figure(sweep_dir, agg, fits.get("diffusion")),
        "correlation.png": lambda: correlation_figure(sweep_dir, table),
        "xi.png": lambda: xi_figure(sweep_dir, agg, fits.get("length"), slope, slopes),
        "flow_curves.png": lambda: flow_curves_figure(sweep_dir, agg),
        "flow_collapse.png": lambda: flow_collapse_figure(sweep_dir, agg, fits.get("pressure"),
                                                          fits.get("stress")),
    }
    written = []
    for name, make in jobs.items():
        fig = make()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
        plt.close(fig)
        path = os.path.join(fig_dir, name)
        atomic_write_bytes(path, buf.getvalue())
        written.append(path)
    return written
