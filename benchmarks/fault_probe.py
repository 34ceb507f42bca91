"""Fault probes on a small sweep: kills, signals, corruption, a full disk, two sweeps at once.

Runs the real ``shearjam`` command on a small sweep (4 scenes of N = 128 by
default) and, for each probe, checks what a user must be able to rely on:

- ``kill -9`` / SIGTERM / Ctrl-C of the sweep's main process leaves no process
  of the pool behind; SIGTERM and Ctrl-C exit 143 / 130 within seconds, with
  ``results.csv`` written and a line saying how to resume;
- ``kill -9`` of one pool worker does not fail the sweep;
- a full disk (ENOSPC injected at an early random fsync, in ``shearjam run``
  and in the sweep) and a read-only file system give one line and exit 2, no
  traceback, no temporary file left, and the scene resumes afterwards;
- a second sweep on the same folder leaves the scenes the first is running to
  it and names the holder;
- after all of that, resuming gives results equal, byte for byte, to an
  uninterrupted sweep, and no temporary file is left;
- a checkpoint with flipped bytes, a checkpoint of another scene and a pickle
  checkpoint are refused with one line (the pickle is never loaded);
- damaged finished scenes (truncated, zeroed, deleted series; result.json
  without observables, of the wrong JSON type, not JSON) are reported with one
  line naming the file.

Usage::

    python benchmarks/fault_probe.py [--repeats 2] [--n 128] [--keep DIR] [--seed 0]

Prints a table (probe -> outcome) and, last, one JSON line
``{"probes": ..., "passed": ..., "failed": ..., ...}``; exits 1 if any probe failed.
"""

import argparse
import csv
import json
import os
import pickle
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

SWEEP = """
[scene]
n = {n}
warmup_strain = 0.5
observables = ["msd", "corr", "stress"]
relax_steps = 1000
checkpoint_strain = 0.5
[grid]
phi = [0.84, 0.86]
rate = [1e-2, 2e-2]
[production_strain]
default = 8.0
"""

# a wrapper running the CLI with a fault injected into the os module
_INJECT = """
import errno, os, random, sys
sys.path.insert(0, {root!r})
kind, after = sys.argv[1], int(sys.argv[2])
calls = [0]
def inject(real, match=None):
    def wrapped(*args, **kwargs):
        calls[0] += 1
        if calls[0] > after and (match is None or match in str(args[0])):
            code = errno.ENOSPC if kind == "enospc" else errno.EROFS
            raise OSError(code, os.strerror(code))
        return real(*args, **kwargs)
    return wrapped
if kind == "enospc":
    os.fsync = inject(os.fsync)
else:
    os.open = inject(os.open, match=sys.argv[3])
from shearjam.cli import main
sys.exit(main(sys.argv[4:]))
"""

_HOLD_LOCK = """
import sys, time
sys.path.insert(0, {root!r})
from shearjam.sweep.folder import SceneLock
with SceneLock(sys.argv[1]):
    print("locked", flush=True)
    time.sleep(600)
"""


