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

__all__ = ["COLUMNS", "ConvergenceMixin", "plot_convergence", "predict_strain", "fit_amplitude", "headline",
           "error_dof", "last_amplitude", "pilot_amplitudes", "pooled_amplitude", "pool_laws", "strain_interval"]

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


def last_amplitude(strain, rel_err, min_strain=1.0):
    """``A = rel_err sqrt(strain)`` of the last record at ``strain >= min_strain`` with a finite positive error.

    NaN without such a record.
    """
    g = np.asarray(strain, dtype=float)
    r = np.asarray(rel_err, dtype=float)
    ok = np.flatnonzero((g >= min_strain) & np.isfinite(r) & (r > 0) & (g > 0))
    if not ok.size:
        return float("nan")
    last = ok[np.argmax(g[ok])]
    return float(r[last] * np.sqrt(g[last]))


def error_dof(err, ci95, level=0.95):
    """Degrees of freedom behind an error, from its Student-t half-width ``ci95 = t(dof) err``.

    The inverse of ``uncertainty.t_factor``; ``inf``
    where the half-width is the Gaussian one (1.96 err) or less, NaN where
    either is not a finite positive number.
    """
    from scipy import optimize, stats
    err, ci95 = float(err), float(ci95)
    if not (np.isfinite(err) and np.isfinite(ci95) and err > 0 and ci95 > 0):
        return float("nan")
    factor = ci95 / err
    q = 0.5 + 0.5 * float(level)
    if factor <= stats.norm.ppf(q) * (1 + 1e-9):
        return float("inf")
    if factor >= stats.t.ppf(q, 0.5):
        return 0.5
    return float(optimize.brentq(lambda dof: stats.t.ppf(q, dof) - factor, 0.5, 1e7, xtol=1e-6))


def pilot_amplitudes(convergence, scalars, min_strain=1.0):
    """Each scalar's error law ``A`` and the degrees of freedom behind it, from a finished pilot run.

    Parameters
    ----------
    convergence : pandas.DataFrame
        The pilot's ``convergence.csv``.
    scalars : dict
        The pilot's result scalars (``result.json`` ``observables``): ``X_err``
        and ``X_ci95`` give the degrees of freedom of its final error
        (:func:`error_dof`).
    min_strain : float or dict
        As in :func:`predict_strain`.

    Returns
    -------
    dict
        ``{scalar: {"amplitude": A, "dof": dof, "strain": pilot strain}}``,
        ``A`` from :func:`last_amplitude` (relative error at unit strain, as
        :func:`predict_strain` takes it).
    """
    out = {}
    for name, grp in convergence.groupby("observable", sort=False):
        lo = min_strain.get(name, 1.0) if isinstance(min_strain, dict) else min_strain
        amp = last_amplitude(grp.strain, grp.rel_err, lo)
        dof = error_dof(scalars.get(f"{name}_err", np.nan), scalars.get(f"{name}_ci95", np.nan))
        out[name] = {"amplitude": amp, "dof": dof, "strain": float(grp.strain.max())}
    return out


def pooled_amplitude(amp_a, dof_a, amp_b, dof_b):
    """Pooled error law of two runs of one state point: ``A^2`` averaged with their degrees of freedom.

    ``A^2`` is a variance (``err^2 x strain``): the pooled estimate of two
    estimates with ``dof_a`` and ``dof_b`` degrees of freedom is their
    dof-weighted mean, with ``dof_a + dof_b`` degrees of freedom.  A missing
    (non-finite) side leaves the other.
    """
    parts = [(a * a, d) for a, d in ((amp_a, dof_a), (amp_b, dof_b)) if np.isfinite(a) and np.isfinite(d) and d > 0]
    if not parts:
        return float("nan")
    if any(np.isinf(d) for _, d in parts):
        return float(np.sqrt(np.mean([a2 for a2, d in parts if np.isinf(d)])))
    return float(np.sqrt(sum(a2 * d for a2, d in parts) / sum(d for _, d in parts)))




