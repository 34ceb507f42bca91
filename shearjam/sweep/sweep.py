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

Cost model: a scene takes ``steps = strain / (rate dt)`` steps of ~N x 20 ns
each, so one unit of strain at rate 1e-5 (dt = 0.1) is 10^6 steps: low rates
are where the time goes, which is why their strain is set separately.

Every scene runs in its own folder ``OUT/<scene.name>/``; a finished scene
(``result.json`` present) is skipped when the sweep is run again, a partial
one resumes from its last checkpoint, and ``OUT/results.csv`` (all finished
scenes, one row each) is rewritten atomically after each scene.
"""

import concurrent.futures as cf
import math
import multiprocessing
import os
from dataclasses import dataclass, field

import pandas as pd

from ..errors import InputError, ShearjamError
from ._progress import progress_bar
from .atomic import atomic_write_csv
from .scene import Scene, load_toml

__all__ = ["Sweep", "run_sweep", "collect_results"]

RESULTS_FILE = "results.csv"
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
    """

    base: dict
    phi: list
    rate: list
    seeds: list = field(default_factory=lambda: [1])
    production_strain: object = None
    max_steps: int = None

    @classmethod
    def from_toml(cls, path):
        """Read a sweep file (see the module docstring)."""
        return cls.from_dict(load_toml(path), source=str(path))

    @classmethod
    def from_dict(cls, data, *, source="sweep"):
        """Build a sweep from the parsed TOML mapping; rejects unknown keys and tables."""
        allowed = {"scene", "grid", "production_strain", "limits"}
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
            sweep.scenes()  # validate every scene now, not hours into the run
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


