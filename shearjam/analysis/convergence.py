"""Convergence records: estimate, error and independent samples against strain and wall time.

Every accumulator keeps a small log (plain data, so it survives checkpoints):
when its steady strain first reaches ``first_strain`` (default 0.5) and then
each doubling of it (1, 2, 4, ...), it computes the scalars of its result
that have an error and a number of independent samples (``X``, ``X_err``,
``X_n_eff`` in ``result.scalars()``; ``Accumulator._record_scalars``, which
may skip the rest of the result, e.g. C(x)'s per-bin errors) and stores one
row for each:

``observable, strain, wall_s, estimate, err, rel_err, n_eff``

``strain`` is the steady strain accumulated (after the transient cut) and
``wall_s`` the wall seconds between the first steady frame and this one,
summed over the processes that fed the accumulator (the time between a
checkpoint and its resume is not counted).  ``result.convergence`` is the log
plus a final row for the result itself; :func:`plot_convergence` draws error
against strain and against wall seconds (log-log) with the ``1/sqrt(strain)``
guide through the last point.
"""

import os
import time

import numpy as np

__all__ = ["COLUMNS", "ConvergenceMixin", "plot_convergence", "predict_strain", "fit_amplitude", "headline"]

COLUMNS = ["observable", "strain", "wall_s", "estimate", "err", "rel_err", "n_eff"]


def new_log(first_strain=0.5):
    """An empty convergence log (a plain dict, stored in the accumulator)."""
    return {"next": float(first_strain), "start": None, "last": None, "wall": 0.0, "clock": None,
            "rows": []}


def headline(scalars):
    """``[(name, estimate, err, n_eff)]`` for every scalar with ``_err`` and ``_n_eff`` companions."""
    out = []
    for name, value in scalars.items():
        if f"{name}_err" in scalars and f"{name}_n_eff" in scalars:
            out.append((name, float(value), float(scalars[f"{name}_err"]), float(scalars[f"{name}_n_eff"])))
    return out


def tick(log, strain):
    """Advance the log's clock to a steady frame at ``strain``; True when a record is due."""
    now = time.perf_counter()
    clock = log["clock"]
    # perf_counter differs between processes: count time only within one
    if clock is not None and clock[0] == os.getpid() and now >= clock[1]:
        log["wall"] += now - clock[1]
    log["clock"] = (os.getpid(), now)
    log["last"] = float(strain)
    if log["start"] is None:
        log["start"] = float(strain)
    if not np.isfinite(strain):
        return False
    return strain - log["start"] >= log["next"] - 1e-12


def record(log, strain, scalars):
    """Append the rows of one record and move the next record to twice the strain."""
    done = strain - log["start"]
    for row in _rows(done, log["wall"], scalars):
        log["rows"].append(row)
    while log["next"] <= done + 1e-12:
        log["next"] *= 2.0


def _rows(strain, wall, scalars):
    rows = []
    for name, est, err, n_eff in headline(scalars):
        rel = abs(err / est) if est else float("nan")
        rows.append([name, float(strain), float(wall), est, err, rel, n_eff])
    return rows


def table(log, scalars=None):
    """The log as a tidy DataFrame, plus a final row from ``scalars`` (the current result) if given."""
    import pandas as pd
    rows = list(log["rows"]) if log else []
    if log and scalars is not None and log["start"] is not None and np.isfinite(log["last"]):
        done = float(log["last"] - log["start"])
        if not rows or done > rows[-1][1] + 1e-12:
            rows += _rows(done, log["wall"], scalars)
    return pd.DataFrame(rows, columns=COLUMNS)


