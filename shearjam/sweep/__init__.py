"""Scenes, sweeps and the main job.

- :class:`Scene` -- one simulation (N, phi, rate, ..., observables), from TOML or flags;
- :func:`run_scene` -- run it resumably (checkpoints, atomic outputs, provenance);
- :class:`Sweep`, :func:`run_sweep` -- a phi x rate x seed grid on local
  processes or a Dask cluster, with a combined ``results.csv``;
- :func:`run_demo` -- the demo sweep, the collapse fits and the paper's figures.
"""

from .folder import load_result
from .scene import OBSERVABLES, Scene
from .sweep import Sweep, SweepInterrupted, collect_results, run_sweep


def __getattr__(name):
    # runner, demo and figures import the simulator, the analysis or matplotlib: only on use
    if name in ("run_scene", "relaxed_packing", "check_stability"):
        from . import runner
        return getattr(runner, name)
    if name == "run_demo":
        from .demo import run_demo
        return run_demo
    if name in ("write_figures", "fit_diffusion_vs_xi", "aggregate_seeds"):
        from . import figures
        return getattr(figures, name)
    raise AttributeError(f"module 'shearjam.sweep' has no attribute {name!r}")


__all__ = ["Scene", "OBSERVABLES", "Sweep", "SweepInterrupted", "run_sweep", "collect_results", "run_scene",
           "relaxed_packing", "load_result", "check_stability", "run_demo", "write_figures",
           "fit_diffusion_vs_xi", "aggregate_seeds"]
