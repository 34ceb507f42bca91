"""Checkpoint cost: the plain-data npz of shearjam._state against a pickle of the same state.

The state is a real scene's (driver + all four accumulators after a short
production run).  Best of 5 for each; the pickle is written with fsync too.

    PYTHONPATH=. python benchmarks/bench_checkpoint.py [N]     # default N = 1024

Prints one JSON line: sizes (bytes) and save/load times (s) of both formats.
"""
import json
import os
import pickle
import sys
import tempfile
import time

from shearjam import _state
from shearjam.sweep.runner import _initial_state, make_accumulators, _checkpoint_classes
from shearjam.sweep.scene import Scene
from shearjam.simulate import OverdampedShear
n = int(sys.argv[1]) if len(sys.argv) > 1 else 1024
scene = Scene(n=n, phi=0.85, rate=1e-2, warmup_strain=0.0, production_strain=2.0, relax_steps=200)
state = _initial_state(scene)
driver = OverdampedShear.from_state_dict(state["driver"])
accs = make_accumulators(scene)
for name, acc in accs.items():
    driver.observe(acc, scene.interval_steps(name))
driver.run(scene.production_steps)
state.update(driver=driver.state_dict(), accumulators=accs)
classes = _checkpoint_classes(scene)
d = tempfile.mkdtemp()


def best(f, k=5):
    t = []
    for _ in range(k):
        t0 = time.perf_counter(); f(); t.append(time.perf_counter() - t0)
    return min(t)
p_npz = os.path.join(d, "c.npz"); p_pkl = os.path.join(d, "c.pkl")
t_save = best(lambda: _state.save(p_npz, state, classes))
t_load = best(lambda: _state.load(p_npz, classes))


def save_pkl():
    with open(p_pkl, "wb") as fh:
        pickle.dump(state, fh, protocol=pickle.HIGHEST_PROTOCOL); fh.flush(); os.fsync(fh.fileno())
t_psave = best(save_pkl)


def load_pkl():
    with open(p_pkl, "rb") as fh:
        return pickle.load(fh)


t_pload = best(load_pkl)
out = {"n": n, "npz_bytes": os.path.getsize(p_npz), "pickle_bytes": os.path.getsize(p_pkl),
       "npz_save_s": t_save, "npz_load_s": t_load, "pickle_save_s": t_psave, "pickle_load_s": t_pload}
print(json.dumps(out))
