"""Run one scene: packing, relaxation, warm-up, production with on-the-fly observables.

:func:`run_scene` is resumable.  It writes into its folder

``scene.toml``
    the scene's parameters (written first; a sweep refuses to reuse a folder
    holding a different scene);
``checkpoint.npz``
    the driver's state (:meth:`OverdampedShear.state_dict`) plus the
    accumulators, as plain arrays and JSON with the scene's hash and a
    checksum, written atomically every ``checkpoint_strain``;
``result.json``
    written last: the one-row result with provenance (parameters, shearjam
    version, seed, steps, wall time, strain, the sha256 of every series file)
    and the scalar observables;
``msd.csv``, ``corr.csv``, ``stress.csv``, ``mobile.csv``, ``snapshot.npz``
    the requested observables' series only (the file names come from the
    observable registry, :mod:`shearjam.analysis.observables`).

A ``kill -9`` at any moment loses at most the work since the last
checkpoint; rerunning resumes from it.  The run is split into blocks of a fixed
number of steps that depend only on the scene (never on wall time), so an
interrupted and resumed run follows exactly the same sequence of driver calls
as an uninterrupted one and gives the same numbers.  While it runs, the folder
is locked (``.lock``, see :class:`~shearjam.sweep.folder.SceneLock`): a second
process running the same scene stops with a line naming the holder.
"""

import os
import platform
import sys
import time

import numpy as np

from ..errors import InputError
from .._atomic import atomic_write_json, atomic_write_text
from .._provenance import code_revision
from ._progress import progress_bar
from .folder import (CHECKPOINT_FILE, RESULT_FILE, SCENE_FILE, SceneLock, check_scene_folder, file_checksums,
                     load_checkpoint, load_result, make_folder, remove_temporaries, save_checkpoint)
from .scene import Scene

__all__ = ["run_scene", "relaxed_packing", "check_stability", "load_result"]

_CHECKPOINT_FORMAT = 2


def run_scene(scene, out_dir, progress=True, target_error=None, pilot=None):
    """Run (or resume, or just read back) one scene.

    Parameters
    ----------
    scene : Scene or str
        The scene, or the path of its TOML file.
    out_dir : str or os.PathLike
        The scene's folder (created).  If it holds a finished result, that
        result is returned without running anything.
    progress : bool
        Show a tqdm progress bar on stderr (strain done, steps/s, ETA, and
        with ``target_error`` the current relative errors).
    target_error : float or dict, optional
        Relative error (e.g. 0.03) at which production ends early, for every
        error-carrying scalar of the scene's observables (D/rate, xi, p,
        sigma, mobile fraction), or ``{scalar: relative error}`` for the named
        ones only (e.g. ``{"D_over_rate": 0.03, "pressure": 0.01}``).  Checked
        at each checkpoint boundary (``target_status``): production stops
        once, for every targeted scalar, both its current relative error and
        the smoothed one (the law ``A / sqrt(strain)`` fitted to all its
        convergence records) are at most its target; otherwise it runs to
        ``production_strain``.  In such a run the D/rate window is fixed from
        the start at ``(1, min(max_msd_strain, production_strain / 4))``, the
        window the full run supports, and D/rate counts as reached only once
        the run is long enough for that whole window, so its estimator does
        not change as the run grows.  The check depends only on the
        accumulators at the boundary, so a resumed run stops at the same step
        as an uninterrupted one.
    pilot : str, os.PathLike or dict, optional
        With ``target_error``: a finished pilot run of the same state point
        (its folder, with ``result.json`` and ``convergence.csv``, or
        :func:`~shearjam.analysis.convergence.pilot_amplitudes` of it).  The
        stop then uses the error law pooled over the pilot and the run
        (``A^2`` averaged with the degrees of freedom of each,
        :func:`~shearjam.analysis.convergence.pooled_amplitude`): the quantity
        the pilot's prediction is made from, so the run stops where the pilot
        predicted unless its own records say otherwise, in proportion to their
        weight.  Production stops once every targeted scalar's pooled error
        ``A / sqrt(strain)`` and its own current error are at most its target
        (so the error the run reports is at most the target); the pooled error at the stop
        is in ``provenance["target_pooled_rel_err"]`` and the pilot's laws in
        ``provenance["target_pilot"]`` (kept in the checkpoint: a resumed run
        uses the pilot it started with).  Pooling assumes the pilot's law is
        the run's: a pilot shorter than the slowest correlation of a series
        has too small an error, and the pooled stop then comes early (8-strain
        pilots at phi 0.84, rate 1e-2: the runs' own errors up to 1.5x the
        target; docs/errors.md, section 6).

    Returns
    -------
    dict
        The content of ``result.json``: ``scene`` (parameters), ``provenance``
        and ``observables`` (scalars such as ``D_over_rate``, ``xi``,
        ``pressure`` with their ``*_err``).

    Raises
    ------
    shearjam.errors.InputError
        The folder holds another scene, a damaged result (naming the file),
        an old pickle checkpoint, or a checkpoint that is corrupt or belongs
        to another scene.
    shearjam.sweep.folder.SceneBusyError
        Another process is running this folder (its pid and host are named).
    shearjam.errors.OutputError
        The folder cannot be written (read-only, disk full, no permission).
    """
    if not isinstance(scene, Scene):
        scene = Scene.from_toml(scene)
    target_error = check_target_error(target_error, scene)
    pilot = load_pilot(pilot, scene, target_error)
    out_dir = os.fspath(out_dir)
    make_folder(out_dir)
    check_scene_folder(scene, out_dir)
    done = load_result(out_dir)
    if done is None:
        with SceneLock(out_dir):
            remove_temporaries(out_dir)  # left by a killed writer; we hold the lock
            done = load_result(out_dir)  # finished by the lock's previous holder?
            if done is None:
                return _run_locked(scene, out_dir, progress, target_error, pilot)
    # Finished: nothing writes here any more, so no lock is needed (the folder may be read-only).
    remove_temporaries(out_dir)
    return done