def pool_laws(laws):
    """Pool the error laws of several runs of one state point (:func:`pilot_amplitudes` of each).

    Per scalar, ``A^2`` averaged with the runs' degrees of freedom and the
    degrees of freedom summed (the pooled variance of one-way ANOVA); runs
    without a finite law for a scalar are left out of it; ``strain`` is the
    runs' total.

    Returns
    -------
    dict
        ``{scalar: {"amplitude", "dof", "strain", "runs"}}``.
    """
    out = {}
    for name in dict.fromkeys(k for law in laws for k in law):
        parts = [law[name] for law in laws if name in law and np.isfinite(law[name]["amplitude"])
                 and np.isfinite(law[name]["dof"]) and law[name]["dof"] > 0]
        if not parts:
            out[name] = {"amplitude": float("nan"), "dof": float("nan"), "strain": float("nan"), "runs": 0}
            continue
        exact = [p for p in parts if np.isinf(p["dof"])]     # a Gaussian error: it alone counts
        if exact:
            dof, amp = float("inf"), float(np.sqrt(np.mean([p["amplitude"] ** 2 for p in exact])))
        else:
            dof = sum(p["dof"] for p in parts)
            amp = float(np.sqrt(sum(p["amplitude"] ** 2 * p["dof"] for p in parts) / dof))
        out[name] = {"amplitude": amp, "dof": float(dof), "strain": float(sum(p["strain"] for p in parts)),
                     "runs": len(parts)}
    return out


def strain_interval(strain, dof, level=0.68):
    """Interval of a predicted strain ``(A / target)^2`` whose error ``A`` rests on ``dof`` degrees of freedom.

    ``A^2`` is a variance estimate, ``A_true^2 chi^2_dof / dof``, so the
    strain the truth needs lies in ``strain dof / chi^2_dof`` quantiles.
    ``dof`` is the effective one, that the error's ``_ci95`` is made with
    (:func:`error_dof`; for a blocking error ``(blocks - 1) / ERROR_SCATTER^2``,
    ``uncertainty.interval_factor``).  The relative
    standard deviation of the strain is about ``sqrt(2 / dof)``: a prediction
    good to 20 % at one sigma needs ~50 effective degrees of freedom, ~110 blocks.
    """
    from scipy import stats
    if not (np.isfinite(strain) and np.isfinite(dof) and dof > 0):
        return float("nan"), float("nan")
    hi_q, lo_q = stats.chi2.ppf([0.5 - 0.5 * level, 0.5 + 0.5 * level], dof)
    return float(strain * dof / lo_q), float(strain * dof / hi_q)


def predict_strain(convergence, target, min_strain=1.0, dof=None):
    """Steady strain at which every observable's relative error reaches ``target``.

    Takes ``A = rel_err sqrt(strain)`` (the law ``A / sqrt(strain)`` of a mean
    over independent stretches of the run) from each observable's last record
    at ``strain >= min_strain`` and solves ``A / sqrt(strain) = target``.  The
    last record alone, not a fit over all of them: the records are
    cumulative, so the last holds all the pilot's data, and the earlier ones,
    a few correlation times long, have errors that are too small (a fit over
    all of them predicted 0.76x the strain the truth needs on AR(1) pilots of
    40 correlation times, the last record 0.98x; benchmarks/check_target_error.py,
    tests/test_errors_estimate.py).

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
    dof : dict, optional
        ``{observable: degrees of freedom of the pilot's error}`` (e.g. from
        :func:`pilot_amplitudes`): adds each prediction's 68 % interval.

    Returns
    -------
    dict
        ``{"strain": predicted steady strain (the largest over observables),
        "limiting": observable that sets it, "per_observable": {name: strain},
        "seconds_per_strain": wall seconds per steady strain of the pilot}``;
        with ``dof`` also ``"interval68": {name: (lo, hi)}`` (:func:`strain_interval`)
        and ``"strain_lo68"``, ``"strain_hi68"`` of the limiting observable.
    """
    per = {}
    for name, grp in convergence.groupby("observable", sort=False):
        want = target.get(name) if isinstance(target, dict) else target
        if want is None:
            continue
        lo = min_strain.get(name, 1.0) if isinstance(min_strain, dict) else min_strain
        amp = last_amplitude(grp.strain, grp.rel_err, lo)
        per[name] = float((amp / want) ** 2)
    finite = {k: v for k, v in per.items() if np.isfinite(v)}
    limiting = max(finite, key=finite.get) if finite else None
    last = convergence.iloc[-1] if len(convergence) else None
    rate = (float(last.wall_s / last.strain) if last is not None and last.strain > 0 else float("nan"))
    out = {"strain": finite[limiting] if limiting else float("nan"), "limiting": limiting,
           "per_observable": per, "seconds_per_strain": rate}
    if dof is not None:
        out["interval68"] = {k: strain_interval(v, dof.get(k, np.nan)) for k, v in per.items()}
        out["strain_lo68"], out["strain_hi68"] = out["interval68"].get(limiting, (float("nan"),) * 2)
    return out