class Marker:
    """Unpickling this creates a file: proof that loading a checkpoint ran code."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _cli(*args):
    return [sys.executable, "-m", "shearjam", *args]


def _run(cmd, timeout=900):
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=timeout)
    return proc.returncode, proc.stdout, proc.stderr


def _one_line(err):
    lines = [line for line in err.splitlines() if line.strip()]
    return len(lines) == 1 and "Traceback" not in err


def descendants(pid):
    parent = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as fh:
                    parent[int(entry)] = int(fh.read().rsplit(")", 1)[1].split()[1])
            except (FileNotFoundError, ProcessLookupError, ValueError):
                pass
    out, frontier = [], [pid]
    while frontier:
        frontier = [c for c, p in parent.items() if p in frontier]
        out += frontier
    return out


def gone(pid):
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def wait_gone(pids, seconds):
    deadline = time.time() + seconds
    while time.time() < deadline and not all(gone(p) for p in pids):
        time.sleep(0.05)
    return [p for p in pids if not gone(p)]


def _is_worker(pid):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            return b"spawn_main" in fh.read()
    except FileNotFoundError:
        return False


def _lock_holder(folder):
    """The pid in ``folder/.lock``, or None (no lock file, or not readable yet)."""
    try:
        with open(os.path.join(folder, ".lock")) as fh:
            return int(fh.read().split()[1])
    except (OSError, IndexError, ValueError):
        return None


def _wait_running(out, proc, seconds=300):
    """Wait until ``proc`` (or a process below it) runs a scene of ``out`` and has checkpointed it.

    Lock files and checkpoints left by earlier killed runs do not count.
    """
    deadline = time.time() + seconds
    while time.time() < deadline and proc.poll() is None:
        ours = {proc.pid, *descendants(proc.pid)}
        for d in (_scene_dirs(out) if os.path.isdir(out) else []):
            folder = os.path.join(out, d)
            try:
                if _lock_holder(folder) in ours and (os.path.getmtime(os.path.join(folder, "checkpoint.npz"))
                                                     >= os.path.getmtime(os.path.join(folder, ".lock"))):
                    return True
            except FileNotFoundError:
                pass  # the scene just finished, or has not checkpointed yet
        time.sleep(0.02)
    return False


def _start_sweep(sweep_file, out, workers=2):
    return subprocess.Popen(_cli("sweep", sweep_file, "--out", out, "--workers", str(workers), "--no-progress"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
                            start_new_session=True)


def _scene_dirs(out):
    return sorted(d for d in os.listdir(out) if os.path.isdir(os.path.join(out, d)))


def _compare(ref, out, names=None):
    """'' if every scene of ``out`` equals ``ref`` (observables, series bytes), else why not."""
    for name in names or _scene_dirs(ref):
        a, b = os.path.join(ref, name), os.path.join(out, name)
        ra = json.load(open(os.path.join(a, "result.json")))
        try:
            rb = json.load(open(os.path.join(b, "result.json")))
        except FileNotFoundError:
            return f"{name}: no result"
        if json.dumps(ra["observables"], sort_keys=True) != json.dumps(rb["observables"], sort_keys=True):
            return f"{name}: observables differ"
        for series in ra["provenance"]["series"]:
            if open(os.path.join(a, series), "rb").read() != open(os.path.join(b, series), "rb").read():
                return f"{name}/{series} differs"
    return ""


def _temporaries(out):
    found = []
    for dirpath, _, files in os.walk(out):
        found += [os.path.join(dirpath, f) for f in files if f.endswith(".tmp")]
    return found


class Probes:
    def __init__(self):
        self.rows = []

    def record(self, probe, ok, detail=""):
        self.rows.append((probe, "pass" if ok else "FAIL", detail))
        print(f"  {probe:<56} {'pass' if ok else 'FAIL'}  {detail}", flush=True)


def probe_signal(probes, name, sweep_file, out, sig, expect_rc, rng, target="main"):
    proc = _start_sweep(sweep_file, out)
    try:
        if not _wait_running(out, proc):
            _, err = proc.communicate()
            probes.record(name, False, f"sweep ended before the fault (rc {proc.returncode}): {err[-200:]}")
            return
        time.sleep(rng.uniform(0.0, 1.0))
        below = descendants(proc.pid)
        t0 = time.time()
        if target == "worker":
            workers = [p for p in below if _is_worker(p)]
            if not workers:
                probes.record(name, False, "no worker found")
                return
            os.kill(rng.choice(workers), signal.SIGKILL)
        elif sig == signal.SIGINT:
            os.killpg(proc.pid, sig)
        else:
            os.kill(proc.pid, sig)
        _, err = proc.communicate(timeout=900 if target == "worker" else 30)
        took = time.time() - t0
        left = wait_gone(below, 10) if target != "worker" else []
        problems = []
        if expect_rc is not None and proc.returncode != expect_rc:
            problems.append(f"rc {proc.returncode} (expected {expect_rc}): {err.strip()[-200:]}")
        if left:
            problems.append(f"{len(left)} process(es) of the pool left running")
        if sig in (signal.SIGINT, signal.SIGTERM) and target == "main":
            if took > 10:
                problems.append(f"took {took:.1f} s to stop")
            if "run the same command again to resume" not in err or not _one_line(err):
                problems.append(f"message: {err.strip()[-200:]!r}")
            if not os.path.exists(os.path.join(out, "results.csv")):
                problems.append("no results.csv")
        probes.record(name, not problems, "; ".join(problems) or f"rc {proc.returncode}, stopped in {took:.1f} s")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def probe_disk_full_run(probes, base, ref_dir, scene_name, rng):
    """ENOSPC at the k-th fsync of ``shearjam run`` (scene.toml, checkpoints, results), then resume."""
    scene_toml = os.path.join(ref_dir, scene_name, "scene.toml")
    out = os.path.join(base, "disk-full-run")
    for i in range(3):
        after = rng.randint(0, 6)
        folder = os.path.join(out, scene_name)
        rc, _, err = _run([sys.executable, "-c", _INJECT.format(root=ROOT), "enospc", str(after), out,
                           "run", scene_toml, "--out", folder, "--no-progress"])
        ok = rc == 2 and _one_line(err) and "No space left on device" in err and not _temporaries(out)
        probes.record(f"full disk in shearjam run #{i + 1}", ok, f"after {after} fsyncs: rc {rc}, "
                      f"{err.strip()[-100:]}")
    rc, _, err = _run(_cli("run", scene_toml, "--out", os.path.join(out, scene_name), "--no-progress"))
    diff = _compare(ref_dir, out, names=[scene_name]) if rc == 0 else f"rc {rc}: {err.strip()[-150:]}"
    probes.record("resume == uninterrupted, after full disks", diff == "", diff)


def probe_resumed(probes, label, sweep_file, ref, work):
    """Finish the sweep in ``work``; it must equal ``ref`` byte for byte and hold no temporary file."""
    rc, _, err = _run(_cli("sweep", sweep_file, "--out", work, "--workers", "2", "--no-progress"))
    diff = _compare(ref, work) if rc == 0 else f"rc {rc}: {err.strip()[-150:]}"
    left = _temporaries(work)
    if left:
        diff += f" temporaries left: {', '.join(left[:3])}"
    probes.record(f"resume == uninterrupted, {label}", not diff, diff)


def probe_injected(probes, name, kind, sweep_file, out, rng):
    # early enough to hit a write even when little work is left (results.csv is always written)
    after = rng.randint(0, 3)
    code = _INJECT.format(root=ROOT)
    rc, _, err = _run([sys.executable, "-c", code, kind, str(after), out, "sweep", sweep_file, "--out", out,
                       "--no-progress"])
    why = "No space left on device" if kind == "enospc" else "Read-only file system"
    problems = []
    if rc != 2:
        problems.append(f"rc {rc}")
    if not _one_line(err) or why not in err:
        problems.append(f"message: {err.strip()[-200:]!r}")
    if _temporaries(out):
        problems.append(f"temporaries left: {_temporaries(out)[:2]}")
    probes.record(name, not problems, "; ".join(problems) or f"fault after {after} calls: {err.strip()[:90]}")


def probe_two_sweeps(probes, sweep_file, out):
    first = _start_sweep(sweep_file, out, workers=1)
    try:
        if not _wait_running(out, first):
            probes.record("two sweeps, one folder", False, "first sweep ended too early")
            return
        second = _start_sweep(sweep_file, out, workers=1)
        _, err2 = second.communicate(timeout=900)
        _, err1 = first.communicate(timeout=900)
        problems = []
        # each runs what the other does not hold; one that meets a held scene names its holder
        named = (f"being run by another process (first:" in err2 and f"pid {first.pid} " in err2) or \
                (f"being run by another process (first:" in err1 and f"pid {second.pid} " in err1)
        if not named:
            problems.append(f"no holder named: first said {err1.strip()[-150:]!r}, second {err2.strip()[-150:]!r}")
        for label, proc, err in (("first", first, err1), ("second", second, err2)):
            if proc.returncode not in (0, 2) or "Traceback" in err or (proc.returncode and not _one_line(err)):
                problems.append(f"{label} sweep rc {proc.returncode}: {err.strip()[-150:]}")
        probes.record("two sweeps, one folder", not problems, "; ".join(problems) or
                      f"rc {first.returncode}/{second.returncode}, holder named")
    finally:
        for proc in (first,):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


def probe_checkpoints(probes, base, ref_dir, scene_name, rng):
    """Flipped bytes, a foreign checkpoint and a pickle checkpoint in ``shearjam run``."""
    scene_toml = os.path.join(ref_dir, scene_name, "scene.toml")
    folder = os.path.join(base, "ckpt", scene_name)
    proc = subprocess.Popen(_cli("run", scene_toml, "--out", folder, "--no-progress"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=_env())
    ckpt = os.path.join(folder, "checkpoint.npz")
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None and not os.path.exists(ckpt):
        time.sleep(0.02)
    time.sleep(rng.uniform(0.3, 1.0))
    if proc.poll() is not None:
        probes.record("checkpoint: made by kill -9", False, "the run finished before the kill")
        return
    proc.kill()
    proc.wait()
    good = open(ckpt, "rb").read()
    probes.record("checkpoint: made by kill -9", True, f"{len(good)} bytes")
    for i in range(6):
        at = rng.randrange(len(good))
        bad = bytearray(good)
        bad[at] ^= 1 << rng.randrange(8)
        open(ckpt, "wb").write(bytes(bad))
        rc, _, err = _run(_cli("run", scene_toml, "--out", folder, "--no-progress"))
        ok = rc == 2 and _one_line(err) and not os.path.exists(os.path.join(folder, "result.json"))
        probes.record(f"checkpoint: flipped byte {i + 1}", ok, f"byte {at}: rc {rc}, {err.strip()[-110:]}")
    # another scene's checkpoint, in a folder without scene.toml
    other = os.path.join(base, "ckpt", "other")
    os.makedirs(other, exist_ok=True)
    open(os.path.join(other, "checkpoint.npz"), "wb").write(good)
    other_toml = os.path.join(base, "other.toml")
    lines = [("seed = 7" if line.startswith("seed =") else line) for line in open(scene_toml).read().splitlines()]
    open(other_toml, "w").write("\n".join(lines) + "\n")
    rc, _, err = _run(_cli("run", other_toml, "--out", other, "--no-progress"))
    probes.record("checkpoint: of another scene", rc == 2 and _one_line(err) and "another scene" in err,
                  f"rc {rc}, {err.strip()[-110:]}")
    # a pickle where the checkpoint should be
    marker = os.path.join(base, "code-ran")
    open(ckpt, "wb").write(pickle.dumps({"format": 1, "x": Marker(marker)}))
    rc, _, err = _run(_cli("run", scene_toml, "--out", folder, "--no-progress"))
    probes.record("checkpoint: a pickle", rc == 2 and _one_line(err) and not os.path.exists(marker),
                  f"rc {rc}, code ran: {os.path.exists(marker)}, {err.strip()[-80:]}")
    # the good checkpoint resumes to the uninterrupted result
    open(ckpt, "wb").write(good)
    rc, _, err = _run(_cli("run", scene_toml, "--out", folder, "--no-progress"))
    diff = _compare(ref_dir, os.path.dirname(folder), names=[scene_name]) if rc == 0 else f"rc {rc}"
    probes.record("checkpoint: resume == uninterrupted", diff == "", diff)


def probe_damage(probes, base, ref_dir, sweep_file, rng):
    def truncate(p):
        data = open(p, "rb").read()
        open(p, "wb").write(data[: rng.randrange(len(data))])

    def zero(p):
        open(p, "wb").write(bytes(os.path.getsize(p)))

    def no_observables(p):
        data = json.load(open(p))
        del data["observables"]
        json.dump(data, open(p, "w"))

    damage = [("truncated msd.csv", "msd.csv", truncate), ("zeroed stress.csv", "stress.csv", zero),
              ("deleted corr.csv", "corr.csv", os.unlink), ("result.json without observables", "result.json",
                                                             no_observables),
              ("result.json of the wrong type", "result.json", lambda p: open(p, "w").write("[]")),
              ("result.json not JSON", "result.json", lambda p: open(p, "w").write('{"scene"'))]
    for label, name, act in damage:
        out = os.path.join(base, "damage", label.replace(" ", "_"))
        shutil.copytree(ref_dir, out)
        victim = rng.choice(_scene_dirs(out))
        path = os.path.join(out, victim, name)
        act(path)
        rc, _, err = _run(_cli("sweep", sweep_file, "--out", out, "--no-progress"))
        rows = list(csv.DictReader(open(os.path.join(out, "results.csv"))))
        ok = rc == 2 and _one_line(err) and path in err and len(rows) == len(_scene_dirs(out)) - 1
        probes.record(f"damaged: {label}", ok, f"rc {rc}, {len(rows)} rows, {err.strip()[-100:]}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=2, help="repeats of each kill/signal probe")
    parser.add_argument("--n", type=int, default=128, help="disks per scene")
    parser.add_argument("--seed", type=int, default=0, help="seed of the fault timing and positions")
    parser.add_argument("--keep", default=None, help="work in this folder and keep it (default: a temporary one)")
    args = parser.parse_args(argv)
    if not sys.platform.startswith("linux"):
        sys.exit("fault_probe.py reads /proc: Linux only")
    rng = random.Random(args.seed)
    base = args.keep or tempfile.mkdtemp(prefix="shearjam-faults-")
    os.makedirs(base, exist_ok=True)
    sweep_file = os.path.join(base, "sweep.toml")
    with open(sweep_file, "w") as fh:
        fh.write(SWEEP.format(n=args.n))
    probes = Probes()
    t0 = time.time()
    try:
        ref = os.path.join(base, "ref")
        rc, _, err = _run(_cli("sweep", sweep_file, "--out", ref, "--workers", "2", "--no-progress"))
        probes.record("reference sweep", rc == 0, f"rc {rc} {err.strip()[-100:]}")
        if rc != 0:
            raise SystemExit(err)
        # kills and signals, one after another on one folder, then disk faults; then resume
        work = os.path.join(base, "work-signals")
        for i in range(args.repeats):
            probe_signal(probes, f"kill -9 of the sweep #{i + 1}", sweep_file, work, signal.SIGKILL, None, rng)
            probe_signal(probes, f"SIGTERM of the sweep #{i + 1}", sweep_file, work, signal.SIGTERM, 143, rng)
            probe_signal(probes, f"Ctrl-C (SIGINT to group) #{i + 1}", sweep_file, work, signal.SIGINT, 130, rng)
        probe_injected(probes, "full disk during the sweep", "enospc", sweep_file, work, rng)
        probe_injected(probes, "read-only file system", "erofs", sweep_file, work, rng)
        probe_resumed(probes, "after kills, signals, disk faults", sweep_file, ref, work)
        # one pool worker killed: the sweep must carry on to the end by itself
        work = os.path.join(base, "work-worker")
        probe_signal(probes, "kill -9 of one pool worker", sweep_file, work, signal.SIGKILL, 0, rng, target="worker")
        probe_resumed(probes, "after a dead worker", sweep_file, ref, work)
        work = os.path.join(base, "work-two")
        probe_two_sweeps(probes, sweep_file, work)
        probe_resumed(probes, "after two sweeps at once", sweep_file, ref, work)
        probe_disk_full_run(probes, base, ref, _scene_dirs(ref)[1], rng)
        probe_checkpoints(probes, base, ref, _scene_dirs(ref)[0], rng)
        probe_damage(probes, base, ref, sweep_file, rng)
    finally:
        if args.keep is None:
            shutil.rmtree(base, ignore_errors=True)
    wall = time.time() - t0
    print()
    print(f"{'probe':<58} outcome")
    for probe, outcome, _ in probes.rows:
        print(f"{probe:<58} {outcome}")
    failed = sum(1 for _, outcome, _ in probes.rows if outcome != "pass")
    print(json.dumps({"probes": len(probes.rows), "passed": len(probes.rows) - failed, "failed": failed,
                      "repeats": args.repeats, "n": args.n, "seed": args.seed, "wall_s": round(wall, 1)}))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