def _run_locked(scene, out_dir, progress, target_error=None, pilot=None):
    """Run or resume ``scene`` in ``out_dir``, whose lock this process holds."""
    if not os.path.exists(os.path.join(out_dir, SCENE_FILE)):
        atomic_write_text(os.path.join(out_dir, SCENE_FILE), scene.to_toml())

    ckpt_path = os.path.join(out_dir, CHECKPOINT_FILE)
    classes = _checkpoint_classes(scene, target_error)
    state = load_checkpoint(out_dir, scene, classes)
    if state is not None and state.get("format") != _CHECKPOINT_FORMAT:
        raise InputError(f"{ckpt_path} was written by another shearjam version; remove it to restart")
    t_start = time.perf_counter()
    if state is None:
        state = _initial_state(scene)
        save_checkpoint(out_dir, state, scene, classes)
    resumed = state["phase_steps_done"] > 0 or state["phase"] != "warmup"
    # the pilot a run started with is part of its state: a resumed run stops where it would have
    pilot = state.setdefault("target_pilot", pilot)
    wall_before = state["wall_s"]
    sim = _sim()
    driver = sim.OverdampedShear.from_state_dict(state["driver"])
    accumulators = state["accumulators"]

    bar = _bar(progress, scene, state)
    try:
        for phase, phase_steps in (("warmup", scene.warmup_steps), ("production", scene.production_steps)):
            if _PHASES.index(phase) < _PHASES.index(state["phase"]):
                continue
            if phase == "production" and accumulators is None:
                accumulators = make_accumulators(scene, target_error)
            if phase == "production":
                _sample(driver, scene, accumulators)
            errors_text = ""
            # wall seconds per production step of this session, for the projected time to the target
            t_phase, steps_at_phase = time.perf_counter(), state["phase_steps_done"]
            while state["phase_steps_done"] < phase_steps and not state.get("target_reached"):
                block = min(_block_steps(scene), phase_steps - state["phase_steps_done"])
                driver.run(block)
                state["phase_steps_done"] += block
                bar.update(block)
                bar.set_postfix_str(f"strain {driver.strain:.3g}/{scene.warmup_strain + scene.production_strain:.3g}"
                                    + errors_text, refresh=False)
                done = state["phase_steps_done"]
                crossed = done // scene.checkpoint_steps != (done - block) // scene.checkpoint_steps
                if crossed or done == phase_steps:
                    if phase == "production" and target_error is not None:
                        status = target_status(accumulators, target_error, msd_window_hi(scene, target_error),
                                               pilot=pilot)
                        state["target_reached"] = status["reached"]
                        if pilot:
                            state["target_pooled_rel_err"] = status["smoothed"]
                        per_step = (time.perf_counter() - t_phase) / max(1, done - steps_at_phase)
                        errors_text = _errors_text(status["rel_err"], target_error, done * scene.dt * scene.rate,
                                                   per_step / (scene.dt * scene.rate), scene.production_strain)
                    state.update(driver=driver.state_dict(), accumulators=accumulators,
                                 wall_s=wall_before + time.perf_counter() - t_start)
                    save_checkpoint(out_dir, state, scene, classes)
            if phase == "warmup":
                state.update(phase="production", phase_steps_done=0, driver=driver.state_dict(),
                             wall_s=wall_before + time.perf_counter() - t_start)
                save_checkpoint(out_dir, state, scene, classes)
    finally:
        bar.close()

    wall = wall_before + time.perf_counter() - t_start
    result = _write_outputs(scene, out_dir, driver, accumulators, state, wall, resumed, target_error)
    # The result is safely on disk; the checkpoint is now only a cost.
    try:
        os.unlink(ckpt_path)
    except FileNotFoundError:
        pass
    return result


