"""A process-pool sweep and its processes: workers die with the sweep (kill -9, SIGTERM),
Ctrl-C stops at once and writes results.csv, a dead worker does not fail every scene.

The stand-in runners below (tests only) sleep or kill their own worker instead of simulating.
"""

import json
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

from shearjam.errors import ShearjamError
from shearjam.sweep.sweep import run_sweep

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks"))
from fault_probe import descendants, gone, wait_gone  # noqa: E402 - the probe's /proc helpers

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

SWEEP_TOML = """
[scene]
n = 32
observables = ["stress"]
[grid]
phi = [0.80, 0.86]
rate = [1e-2, 1e-1]
[production_strain]
default = 1.0
"""


def _standin(scene, folder):
    os.makedirs(folder, exist_ok=True)
    result = {"scene": scene.to_dict(), "provenance": {"pid": os.getpid()},
              "observables": {"pressure": scene.phi * scene.rate}}
    with open(os.path.join(folder, "result.json"), "w") as fh:
        json.dump(result, fh)
    return result


def sleepy_runner(scene, folder, progress=False):
    """phi 0.80 finishes at once; phi 0.86 records its pid and sleeps (a long scene)."""
    os.makedirs(folder, exist_ok=True)
    if scene.phi == 0.86:
        with open(os.path.join(folder, "worker.pid"), "w") as fh:
            fh.write(str(os.getpid()))
        time.sleep(120)
    return _standin(scene, folder)


def dies_once_runner(scene, folder, progress=False):
    """One scene kills its worker the first time (as the out-of-memory killer would)."""
    os.makedirs(folder, exist_ok=True)
    marker = os.path.join(folder, "died")
    if scene.phi == 0.86 and scene.rate == 1e-1 and not os.path.exists(marker):
        open(marker, "w").close()
        os.kill(os.getpid(), signal.SIGKILL)
    return _standin(scene, folder)


def always_dies_runner(scene, folder, progress=False):
    """One scene kills its worker every time."""
    if scene.phi == 0.86 and scene.rate == 1e-1:
        os.kill(os.getpid(), signal.SIGKILL)
    return _standin(scene, folder)


_SWEEP_MAIN = """
import sys
sys.path.insert(0, sys.argv[1])
import test_sweep_processes as t
import shearjam.sweep.runner as r
r.run_scene = t.sleepy_runner  # the sweep's default runner, in this process and (pickled by name) in workers
r.check_stability = lambda scene: None  # the stand-in does not simulate; skip importing the simulator
from shearjam.cli import main
sys.exit(main(["sweep", sys.argv[2], "--out", sys.argv[3], "--workers", "2", "--no-progress"]))
"""


def _start_sweep(tmp_path):
    sweep_file = tmp_path / "sweep.toml"
    sweep_file.write_text(SWEEP_TOML)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", _SWEEP_MAIN, os.path.dirname(__file__), str(sweep_file),
                             str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    pid_files = [out / name / "worker.pid" for name in ("phi0.8600_rate1.00e-02_seed1",
                                                         "phi0.8600_rate1.00e-01_seed1")]
    deadline = time.time() + 60
    while time.time() < deadline and not all(p.exists() and p.read_text() for p in pid_files):
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    workers = [int(p.read_text()) for p in pid_files]
    assert all(not gone(w) for w in workers)
    return proc, out, workers


def test_kill_9_of_the_sweep_kills_its_workers(tmp_path):
    proc, out, workers = _start_sweep(tmp_path)
    below = descendants(proc.pid)
    assert set(workers) <= set(below)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate()  # reaps it and closes its pipes
    assert wait_gone(below, 10) == [], "processes of the pool outlived their sweep"


@pytest.mark.parametrize("sig, status, said", [(signal.SIGINT, 130, "interrupted"),
                                               (signal.SIGTERM, 143, "terminated (SIGTERM)")])
def test_ctrl_c_or_sigterm_stops_at_once_and_writes_results(tmp_path, sig, status, said):
    proc, out, workers = _start_sweep(tmp_path)
    t0 = time.time()
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)  # as a terminal does: the whole process group
    else:
        os.kill(proc.pid, sig)
    try:
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == status, err
    assert time.time() - t0 < 10
    assert f"{said}: 2 of 4 scenes finished" in err and "run the same command again to resume" in err, err
    assert "Traceback" not in err, err
    table = pd.read_csv(out / "results.csv")
    assert sorted(table.phi) == [0.80, 0.80]
    assert wait_gone(workers, 10) == []


def test_one_dead_worker_does_not_fail_the_sweep(tmp_path):
    (tmp_path / "sweep.toml").write_text(SWEEP_TOML)
    table = run_sweep(tmp_path / "sweep.toml", tmp_path / "out", workers=2, progress=False,
                      runner=dies_once_runner)
    assert len(table) == 4
    assert (tmp_path / "out" / "phi0.8600_rate1.00e-01_seed1" / "died").exists()


def test_a_scene_that_always_kills_its_worker_fails_alone(tmp_path):
    (tmp_path / "sweep.toml").write_text(SWEEP_TOML)
    with pytest.raises(ShearjamError, match=r"1 of 4 scenes failed .*phi0.8600_rate1.00e-01_seed1: its "
                                            r"worker process died 3 times"):
        run_sweep(tmp_path / "sweep.toml", tmp_path / "out", workers=2, progress=False,
                  runner=always_dies_runner)
    assert len(pd.read_csv(tmp_path / "out" / "results.csv")) == 3
