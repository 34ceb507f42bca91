"""Sweeps: a grid of scenes (phi x rate x seed) run in parallel, resumably.

A sweep file is TOML::

    [scene]                        # defaults shared by every scene (see Scene)
    n = 1024
    dt = 0.1
    warmup_strain = 1.0
    observables = ["msd", "corr", "stress"]

    [grid]
    phi = [0.80, 0.82, 0.83, 0.85, 0.86, 0.88]
    rate = [1e-4, 1e-3, 1e-2, 1e-1]
    seed = [1]                     # or seeds = 3 for seeds 1, 2, 3

    # Production strain per rate: a number, or a table keyed by the rate
    # written as a string, with a default; optionally capped by max_steps.
    [production_strain]
    default = 20.0
    "1e-4" = 5.0

    [limits]
    max_steps = 2_000_000          # production_strain = min(strain, max_steps * rate * dt)

    # Relative one-sigma error wanted per observable (optional).  Used by
    # ``shearjam sweep FILE --estimate [--pilot DIR]`` to plan each scene's
    # production strain from pilot runs; production_strain stays the cap.
    [target_error]
    D_over_rate = 0.03
    xi = 0.05
    pressure = 0.01
    shear_stress = 0.01

With a ``[target_error]`` table every scene stops at its targets (the
runner's early stop, :func:`shearjam.sweep.runner.run_scene` with
``target_error``: checked at checkpoint boundaries, once every targeted
scalar's current and smoothed relative errors are at most its target) or at
its ``production_strain``, whichever comes first; without one, scenes run to
their ``production_strain``.

Cost model: a scene takes ``steps = strain / (rate dt)`` steps of ~N x 20 ns
each, so one unit of strain at rate 1e-5 (dt = 0.1) is 10^6 steps: low rates
are where the time goes, which is why their strain is set separately.

Every scene runs in its own folder ``OUT/<scene.name>/`` (see
:mod:`shearjam.sweep.folder`); a finished scene (``result.json`` present and
verified against its checksums) is skipped when the sweep is run again, a
partial one resumes from its last checkpoint, and ``OUT/results.csv`` (all
finished scenes, one row each) is rewritten atomically after each scene.

Faults: a scene that fails does not stop the others; a damaged finished scene
is reported, not rerun; a scene another process is running is left to it; a
pool worker that dies is replaced; Ctrl-C or SIGTERM stops the workers at
once, writes ``results.csv`` and raises :class:`SweepInterrupted`.
"""

import functools
import math
import os
from dataclasses import dataclass, field

import pandas as pd

from .._atomic import atomic_write_csv
from ..errors import InputError, ShearjamError
from ._progress import progress_bar
from .folder import (RESULTS_FILE, SceneBusyError, check_scene_folder, collect_results, flatten_result,
                     is_finished, load_result, make_folder, remove_temporaries)
from .scene import Scene, load_toml

__all__ = ["Sweep", "run_sweep", "collect_results", "flatten_result", "SweepInterrupted", "error_scalars"]

SWEEP_COPY = "sweep.toml"