_PHASES = ("warmup", "production")


def relative_errors(accumulators):
    """``{scalar: err / |value|}`` of every error-carrying scalar of the accumulators (inf if unknown)."""
    from ..analysis.convergence import headline
    out = {}
    for acc in (accumulators or {}).values():
        try:
            scalars = acc.result().scalars()
        except InputError:          # no steady frame yet
            continue
        for name, value, err, _ in headline(scalars):
            rel = abs(err / value) if value and np.isfinite(err) else float("inf")
            out[name] = rel
    return out


def check_target_error(target_error, scene):
    """``target_error`` as ``{scalar: relative error}`` over the scene's error-carrying scalars.

    Parameters
    ----------
    target_error : None, float or dict
        One relative error for every scalar, or ``{scalar: relative error}``.
    scene : Scene

    Returns
    -------
    dict or None

    Raises
    ------
    shearjam.errors.InputError
        A target that is not a positive finite number, or a scalar that none
        of the scene's observables gives with an error (the known ones named).
    """
    if target_error is None:
        return None
    from ..analysis import observables as reg
    known = [name for obs in scene.observables for name in reg.get(obs).scalars
             if f"{name}_err" in reg.get(obs).scalars and f"{name}_n_eff" in reg.get(obs).scalars]
    items = target_error.items() if isinstance(target_error, dict) else [(name, target_error) for name in known]
    out = {}
    for name, value in items:
        if name not in known:
            raise InputError(f"target_error names {name!r}, not an error-carrying scalar of the scene's "
                             f"observables {','.join(scene.observables)} (known: {', '.join(known)})")
        try:
            value = float(value)
        except (TypeError, ValueError):
            value = float("nan")
        if not (np.isfinite(value) and value > 0):
            raise InputError(f"target_error for {name} must be a positive relative error, got {target_error}")
        out[name] = value
    if not out:
        raise InputError(f"target_error names no scalar (known: {', '.join(known) or 'none'})")
    return out


