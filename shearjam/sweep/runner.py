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
    the requested time series only.

A ``kill -9`` at any moment loses at most the work since the last
checkpoint; rerunning resumes from it.  The run is split into blocks of a fixed
number of steps that depend only on the scene (never on wall time), so an
interrupted and resumed run follows exactly the same sequence of driver calls
as an uninterrupted one and gives the same numbers.  While it runs, the folder
is locked (``.lock``, see :class:`~shearjam.sweep.folder.SceneLock`): a second
process running the same scene stops with a line naming the holder.
"""

import io
import os
import platform
import sys
import time

import numpy as np

from ..errors import InputError
from .._atomic import atomic_write_json, atomic_write_text
from ._progress import progress_bar
from .folder import (CHECKPOINT_FILE, RESULT_FILE, SCENE_FILE, SceneLock, check_scene_folder, file_checksums,
                     load_checkpoint, load_result, make_folder, remove_temporaries, save_checkpoint)
from .scene import Scene

__all__ = ["run_scene", "relaxed_packing", "check_stability", "load_result"]

_CHECKPOINT_FORMAT = 2


def run_scene(scene, out_dir, progress=True):
    """Run (or resume, or just read back) one scene.

    Parameters
    ----------
    scene : Scene or str
        The scene, or the path of its TOML file.
    out_dir : str or os.PathLike
        The scene's folder (created).  If it holds a finished result, that
        result is returned without running anything.
    progress : bool
        Show a tqdm progress bar on stderr (strain done, steps/s, ETA).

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
    out_dir = os.fspath(out_dir)
    make_folder(out_dir)
    check_scene_folder(scene, out_dir)
    done = load_result(out_dir)
    if done is None:
        with SceneLock(out_dir):
            remove_temporaries(out_dir)  # left by a killed writer; we hold the lock
            done = load_result(out_dir)  # finished by the lock's previous holder?
            if done is None:
                return _run_locked(scene, out_dir, progress)
    # Finished: nothing writes here any more, so no lock is needed (the folder may be read-only).
    remove_temporaries(out_dir)
    return done


def _run_locked(scene, out_dir, progress):
    """Run or resume ``scene`` in ``out_dir``, whose lock this process holds."""
    if not os.path.exists(os.path.join(out_dir, SCENE_FILE)):
        atomic_write_text(os.path.join(out_dir, SCENE_FILE), scene.to_toml())

    ckpt_path = os.path.join(out_dir, CHECKPOINT_FILE)
    classes = _checkpoint_classes(scene)
    state = load_checkpoint(out_dir, scene, classes)
    if state is not None and state.get("format") != _CHECKPOINT_FORMAT:
        raise InputError(f"{ckpt_path} was written by another shearjam version; remove it to restart")
    t_start = time.perf_counter()
    if state is None:
        state = _initial_state(scene)
        save_checkpoint(out_dir, state, scene, classes)
    resumed = state["phase_steps_done"] > 0 or state["phase"] != "warmup"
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
                accumulators = make_accumulators(scene)
            if phase == "production":
                for name, acc in accumulators.items():
                    driver.observe(acc, scene.interval_steps(name))
            while state["phase_steps_done"] < phase_steps:
                block = min(_block_steps(scene), phase_steps - state["phase_steps_done"])
                driver.run(block)
                state["phase_steps_done"] += block
                bar.update(block)
                bar.set_postfix_str(f"strain {driver.strain:.3g}/{scene.warmup_strain + scene.production_strain:.3g}",
                                    refresh=False)
                done = state["phase_steps_done"]
                crossed = done // scene.checkpoint_steps != (done - block) // scene.checkpoint_steps
                if crossed or done == phase_steps:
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
    result = _write_outputs(scene, out_dir, driver, accumulators, state, wall, resumed)
    # The result is safely on disk; the checkpoint is now only a cost.
    try:
        os.unlink(ckpt_path)
    except FileNotFoundError:
        pass
    return result


_PHASES = ("warmup", "production")