@dataclass
class Sweep:
    """A grid of scenes.

    Parameters
    ----------
    base : dict
        Scene parameters shared by all scenes (keys of :class:`Scene`).
    phi, rate : list of float
        The grid.
    seeds : list of int
        Seeds; every (phi, rate) is run once per seed.
    production_strain : float or dict
        A number, or ``{"default": s, "<rate>": s_rate, ...}`` (keys compared
        as floats).  Overrides ``base['production_strain']``.
    max_steps : int or None
        Cap on production steps: strain = min(strain, max_steps rate dt).
    target_error : dict or None
        Relative one-sigma error wanted per scalar (``D_over_rate``, ``xi``,
        ``pressure``, ``shear_stress``, ``mobile_fraction``), for planning.
    """

    base: dict
    phi: list
    rate: list
    seeds: list = field(default_factory=lambda: [1])
    production_strain: object = None
    max_steps: int = None
    target_error: dict = None

    @classmethod
    def from_toml(cls, path):
        """Read a sweep file (see the module docstring)."""
        return cls.from_dict(load_toml(path), source=str(path))

    @classmethod
    def from_dict(cls, data, *, source="sweep"):
        """Build a sweep from the parsed TOML mapping; rejects unknown keys and tables."""
        allowed = {"scene", "grid", "production_strain", "limits", "target_error"}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise InputError(f"{source}: unknown key(s)/table(s) {', '.join(map(repr, unknown))}; "
                             f"allowed: {', '.join(sorted(allowed))}")
        base = dict(data.get("scene", {}))
        grid = data.get("grid")
        if not isinstance(grid, dict):
            raise InputError(f"{source}: missing [grid] table with phi and rate lists")
        grid_unknown = sorted(set(grid) - {"phi", "rate", "seed", "seeds"})
        if grid_unknown:
            raise InputError(f"{source}: unknown key(s) in [grid]: {', '.join(map(repr, grid_unknown))}")
        for key in ("phi", "rate"):
            if key in base:
                raise InputError(f"{source}: {key} belongs in [grid], not [scene]")
            values = grid.get(key)
            if not isinstance(values, list) or not values:
                raise InputError(f"{source}: [grid] {key} must be a non-empty list")
        if "seed" in base:
            raise InputError(f"{source}: seed belongs in [grid] (seed = [...] or seeds = N)")
        if "seed" in grid and "seeds" in grid:
            raise InputError(f"{source}: give [grid] seed (a list) or seeds (a count), not both")
        seeds = grid.get("seed", [1])
        if "seeds" in grid:
            count = grid["seeds"]
            if not isinstance(count, int) or count < 1:
                raise InputError(f"{source}: [grid] seeds must be a positive integer, got {count!r}")
            seeds = list(range(1, count + 1))
        if isinstance(seeds, int):
            seeds = [seeds]
        strain = data.get("production_strain", base.pop("production_strain", None))
        limits = data.get("limits", {})
        limits_unknown = sorted(set(limits) - {"max_steps"})
        if limits_unknown:
            raise InputError(f"{source}: unknown key(s) in [limits]: {', '.join(map(repr, limits_unknown))}")
        max_steps = limits.get("max_steps")
        if max_steps is not None and (not isinstance(max_steps, int) or max_steps < 1):
            raise InputError(f"{source}: [limits] max_steps must be a positive integer, got {max_steps!r}")
        sweep = cls(base=base, phi=[float(p) for p in grid["phi"]],
                    rate=[float(r) for r in grid["rate"]], seeds=[int(s) for s in seeds],
                    production_strain=strain, max_steps=max_steps)
        try:
            scenes = sweep.scenes()  # validate every scene now, not hours into the run
            sweep.target_error = _check_targets(data.get("target_error"), scenes[0].observables)
        except InputError as exc:
            raise InputError(f"{source}: {exc}") from None
        return sweep

    def strain_for_rate(self, rate):
        """Production strain of the scenes at ``rate`` (table lookup, then the max_steps cap)."""
        table = self.production_strain
        if table is None:
            strain = float(self.base.get("production_strain", Scene.production_strain))
        elif isinstance(table, dict):
            strain = None
            for key, value in table.items():
                if key == "default":
                    continue
                try:
                    key_rate = float(key)
                except ValueError:
                    raise InputError(f"production_strain key {key!r} is neither 'default' nor a rate") from None
                if math.isclose(key_rate, rate, rel_tol=1e-9):
                    strain = float(value)
            if strain is None:
                if "default" not in table:
                    raise InputError(f"production_strain has no entry for rate {rate:g} and no default")
                strain = float(table["default"])
        else:
            strain = float(table)
        if self.max_steps is not None:
            dt = float(self.base.get("dt", Scene.dt))
            strain = min(strain, self.max_steps * rate * dt)
        return strain

    def scenes(self):
        """Every scene of the grid, ordered by phi, then rate, then seed."""
        out = []
        for phi in self.phi:
            for rate in self.rate:
                for seed in self.seeds:
                    data = dict(self.base, phi=phi, rate=rate, seed=seed,
                                production_strain=self.strain_for_rate(rate))
                    out.append(Scene.from_dict(data, source=f"scene phi={phi:g} rate={rate:g} seed={seed}"))
        names = [s.name for s in out]
        if len(set(names)) != len(names):
            raise InputError("two scenes of the grid have the same folder name (duplicate phi, rate or seed?)")
        return out

    def cost_table(self, ns_per_particle_step=20.0):
        """Estimated cost of each scene: steps, particle-steps and seconds on one core.

        Parameters
        ----------
        ns_per_particle_step : float
            Simulator speed to assume (measure it with ``benchmarks/bench_step.py``).
        """
        rows = []
        for s in self.scenes():
            rows.append({"scene": s.name, "phi": s.phi, "rate": s.rate, "seed": s.seed,
                         "production_strain": s.production_strain, "steps": s.total_steps,
                         "particle_steps": s.cost,
                         "seconds_one_core": s.cost * ns_per_particle_step * 1e-9})
        return pd.DataFrame(rows)


