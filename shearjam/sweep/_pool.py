"""The sweep's local process pool: workers that die with the sweep, and a pool that survives a dead worker.

- Workers ignore SIGINT (Ctrl-C reaches the whole process group; the sweep,
  not each worker, decides what to do) and die when the sweep's process dies,
  however it dies: on Linux the kernel sends them SIGKILL when their parent
  exits (``prctl(PR_SET_PDEATHSIG)``), and a watchdog thread in every worker
  exits when the sweep's process is gone (a pidfd where the system has them,
  else a poll every second).  Workers are spawned, so their parent is the
  sweep's process itself (a forkserver in between would outlive a killed
  sweep as long as its children do, and keep them alive).
- At most ``workers`` scenes are submitted at a time, so a scene in flight is
  a scene running.  When a worker dies (out of memory, killed), the executor
  fails every scene in flight with ``BrokenProcessPool``; those scenes go back
  to the queue (they resume from their checkpoints) and a new pool is
  started.  A scene in flight at :data:`MAX_POOL_BREAKS` breaks is failed.
  Which scene killed its worker is not known, so a scene that has been in
  flight at two breaks runs only beside scenes that have not: a scene that
  kills its worker every time then fails after three breaks, and the scenes
  that happened to run beside it are never failed with it (they meet it at
  most at two breaks).
- On any exception in the sweep's process (Ctrl-C, SIGTERM turned into
  ``KeyboardInterrupt``, a full disk) the workers are stopped at once rather
  than waited for.
"""

import concurrent.futures as cf
import contextlib
import ctypes
import multiprocessing
import os
import select
import signal
import sys
import threading
import time
from concurrent.futures.process import BrokenProcessPool

__all__ = ["run_in_pool", "MAX_POOL_BREAKS"]

#: Pool breaks a scene may be in flight for before it is reported as failed.
MAX_POOL_BREAKS = 3

_PR_SET_PDEATHSIG = 1
_WATCHDOG_POLL_S = 1.0
_STOP_GRACE_S = 5.0


def run_in_pool(todo, out_dir, runner, workers, settle, failed):
    """Run ``runner`` on every scene of ``todo`` in a pool of ``workers`` processes.

    ``settle(scene, get_result)`` records each finished scene; scenes lost to
    :data:`MAX_POOL_BREAKS` pool breaks are put in ``failed``.
    """
    # Spawned (not forked) workers: numba, threads and Dask do not survive fork; not a
    # forkserver either: its workers' parent would be the forkserver, not the sweep.
    ctx = multiprocessing.get_context("spawn")
    queue = list(todo)
    breaks = {}
    while queue:
        # the pool's workers are the children started after this point (public API only:
        # the executor does not expose its processes)
        before = {child.pid for child in multiprocessing.active_children()}
        pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                                      initargs=(os.getpid(),))
        running = {}
        lost = []
        try:
            while (queue or running) and not lost:
                while len(running) < workers:
                    scene = _next_scene(queue, running.values(), breaks)
                    if scene is None:
                        break
                    running[pool.submit(runner, scene, os.path.join(out_dir, scene.name),
                                        progress=False)] = scene
                finished, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
                for future in finished:
                    scene = running.pop(future)
                    if isinstance(future.exception(), BrokenProcessPool):
                        lost.append(scene)
                    else:
                        settle(scene, future.result)
            if lost:
                # the break fails every scene in flight, promptly
                cf.wait(running)
                for future, scene in running.items():
                    if isinstance(future.exception(), BrokenProcessPool):
                        lost.append(scene)
                    else:
                        settle(scene, future.result)
        except BaseException:
            _stop(pool, before)
            raise
        if not lost:
            pool.shutdown(wait=True)
            continue
        _stop(pool, before)
        for scene in reversed(lost):
            breaks[scene.name] = breaks.get(scene.name, 0) + 1
            if breaks[scene.name] >= MAX_POOL_BREAKS:
                failed[scene.name] = (f"its worker process died {breaks[scene.name]} times while it ran "
                                      "(out of memory? killed?); a rerun resumes it")
            else:
                queue.insert(0, scene)  # first in the new pool; it resumes from its checkpoint


def _next_scene(queue, running, breaks):
    """Take the first scene of ``queue`` that may start now, or None (see the module docstring)."""
    suspect_running = any(breaks.get(s.name, 0) >= 2 for s in running)
    for i, scene in enumerate(queue):
        if not (suspect_running and breaks.get(scene.name, 0) >= 2):
            return queue.pop(i)
    return None


def _stop(pool, children_before):
    """Stop every worker of ``pool`` now (SIGTERM, then SIGKILL), dropping queued work.

    The workers are this process's children that were not in ``children_before``
    (a set of pids taken just before the pool was made).
    """
    processes = [child for child in multiprocessing.active_children()
                 if child.pid not in children_before]
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        with contextlib.suppress(Exception):
            proc.terminate()
    deadline = time.monotonic() + _STOP_GRACE_S
    for proc in processes:
        with contextlib.suppress(Exception):
            proc.join(max(0.0, deadline - time.monotonic()))
            if proc.is_alive():
                proc.kill()
                proc.join(1.0)


def _worker_init(sweep_pid):
    """Pool initializer: ignore Ctrl-C, and die with the sweep's process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    threading.Thread(target=_watchdog, args=(sweep_pid,), name="shearjam-parent-watchdog",
                     daemon=True).start()


def _watchdog(sweep_pid):
    """Exit this worker at once when the process ``sweep_pid`` has exited."""
    pidfd = None
    with contextlib.suppress(Exception):
        pidfd = os.pidfd_open(sweep_pid)
    if pidfd is not None:
        # readable when the process exits (before it is reaped, unlike kill(pid, 0))
        select.select([pidfd], [], [])
        os._exit(1)
    while _alive(sweep_pid):
        time.sleep(_WATCHDOG_POLL_S)
    os._exit(1)


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