def _checkpoint_classes(scene):
    """The classes a checkpoint of ``scene`` may hold: its accumulators' and their helpers'."""
    from ..analysis._steady import StrainAxis
    from ..analysis.blocks import BlockSums
    return {StrainAxis, BlockSums} | {type(acc) for acc in make_accumulators(scene).values()}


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


def make_accumulators(scene):
    """The on-the-fly accumulators of the scene's observables, keyed by observable name.

    The warm-up has already been run and discarded, so no accumulator
    discards anything more (``discard_strain=0``).
    """
    import shearjam.analysis as ana
    accs = {}
    if "msd" in scene.observables:
        accs["msd"] = ana.TransverseMSD(rate=scene.rate, discard_strain=0.0,
                                        window=(1.0, scene.max_msd_strain))
    if "corr" in scene.observables:
        accs["corr"] = ana.VelocityCorrelation(rate=scene.rate, discard_strain=0.0, seed=scene.seed)
    if "stress" in scene.observables:
        accs["stress"] = ana.FlowCurve(rate=scene.rate, discard_strain=0.0, stiffness=scene.k)
    if "mobile" in scene.observables:
        accs["mobile"] = ana.MobileClusters(rate=scene.rate, discard_strain=0.0,
                                            threshold=scene.mobile_threshold)
    return accs


def _write_outputs(scene, out_dir, driver, accumulators, state, wall, resumed):
    from .._version import __version__
    from .atomic import atomic_write_bytes, atomic_write_csv
    L = float(driver.atoms.cell[0, 0])
    observables = {"L": L}
    series_files = []
    for name, acc in (accumulators or {}).items():
        res = acc.result()
        for key, value in res.scalars().items():
            observables[key] = bool(value) if isinstance(value, (bool, np.bool_)) else float(value)
        table = _SERIES[name](res)
        atomic_write_csv(os.path.join(out_dir, f"{name}.csv"), table)
        series_files.append(f"{name}.csv")
        if name == "mobile" and res.snapshot is not None:
            snap = res.snapshot
            buf = io.BytesIO()
            np.savez_compressed(buf, positions=snap["positions"], box=np.asarray(snap["box"], float),
                                mobile=snap["mobile"], labels=snap["labels"], radii=snap["radii"],
                                strain=snap["strain"], rate=scene.rate)
            atomic_write_bytes(os.path.join(out_dir, "snapshot.npz"), buf.getvalue())
            series_files.append("snapshot.npz")
    provenance = {
        "shearjam_version": __version__, "python": sys.version.split()[0],
        "host": platform.node(), "seed": scene.seed,
        "steps": int(scene.total_steps), "warmup_steps": int(scene.warmup_steps),
        "production_steps": int(scene.production_steps), "relax_steps": int(state["relax"]["steps"]),
        "relax_max_force": state["relax"]["max_force"],
        "strain": float(driver.strain), "wall_s": float(wall), "resumed": bool(resumed),
        "series": series_files, "checksums": file_checksums(out_dir, series_files),
    }
    result = {"scene": scene.to_dict(), "provenance": provenance, "observables": observables}
    atomic_write_json(os.path.join(out_dir, RESULT_FILE), result)
    return result


#: Observable -> the time series / table written as ``<observable>.csv``.
_SERIES = {
    "msd": lambda res: res.msd,              # strain, lag_time, lag_frames, msd, n_origins
    "corr": lambda res: res.table,           # x, C, C_norm (= C(x)/C(0)), C_norm_err
    "stress": lambda res: res.series,        # strain, time, pressure, shear_stress
    "mobile": lambda res: res.sizes,         # cluster size histogram: size, count
}


def _bar(progress, scene, state):
    done = state["phase_steps_done"] + (scene.warmup_steps if state["phase"] == "production" else 0)
    return progress_bar(progress, total=scene.total_steps, initial=done, desc=scene.name, unit="step",
                        unit_scale=True, leave=False, smoothing=0.1)