def error_scalars(observables):
    """Scalars with a statistical error (``name`` and ``name_err``) that ``observables`` report."""
    from ..analysis import observables as registry
    out = []
    for name in observables:
        scalars = registry.get(name).scalars
        out += [s for s in scalars if f"{s}_err" in scalars]
    return out


def _check_targets(targets, observables):
    """The ``[target_error]`` table as {scalar: relative error}, or None; InputError naming a bad entry."""
    if targets is None:
        return None
    if not isinstance(targets, dict) or not targets:
        raise InputError("[target_error] must be a table of scalar = relative error, e.g. D_over_rate = 0.03")
    known = error_scalars(observables)
    out = {}
    for name, value in targets.items():
        if name not in known:
            raise InputError(f"[target_error] {name!r} is not an error-carrying scalar of the observables "
                             f"{list(observables)}; choose from {', '.join(known)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 < value < math.inf):
            raise InputError(f"[target_error] {name} must be a positive relative error (0.03 for 3 %), "
                             f"got {value!r}")
        out[name] = float(value)
    return out


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped a sweep; the finished scenes are in ``results.csv``.

    A ``KeyboardInterrupt``, so code that stops on Ctrl-C still stops.

    Attributes
    ----------
    finished, total : int
        Scenes finished (now or before) and scenes in the sweep.
    results_path : str
        The ``results.csv`` written for the finished scenes.
    note : str
        Empty, or why ``results.csv`` could not be written.
    """

    def __init__(self, finished, total, results_path, note=""):
        super().__init__(f"{finished} of {total} scenes finished")
        self.finished, self.total, self.results_path, self.note = finished, total, results_path, note


def run_sweep(sweep, out_dir, *, workers=1, scheduler=None, progress=True, runner=None,
              dask_kwargs=None, order="longest"):
    """Run every scene of a sweep that has not finished yet.

    Parameters
    ----------
    sweep : Sweep or str or os.PathLike
        The sweep, or the path of its TOML file.
    out_dir : str or os.PathLike
        Output folder; one sub-folder per scene and the combined ``results.csv``.
    workers : int
        Parallel scenes.  With ``workers=1`` and no scheduler the scenes run in
        this process, one after another.
    scheduler : None, str or dask.distributed.Client
        ``None``: a local process pool (spawned workers, which die with this
        process).  ``"local"``: a dask.distributed ``LocalCluster`` with
        ``workers`` single-threaded workers.  Any other string: the address of
        a running Dask scheduler (e.g. ``"tcp://10.0.0.1:8786"``, or one
        started by dask-jobqueue).  A ``Client`` is used as is.
    progress : bool
        Show a progress bar (on stderr) weighted by each scene's cost.
    runner : callable, optional
        ``runner(scene, folder, progress=False) -> dict`` (a picklable,
        module-level function); default :func:`shearjam.sweep.runner.run_scene`.
    dask_kwargs : dict, optional
        Extra arguments for ``LocalCluster`` when ``scheduler="local"``
        (e.g. ``{"processes": False}``).
    order : {"longest", "shortest"}
        Which scenes start first, by estimated cost.  ``"longest"`` (default)
        keeps the pool's tail short; ``"shortest"`` finishes the most scenes
        per hour, for a campaign spread over interrupted sessions (the long
        scenes resume from their checkpoints next time).

    Returns
    -------
    pandas.DataFrame
        One row per finished scene (also written to ``OUT/results.csv``).

    Raises
    ------
    ShearjamError
        After all other scenes have run, if any scene failed, is damaged
        (a finished scene whose files do not match their checksums; it is
        reported, not rerun) or is being run by another process; finished
        scenes are kept, so a rerun retries only those.
    SweepInterrupted
        On Ctrl-C (or SIGTERM turned into ``KeyboardInterrupt``): the workers
        are stopped at once, ``results.csv`` holds the finished scenes, and
        running the sweep again resumes.
    shearjam.errors.OutputError
        ``results.csv`` or a folder cannot be written (read-only, disk full).
    """
    if not isinstance(sweep, Sweep):
        sweep = Sweep.from_toml(sweep)
    if runner is None:
        from .runner import run_scene as runner
        if sweep.target_error:
            # a partial of a module-level function pickles, so spawned workers and Dask get it
            runner = functools.partial(runner, target_error=dict(sweep.target_error))
    if order not in ("longest", "shortest"):
        raise InputError(f"order must be 'longest' or 'shortest', got {order!r}")
    workers = int(workers)
    if workers < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    out_dir = os.fspath(out_dir)
    make_folder(out_dir)
    scenes = sweep.scenes()
    results_path = os.path.join(out_dir, RESULTS_FILE)
    rows = {}      # scene name -> results row, for every verified finished scene
    failed = {}    # scene name -> one line: why it failed or why its result is not trusted
    busy = {}      # scene name -> the other process running it
    todo = []
    for scene in scenes:
        folder = os.path.join(out_dir, scene.name)
        check_scene_folder(scene, folder)
        if not is_finished(folder):
            todo.append(scene)
            continue
        try:
            rows[scene.name] = flatten_result(load_result(folder))
        except InputError as exc:
            failed[scene.name] = f"damaged: {exc}"
        else:
            remove_temporaries(folder)  # nothing writes in a finished folder
    # Longest first: the pool's tail is then short; shortest first: most scenes done per hour.
    todo.sort(key=lambda s: s.cost if order == "shortest" else -s.cost)

    def write_results():
        table = pd.DataFrame([rows[s.name] for s in scenes if s.name in rows])
        atomic_write_csv(results_path, table)
        return table

    bar = progress_bar(progress, total=sum(s.cost for s in todo), unit="particle-step", unit_scale=True,
                       smoothing=0.05, desc=f"sweep ({len(rows)}/{len(scenes)} scenes done before)")

    def settle(scene, get_result):
        """Record one finished task; a failing scene never stops the others."""
        try:
            get_result()
            result = load_result(os.path.join(out_dir, scene.name))
        except (KeyboardInterrupt, SystemExit):
            raise
        except SceneBusyError as exc:
            busy[scene.name] = exc.holder or str(exc)
            return
        except Exception as exc:  # noqa: BLE001 - reported for every failed scene at the end
            failed[scene.name] = f"{type(exc).__name__}: {exc}"
            return
        bar.update(scene.cost)
        bar.set_postfix_str(f"last {scene.name}", refresh=False)
        if result is not None:
            rows[scene.name] = flatten_result(result)
            write_results()

    try:
        if not todo:
            pass
        elif scheduler is not None:
            _run_dask(todo, out_dir, runner, workers, scheduler, dask_kwargs or {}, settle)
        elif workers == 1:
            for scene in todo:
                # one bar (the sweep's) is readable; per-scene bars would interleave with it
                settle(scene, lambda: runner(scene, os.path.join(out_dir, scene.name), progress=False))
        else:
            from ._pool import run_in_pool
            run_in_pool(todo, out_dir, runner, workers, settle, failed)
    except KeyboardInterrupt:
        note = ""
        try:
            write_results()
        except ShearjamError as exc:
            note = str(exc)
        raise SweepInterrupted(len(rows), len(scenes), results_path, note) from None
    finally:
        bar.close()
    table = write_results()
    problems = []
    if failed:
        first, why = next(iter(failed.items()))
        problems.append(f"{len(failed)} of {len(scenes)} scenes failed (the others are in {results_path}); "
                        f"first: {first}: {why}")
    if busy:
        first, holder = next(iter(busy.items()))
        problems.append(f"{len(busy)} scene(s) are being run by another process (first: {first}, {holder}); "
                        "run the sweep again once it has finished")
    if problems:
        raise ShearjamError("; ".join(problems))
    return table


def _run_dask(todo, out_dir, runner, workers, scheduler, dask_kwargs, settle):
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise InputError("--scheduler needs dask.distributed: pip install 'shearjam[dask]'") from None
    cluster = None
    own_client = False
    if isinstance(scheduler, str):
        if scheduler == "local":
            import logging
            kwargs = {"n_workers": workers, "threads_per_worker": 1, "dashboard_address": None,
                      "silence_logs": logging.ERROR}
            kwargs.update(dask_kwargs)
            cluster = LocalCluster(**kwargs)
            client = Client(cluster)
        else:
            client = Client(scheduler)
        own_client = True
    else:
        client = scheduler
    try:
        futures = []
        scene_of = {}
        for scene in todo:
            # pure=False: a scene has side effects (its folder); never deduplicate.
            fut = client.submit(runner, scene, os.path.join(out_dir, scene.name), progress=False,
                                pure=False, key=f"scene-{scene.name}")
            futures.append(fut)
            scene_of[fut.key] = scene
        for fut in as_completed(futures):
            settle(scene_of[fut.key], fut.result)
    finally:
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()