def msd_window_hi(scene, target_error=None):
    """Upper end (strain) of the D/rate window: fixed at the full run's cap in a target-error run.

    ``min(max_msd_strain, production_strain / min_blocks)`` with the
    estimator's ``min_blocks`` (4), the window an uninterrupted run of the
    whole ``production_strain`` would use; without a target the estimator is
    given ``max_msd_strain`` and caps it at what the run supports.
    """
    if target_error is None:
        return float(scene.max_msd_strain)
    from ..analysis.msd import TransverseMSD
    min_blocks = TransverseMSD.__init__.__kwdefaults__["min_blocks"]
    hi = min(scene.max_msd_strain, scene.production_strain / min_blocks)
    # a run too short for any lag past the window's lower end 1: D/rate stays capped (never reached)
    return float(hi if hi > 1.0 else scene.max_msd_strain)


def load_pilot(pilot, scene, target_error):
    """Pilot runs' error laws ``{scalar: {"amplitude", "dof", "strain"}}`` for a target-error run, or None.

    ``pilot`` is a finished scene folder (``result.json`` and
    ``convergence.csv``), a list of such folders (runs of one state point,
    e.g. several seeds: their laws are pooled, ``A^2`` averaged with their
    degrees of freedom, which add up;
    :func:`~shearjam.analysis.convergence.pool_laws`), or such a dict
    already; D/rate records below ``4 x`` the run's fixed window (a narrower
    window) are left out of its law.

    Raises
    ------
    shearjam.errors.InputError
        A pilot without a target, a folder without a finished result or
        ``convergence.csv``, or a pilot of another state point (N, phi, rate).
    """
    if pilot is None:
        return None
    if target_error is None:
        raise InputError("pilot is used only with target_error (the stop at a target error)")
    if isinstance(pilot, dict):
        return {k: dict(v) for k, v in pilot.items() if k in target_error}
    import pandas as pd
    from ..analysis.convergence import pilot_amplitudes, pool_laws
    folders = [pilot] if isinstance(pilot, (str, os.PathLike)) else list(pilot)
    if not folders:
        raise InputError("pilot names no folder")
    laws = []
    for one in folders:
        folder = os.fspath(one)
        done = load_result(folder) if os.path.isdir(folder) else None
        conv_path = os.path.join(folder, "convergence.csv")
        if done is None or not os.path.exists(conv_path):
            raise InputError(f"pilot {folder} holds no finished scene with a convergence.csv")
        theirs = done["scene"]
        for key in ("n", "phi", "rate"):
            if not np.isclose(float(theirs[key]), float(getattr(scene, key)), rtol=1e-9, atol=0.0):
                raise InputError(f"pilot {folder} is another state point ({key} {theirs[key]} against "
                                 f"{getattr(scene, key)})")
        lo = {"D_over_rate": 4.0 * msd_window_hi(scene, target_error) * (1 - 1e-9)}
        laws.append(pilot_amplitudes(pd.read_csv(conv_path), done["observables"], lo))
    return {k: v for k, v in pool_laws(laws).items() if k in target_error}