def run_sweep(sweep, out_dir, *, workers=1, scheduler=None, progress=True, runner=None,
              dask_kwargs=None):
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
        ``None``: a local process pool (spawned workers).  ``"local"``: a
        dask.distributed ``LocalCluster`` with ``workers`` single-threaded
        workers.  Any other string: the address of a running Dask scheduler
        (e.g. ``"tcp://10.0.0.1:8786"``, or one started by dask-jobqueue).
        A ``Client`` is used as is.
    progress : bool
        Show a progress bar (on stderr) weighted by each scene's cost.
    runner : callable, optional
        ``runner(scene, folder, progress=False) -> dict`` (a picklable,
        module-level function); default :func:`shearjam.sweep.runner.run_scene`.
    dask_kwargs : dict, optional
        Extra arguments for ``LocalCluster`` when ``scheduler="local"``
        (e.g. ``{"processes": False}``).

    Returns
    -------
    pandas.DataFrame
        One row per finished scene (also written to ``OUT/results.csv``).

    Raises
    ------
    ShearjamError
        After all other scenes have run, if any scene failed (naming the
        first failure); finished scenes are kept, so a rerun retries only the
        failed ones.
    """
    if not isinstance(sweep, Sweep):
        sweep = Sweep.from_toml(sweep)
    if runner is None:
        from .runner import run_scene as runner
    workers = int(workers)
    if workers < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    out_dir = os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    scenes = sweep.scenes()
    todo = []
    for scene in scenes:
        folder = os.path.join(out_dir, scene.name)
        check_scene_folder(scene, folder)
        if not is_finished(folder):
            todo.append(scene)
    # Longest scenes first: the pool's tail is then short.
    todo.sort(key=lambda s: -s.cost)
    bar = progress_bar(progress, total=sum(s.cost for s in todo), unit="particle-step", unit_scale=True,
                       smoothing=0.05, desc=f"sweep ({len(scenes) - len(todo)}/{len(scenes)} scenes done before)")

    def done(scene):
        bar.update(scene.cost)
        bar.set_postfix_str(f"last {scene.name}", refresh=False)
        collect_results(out_dir, scenes, write=True)

    failed = {}
    try:
        if not todo:
            pass
        elif scheduler is not None:
            _run_dask(todo, out_dir, runner, workers, scheduler, dask_kwargs or {}, done, failed)
        elif workers == 1:
            for scene in todo:
                # one bar (the sweep's) is readable; per-scene bars would interleave with it
                _settle(scene, lambda: runner(scene, os.path.join(out_dir, scene.name), progress=False),
                        done, failed)
        else:
            _run_pool(todo, out_dir, runner, workers, done, failed)
    finally:
        bar.close()
    table = collect_results(out_dir, scenes, write=True)
    if failed:
        first, why = next(iter(failed.items()))
        raise ShearjamError(f"{len(failed)} of {len(todo)} scenes failed (the others are in "
                            f"{os.path.join(out_dir, RESULTS_FILE)}); first: {first}: {why}")
    return table


def _run_pool(todo, out_dir, runner, workers, done, failed):
    # Spawned (not forked) workers: numba, threads and Dask do not survive fork.
    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    ctx = multiprocessing.get_context(method)
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = {pool.submit(runner, scene, os.path.join(out_dir, scene.name), progress=False): scene
                   for scene in todo}
        for future in cf.as_completed(futures):
            _settle(futures[future], future.result, done, failed)


def _settle(scene, get_result, done, failed):
    """Record one finished task: done(scene), or its error in ``failed`` (other scenes go on)."""
    try:
        get_result()
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as exc:  # noqa: BLE001 - reported for every failed scene at the end
        failed[scene.name] = f"{type(exc).__name__}: {exc}"
    else:
        done(scene)


def _run_dask(todo, out_dir, runner, workers, scheduler, dask_kwargs, done, failed):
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
            _settle(scene_of[fut.key], fut.result, done, failed)
    finally:
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()


def is_finished(folder):
    """Whether the scene in ``folder`` has written its result."""
    return os.path.exists(os.path.join(folder, "result.json"))


def check_scene_folder(scene, folder):
    """Refuse to reuse a folder that holds a different scene.

    The scene's parameters are stored in ``folder/scene.toml`` when it starts;
    a sweep file edited between runs (say, a longer strain) must not silently
    mix old and new results.
    """
    path = os.path.join(folder, "scene.toml")
    if not os.path.exists(path):
        return
    try:
        old = Scene.from_toml(path)
    except InputError as exc:
        raise InputError(f"{folder} holds an unreadable scene.toml ({exc}); remove the folder") from None
    if old != scene:
        diff = [k for k, v in scene.to_dict().items() if old.to_dict().get(k) != v]
        raise InputError(f"{folder} holds a scene with different {', '.join(diff)}; "
                         "use another --out or remove that folder")


def collect_results(out_dir, scenes=None, *, write=True):
    """Combine the ``result.json`` of every finished scene into one table.

    Parameters
    ----------
    out_dir : str
        The sweep's output folder.
    scenes : list of Scene, optional
        Keep only these (default: every scene folder found).
    write : bool
        Also write ``out_dir/results.csv`` atomically.
    """
    import json
    if scenes is None:
        names = sorted(d for d in os.listdir(out_dir) if is_finished(os.path.join(out_dir, d)))
    else:
        names = [s.name for s in scenes]
    rows = []
    for name in names:
        path = os.path.join(out_dir, name, "result.json")
        if os.path.exists(path):
            with open(path) as fh:
                rows.append(flatten_result(json.load(fh)))
    table = pd.DataFrame(rows)
    if write:
        atomic_write_csv(os.path.join(out_dir, RESULTS_FILE), table)
    return table


def flatten_result(result):
    """One table row from a scene's ``result.json``.

    The sections (``scene``, ``provenance``, ``observables``) are merged into
    one flat row; lists become comma-separated strings; a key met twice with
    different values keeps its section as a prefix (``provenance.seed``).
    """
    row = {}
    # scene parameters first, then what was measured, then how
    order = ["scene", "observables", "provenance"]
    keys = [k for k in order if k in result] + [k for k in result if k not in order]
    for key in keys:
        value = result[key]
        items = value.items() if isinstance(value, dict) else [(key, value)]
        for k2, v2 in items:
            if isinstance(v2, (list, tuple)):
                v2 = ",".join(map(str, v2))
            if isinstance(v2, dict):
                continue  # nested detail stays in result.json
            if k2 in row and row[k2] != v2:
                k2 = f"{key}.{k2}"
            row[k2] = v2
    lead = [k for k in ("phi", "rate", "seed", "n") if k in row]
    return {**{k: row[k] for k in lead}, **{k: v for k, v in row.items() if k not in lead}}