def plot_convergence(convergence, axes=None, relative=True):
    """Error against strain and against wall seconds, log-log, with the 1/sqrt(strain) guide.

    Parameters
    ----------
    convergence : pandas.DataFrame
        A ``.convergence`` table.
    axes : pair of matplotlib Axes, optional
    relative : bool
        Plot ``rel_err`` (default) rather than ``err``.

    Returns
    -------
    pair of matplotlib Axes
    """
    if axes is None:
        from .._plotting import pyplot
        _, axes = pyplot().subplots(1, 2, figsize=(8, 3.2))
    col = "rel_err" if relative else "err"
    for name, grp in convergence.groupby("observable", sort=False):
        grp = grp[np.isfinite(grp[col]) & (grp[col] > 0)]
        if grp.empty:
            continue
        for ax, xcol in zip(axes, ("strain", "wall_s")):
            line, = ax.loglog(grp[xcol], grp[col], "o-", ms=3, label=name)
            if xcol == "strain":
                g = grp["strain"].to_numpy()
                last = grp[col].iloc[-1]
                ax.loglog(g, last * np.sqrt(g[-1] / g), ":", color=line.get_color(), lw=0.8)
    axes[0].set_xlabel(r"steady strain $\gamma$")
    axes[1].set_xlabel("wall seconds")
    for ax in axes:
        ax.set_ylabel("relative error" if relative else "error")
    axes[0].legend(fontsize="small")
    return axes


class ConvergenceMixin:
    """``convergence`` (a tidy DataFrame, see :mod:`shearjam.analysis.convergence`) and its plot."""

    convergence = None

    def plot_convergence(self, axes=None, relative=True):
        """Error against steady strain and wall seconds (log-log, 1/sqrt(strain) guide)."""
        return plot_convergence(self.convergence, axes=axes, relative=relative)


def fit_amplitude(strain, rel_err, min_strain=1.0):
    """Amplitude ``A`` of the law ``rel_err = A / sqrt(strain)`` fitted to convergence rows.

    In log space with the slope fixed at -1/2, each row weighted by its strain
    (the early rows rest on few blocks); rows below ``min_strain`` or without a
    finite positive error are left out.

    Parameters
    ----------
    strain, rel_err : array_like
        Steady strain and relative error of the rows of one observable.
    min_strain : float
        Rows at smaller strain are left out.

    Returns
    -------
    float
        ``A`` (relative error at unit strain), NaN without a usable row.
    """
    g = np.asarray(strain, dtype=float)
    r = np.asarray(rel_err, dtype=float)
    ok = (g >= min_strain) & np.isfinite(r) & (r > 0) & (g > 0)
    if not ok.any():
        return float("nan")
    return float(np.exp(np.average(np.log(r[ok]) + 0.5 * np.log(g[ok]), weights=g[ok])))


def predict_strain(convergence, target, min_strain=1.0):
    """Steady strain at which every observable's relative error reaches ``target``.

    Fits ``rel_err = A / sqrt(strain)`` (the law of a mean over independent
    stretches of the run) to all the records at ``strain >= min_strain``
    (:func:`fit_amplitude`: log space, slope fixed, each record weighted by its
    strain) and solves ``A / sqrt(strain) = target``.

    Parameters
    ----------
    convergence : pandas.DataFrame
        A ``.convergence`` table or a scene's ``convergence.csv`` (a pilot run).
    target : float or dict
        Relative error wanted, for every observable, or ``{observable: target}``
        (observables not named are left out).
    min_strain : float or dict
        Records below this steady strain are left out; a dict gives it per
        observable (default 1.0 for those not named), e.g. 4 x the upper end of
        the D/rate window, below which D/rate used a narrower window.

    Returns
    -------
    dict
        ``{"strain": predicted steady strain (the largest over observables),
        "limiting": observable that sets it, "per_observable": {name: strain},
        "seconds_per_strain": wall seconds per steady strain of the pilot}``.
    """
    per = {}
    for name, grp in convergence.groupby("observable", sort=False):
        want = target.get(name) if isinstance(target, dict) else target
        if want is None:
            continue
        lo = min_strain.get(name, 1.0) if isinstance(min_strain, dict) else min_strain
        amp = fit_amplitude(grp.strain, grp.rel_err, lo)
        per[name] = float((amp / want) ** 2)
    finite = {k: v for k, v in per.items() if np.isfinite(v)}
    limiting = max(finite, key=finite.get) if finite else None
    last = convergence.iloc[-1] if len(convergence) else None
    rate = (float(last.wall_s / last.strain) if last is not None and last.strain > 0 else float("nan"))
    return {"strain": finite[limiting] if limiting else float("nan"), "limiting": limiting,
            "per_observable": per, "seconds_per_strain": rate}