def target_status(accumulators, targets, d_window_hi=float("inf"), pilot=None):
    """Whether every targeted scalar has reached its target, from its current and smoothed error.

    Parameters
    ----------
    accumulators : dict
        The scene's accumulators.
    targets : dict
        ``{scalar: target relative error}`` (:func:`check_target_error`).
    d_window_hi : float
        Upper end of the D/rate window (strain): D/rate counts only once its
        window is not capped, and its convergence records below
        ``min_blocks x d_window_hi`` (a narrower window) are left out of the fit.
    pilot : dict, optional
        A pilot's error laws (:func:`load_pilot`): the smoothed error is then
        the law pooled over pilot and run
        (:func:`~shearjam.analysis.convergence.pooled_amplitude` of the pilot's
        last record and the run's current error, each ``rel_err sqrt(strain)``,
        the run's degrees of freedom from its ``X_ci95``), and it and the
        run's own error decide.

    Returns
    -------
    dict
        ``reached`` (bool), ``rel_err`` ``{scalar: current relative error}``,
        ``smoothed`` ``{scalar: A / sqrt(strain)}``, the law fitted to all the
        scalar's convergence records (:func:`~shearjam.analysis.convergence.fit_amplitude`),
        pooled with the pilot's where one is given.

    Notes
    -----
    The stop needs both: the smoothed error, because a run's own error
    scatters by 10-20 % from one record to the next and stopping at the first
    time a noisy estimate crosses the target stops early; the current one,
    so that the error reported at the stop is at most the target.  With a
    pilot the smoothed error is the pooled law, and the run's own error is
    still required: with the pooled law alone, 1 of 8 runs (four 128-strain
    pilots, docs/errors.md section 6) stopped with its own error 1.3 % above
    the target, which the issue does not allow.  Both are functions of the
    checkpointed state, so a resumed run stops at the same checkpoint.
    """
    from ..analysis.convergence import error_dof, fit_amplitude, headline, pooled_amplitude
    rel, smoothed, reached = {}, {}, bool(targets)
    seen = set()
    for acc in (accumulators or {}).values():
        try:
            res = acc.result()
        except InputError:          # no steady frame yet
            continue
        scalars = res.scalars()
        conv = getattr(res, "convergence", None)
        for name, value, err, _ in headline(scalars):
            if name not in targets:
                continue
            seen.add(name)
            rel[name] = abs(err / value) if value and np.isfinite(err) else float("inf")
            lo = 1.0
            if name == "D_over_rate":
                lo = max(lo, 4.0 * d_window_hi * (1 - 1e-9))
                if scalars.get("D_over_rate_window_capped", False):
                    rel[name] = float("inf")     # not yet the estimator the run is meant to have
            rows = conv[conv.observable == name] if conv is not None else None
            law = (pilot or {}).get(name)
            if rows is not None and len(rows) and np.isfinite(rel[name]):
                g = float(rows.strain.iloc[-1])
                if law is None:
                    amp = fit_amplitude(rows.strain, rows.rel_err, lo)
                else:
                    # the pilot's law is its last record's (predict_strain): pool it with the run's
                    # current error, the same quantity, each weighted by its degrees of freedom
                    own = rel[name] * np.sqrt(g) if g >= lo else float("nan")
                    amp = pooled_amplitude(law["amplitude"], law["dof"], own,
                                           error_dof(err, scalars.get(f"{name}_ci95", np.nan)))
                smoothed[name] = amp / np.sqrt(g) if g > 0 else float("nan")
            else:
                smoothed[name] = float("nan")
            # the run's own error too, so that the error it reports at the stop is at most the target
            ok = rel[name] <= targets[name] and smoothed[name] <= targets[name]
            reached = reached and bool(ok)
    return {"reached": reached and seen == set(targets), "rel_err": rel, "smoothed": smoothed}


def _errors_text(rel, target, strain, wall_per_strain=float("nan"), production_strain=float("inf")):
    """Progress-bar text: each relative error, and the strain and wall time projected to the target.

    Parameters
    ----------
    rel : dict
        ``{scalar: relative error}`` now.
    target : float or dict
        Target relative error, or ``{scalar: target}``.
    strain : float
        Production strain done.
    wall_per_strain : float
        Wall seconds per unit production strain (this session's pace).
    production_strain : float
        Where the run ends anyway.

    Notes
    -----
    The projection uses the 1/sqrt(strain) law of the slowest scalar: the
    target is reached at ``strain (worst error / its target)^2``; the run stops at
    ``production_strain`` if that comes first (then the text says so).
    """
    if not rel:
        return ""
    targets = target if isinstance(target, dict) else {k: target for k in rel}
    ratios = {k: v / targets[k] for k, v in rel.items() if k in targets}
    worst = max(ratios.values()) if ratios else float("nan")
    # inf: no error yet (e.g. D/rate before the run supports its fixed window)
    parts = " ".join(f"{k} {100 * v:.2g}%" if np.isfinite(v) else f"{k} -" for k, v in rel.items())
    shown = (f"{100 * target:.2g}%" if not isinstance(target, dict)
             else "targets" if len(set(targets.values())) > 1 else f"{100 * next(iter(targets.values())):.2g}%")
    if np.isfinite(worst) and worst > 1:
        at = strain * worst ** 2
        stop = min(at, production_strain)
        left = (stop - strain) * wall_per_strain
        when = f" in ~{_duration(left)}" if np.isfinite(left) else ""
        if at <= production_strain:
            parts += f" -> {shown} at production strain ~{at:.3g}{when}"
        else:
            full = (at - strain) * wall_per_strain
            at_pace = f" (~{_duration(full)} at this pace)" if np.isfinite(full) else ""
            parts += (f" -> {shown} at strain ~{at:.3g}{at_pace}, beyond the production strain "
                      f"{production_strain:.3g} (ends{when})")
    elif np.isfinite(worst):
        parts += f" -> {shown} reached"
    return " | " + parts


def _duration(seconds):
    """``'42 s'``, ``'3.5 min'``, ``'2.1 h'``, ``'1.6 d'``."""
    seconds = max(0.0, float(seconds))
    for unit, size in (("d", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= 2 * size:
            return f"{seconds / size:.2g} {unit}"
    return f"{seconds:.2g} s"


def _checkpoint_classes(scene, target_error=None):
    """The classes a checkpoint of ``scene`` may hold: its accumulators' and their helpers'."""
    from ..analysis._steady import StrainAxis
    from ..analysis.blocks import BlockSums
    return {StrainAxis, BlockSums} | {type(acc) for acc in make_accumulators(scene, target_error).values()}


def check_stability(scene):
    """Reject a time step the simulator deems unstable for the scene's (k, alpha, eta, phi).

    The driver's own explicit-Euler check (:func:`shearjam.simulate.check_time_step`:
    the largest eigenvalue of the contact Hessian of the scene's initial
    packing), without building a driver or taking a step.

    Returns
    -------
    float
        The largest stable time step of the initial packing, t0.

    Raises
    ------
    shearjam.errors.NumericalInstabilityError
        Naming dt, the limit and a stable value.
    """
    sim = _sim()
    atoms = sim.random_packing(scene.n, scene.phi, seed=scene.seed)
    return sim.check_time_step(atoms, scene.dt, k=scene.k, alpha=scene.alpha, eta=scene.eta)


def _sim():
    import shearjam.simulate as sim
    return sim


def relaxed_packing(scene):
    """The scene's random packing, relaxed at rate 0.

    :func:`shearjam.simulate.relax` (overdamped, at the scene's dt) until the
    largest force on a disk is below ``relax_force_tol`` or ``relax_steps``
    steps have run; hitting the cap issues a
    :class:`~shearjam.errors.ConvergenceWarning`.

    Returns
    -------
    atoms : ase.Atoms
        With a :class:`SoftDisks` calculator attached and strain 0.
    info : dict
        ``steps`` run and the final ``max_force`` (k d0).
    """
    sim = _sim()
    atoms = sim.random_packing(scene.n, scene.phi, seed=scene.seed)
    atoms.calc = sim.SoftDisks(k=scene.k, alpha=scene.alpha)
    res = sim.relax(atoms, force_tol=scene.relax_force_tol, max_steps=scene.relax_steps, dt=scene.dt,
                    eta=scene.eta, check_every=_RELAX_CHUNK)
    atoms.info["shear_strain"] = 0.0
    return atoms, {"steps": res.steps, "max_force": res.max_force}


_RELAX_CHUNK = 500


def _initial_state(scene):
    """Relaxed packing and a fresh driver at the scene's rate, as a checkpoint state."""
    t0 = time.perf_counter()
    atoms, relax = relaxed_packing(scene)
    driver = _sim().OverdampedShear(atoms, scene.rate, dt=scene.dt, eta=scene.eta)
    return {"format": _CHECKPOINT_FORMAT, "scene": scene.to_dict(), "phase": "warmup",
            "phase_steps_done": 0, "driver": driver.state_dict(), "accumulators": None,
            "relax": relax, "wall_s": time.perf_counter() - t0}


def _block_steps(scene):
    """Steps per driver call: about half a second of work, at most one checkpoint interval.

    Depends only on the scene, never on wall time, so resumed and uninterrupted
    runs make the same sequence of calls; a checkpoint is written at the end
    of the first block that crosses each multiple of the checkpoint interval.
    """
    return max(1, min(int(2.5e7 / scene.n), scene.checkpoint_steps))


def make_accumulators(scene, target_error=None):
    """The on-the-fly accumulators of the scene's observables, keyed by observable name.

    Built by the observable registry (:mod:`shearjam.analysis.observables`)
    from the scene's parameters.  The warm-up has already been run and
    discarded, so no accumulator discards anything more (``discard_strain=0``).
    With ``target_error`` the D/rate window is fixed (:func:`msd_window_hi`).
    """
    from ..analysis import observables as reg
    return reg.make_accumulators(scene.observables, scene_settings(scene, target_error))


def scene_settings(scene, target_error=None):
    """The :class:`~shearjam.analysis.observables.Settings` of a scene's accumulators."""
    from ..analysis.observables import Settings
    return Settings(rate=scene.rate, discard_strain=0.0, seed=scene.seed, stiffness=scene.k,
                    mobile_threshold=scene.mobile_threshold, msd_window=(1.0, msd_window_hi(scene, target_error)))


def _sample(driver, scene, accumulators, compiled=True):
    """Attach the accumulators to the driver at the scene's intervals (compiled records where offered)."""
    from ..analysis.sampling import attach
    return attach(driver, accumulators, {name: scene.interval_steps(name) for name in accumulators},
                  compiled=compiled)


def _write_outputs(scene, out_dir, driver, accumulators, state, wall, resumed, target_error=None):
    from .._version import __version__
    from ..analysis import observables as reg
    from .atomic import atomic_write_bytes, atomic_write_csv
    L = float(driver.atoms.cell[0, 0])
    observables = {"L": L}
    series_files = []
    settings = scene_settings(scene, target_error)
    convergence = []
    for name, acc in (accumulators or {}).items():
        entry = reg.get(name)
        res = acc.result()
        if getattr(res, "convergence", None) is not None:
            convergence.append(res.convergence)
        for key, value in res.scalars().items():
            observables[key] = bool(value) if isinstance(value, (bool, np.bool_)) else float(value)
        if entry.series:
            atomic_write_csv(os.path.join(out_dir, entry.series), entry.table(res))
            series_files.append(entry.series)
        for fname, data in (entry.extra_files(res, settings) if entry.extra_files else {}).items():
            atomic_write_bytes(os.path.join(out_dir, fname), data)
            series_files.append(fname)
    if convergence:
        import pandas as pd
        atomic_write_csv(os.path.join(out_dir, "convergence.csv"), pd.concat(convergence, ignore_index=True))
        series_files.append("convergence.csv")
    provenance = {
        "shearjam_version": __version__, "git_commit": code_revision(), "python": sys.version.split()[0],
        "host": platform.node(), "seed": scene.seed,
        "steps": int(scene.total_steps), "warmup_steps": int(scene.warmup_steps),
        "production_steps": int(scene.production_steps), "relax_steps": int(state["relax"]["steps"]),
        "relax_max_force": state["relax"]["max_force"],
        "strain": float(driver.strain), "wall_s": float(wall), "resumed": bool(resumed),
        "production_steps_done": int(state["phase_steps_done"]) if state["phase"] == "production" else 0,
        "target_reached": bool(state.get("target_reached", False)),
        "target_error": target_error,
        **({"target_pilot": state["target_pilot"], "target_pooled_rel_err": state.get("target_pooled_rel_err")}
           if state.get("target_pilot") else {}),
        "series": series_files, "checksums": file_checksums(out_dir, series_files),
    }
    result = {"scene": scene.to_dict(), "provenance": provenance, "observables": observables}
    atomic_write_json(os.path.join(out_dir, RESULT_FILE), result)
    return result


def _bar(progress, scene, state):
    done = state["phase_steps_done"] + (scene.warmup_steps if state["phase"] == "production" else 0)
    return progress_bar(progress, total=scene.total_steps, initial=done, desc=scene.name, unit="step",
                        unit_scale=True, leave=False, smoothing=0.1)
