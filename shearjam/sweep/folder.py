"""A scene's folder: its file names, the finished check, checksums, locks, checkpoints, results.

Both the scene runner (:mod:`shearjam.sweep.runner`) and the sweep
(:mod:`shearjam.sweep.sweep`) read and write scene folders through this
module, so neither imports the other to learn a file name.

A scene folder holds

``scene.toml``
    the scene's parameters, written first; a folder holding another scene is refused;
``checkpoint.npz``
    while the scene runs: the driver and accumulator state as plain arrays and
    JSON (:mod:`shearjam._state`, never a pickle), with the scene's hash and a
    sha256 checksum; a checkpoint of another scene, or one whose bytes changed,
    is refused;
``result.json``
    written last: parameters, provenance (with the sha256 of every series
    file) and the scalar observables; its presence marks the scene finished,
    and :func:`load_result` verifies it and the files it lists;
``.lock``
    while a process runs the scene: its pid and host (an advisory ``flock``
    lock, released by the kernel when the process dies).
"""

import contextlib
import errno
import glob
import hashlib
import json
import os
import platform
import time

import pandas as pd

try:
    import fcntl
except ImportError:  # not POSIX: an exclusive-create lock file instead (see SceneLock)
    fcntl = None

from .. import _state
from .._atomic import TEMPORARY_SUFFIX, atomic_write_csv
from ..errors import InputError, OutputError, ShearjamError
from .scene import Scene

__all__ = ["SCENE_FILE", "CHECKPOINT_FILE", "RESULT_FILE", "RESULTS_FILE", "LOCK_FILE", "scene_hash",
           "check_scene_folder", "make_folder", "is_finished", "load_result", "verify_result",
           "file_checksums", "collect_results", "flatten_result", "remove_temporaries", "SceneLock",
           "SceneBusyError", "save_checkpoint", "load_checkpoint"]

SCENE_FILE = "scene.toml"
CHECKPOINT_FILE = "checkpoint.npz"
#: The pickle checkpoints of shearjam before plain-data checkpoints: refused, never loaded.
OLD_CHECKPOINT_FILE = "checkpoint.pkl"
RESULT_FILE = "result.json"
RESULTS_FILE = "results.csv"
LOCK_FILE = ".lock"


class SceneBusyError(ShearjamError):
    """Another process holds the lock of a scene folder.

    Attributes
    ----------
    holder : str
        What the lock file says about the holder (pid, host, start time).
    """

    def __init__(self, message, holder=""):
        super().__init__(message)
        self.holder = holder


def scene_hash(scene):
    """sha256 of a scene's parameters (hex), the identity a checkpoint is checked against."""
    text = json.dumps(scene.to_dict(), sort_keys=True, allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def make_folder(folder):
    """Create ``folder`` (and parents), or raise :class:`OutputError` naming why it cannot be."""
    if os.path.isdir(folder):
        return  # nothing to create (and a read-only folder is fine to read)
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create {folder}: {exc.strerror or exc}") from None


def check_scene_folder(scene, folder):
    """Refuse to reuse a folder that holds a different scene.

    The scene's parameters are stored in ``folder/scene.toml`` when it starts;
    a sweep file edited between runs (say, a longer strain) must not silently
    mix old and new results.
    """
    path = os.path.join(folder, SCENE_FILE)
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


def is_finished(folder):
    """Whether the scene in ``folder`` has written its result (not whether it is intact: :func:`load_result`)."""
    return os.path.exists(os.path.join(folder, RESULT_FILE))


def file_checksums(folder, names):
    """``{name: "sha256:<hex>"}`` of the files ``names`` in ``folder``."""
    out = {}
    for name in names:
        h = hashlib.sha256()
        with open(os.path.join(folder, name), "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        out[name] = "sha256:" + h.hexdigest()
    return out


def load_result(folder, verify=True):
    """The ``result.json`` of a finished scene folder, or ``None`` if it has none.

    Parameters
    ----------
    folder : str or os.PathLike
    verify : bool
        Check the result (``verify_result``): a damaged scene raises
        instead of being trusted.

    Raises
    ------
    shearjam.errors.InputError
        One line naming the damaged file: ``result.json`` not JSON, not an
        object, without its sections; a series file missing or not matching
        its recorded sha256.  Delete the folder's ``result.json`` to rerun the
        scene.
    """
    folder = os.fspath(folder)
    path = os.path.join(folder, RESULT_FILE)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path} cannot be read ({exc}); delete it to rerun the scene") from None
    try:
        result = json.loads(text)
    except ValueError as exc:
        raise InputError(f"{path} is not valid JSON ({exc}); delete it to rerun the scene") from None
    if verify:
        verify_result(folder, result)
    return result


def verify_result(folder, result):
    """Check a scene's result and the files it lists; raise :class:`InputError` naming the first fault.

    ``result`` must be a JSON object with ``scene``, ``provenance`` and a
    non-empty ``observables`` object; each file in ``provenance.series`` must
    exist and match the sha256 in ``provenance.checksums`` (results written
    before checksums were recorded are checked for presence and non-zero size only).
    """
    path = os.path.join(folder, RESULT_FILE)
    rerun = f"delete {path} to rerun the scene"
    if not isinstance(result, dict):
        raise InputError(f"{path} is not a scene result (a JSON {type(result).__name__}, expected an "
                         f"object); {rerun}")
    for section in ("scene", "provenance", "observables"):
        if not isinstance(result.get(section), dict) or not result[section]:
            raise InputError(f"{path} has no {section} (damaged or not written by shearjam); {rerun}")
    prov = result["provenance"]
    series = prov.get("series", [])
    checksums = prov.get("checksums")
    if not isinstance(series, list) or not all(isinstance(n, str) and os.path.basename(n) == n
                                               for n in series):
        raise InputError(f"{path}: provenance.series is not a list of file names; {rerun}")
    for name in series:
        file = os.path.join(folder, name)
        if not os.path.isfile(file):
            raise InputError(f"{file} is missing (listed in {path}); {rerun}")
        if checksums is None:
            if os.path.getsize(file) == 0:
                raise InputError(f"{file} is empty; {rerun}")
            continue
        expected = checksums.get(name) if isinstance(checksums, dict) else None
        if expected is None:
            raise InputError(f"{path} records no checksum for {name}; {rerun}")
        if file_checksums(folder, [name])[name] != expected:
            raise InputError(f"{file} does not match the sha256 recorded in {path} (truncated, "
                             f"zeroed or edited?); {rerun}")


def remove_temporaries(folder):
    """Delete temporary files (``.<name>.*.tmp``) a killed writer left in ``folder``.

    Call only while no other process writes there (holding :class:`SceneLock`,
    or once ``result.json`` exists, after which nothing is written).  Best
    effort: a file that cannot be removed (read-only folder) is left.

    Returns
    -------
    list of str
        The names removed.
    """
    removed = []
    for path in glob.glob(os.path.join(glob.escape(os.fspath(folder)), f".*{TEMPORARY_SUFFIX}")):
        with contextlib.suppress(OSError):
            os.unlink(path)
            removed.append(os.path.basename(path))
    return removed


class SceneLock:
    """An exclusive lock on a scene folder, held by one process at a time.

    ``with SceneLock(folder):`` creates ``folder/.lock`` holding this
    process's pid, host and start time, with an ``flock`` on it; the kernel
    drops the lock when the process dies, however it dies, so a stale file
    never blocks a later run.  A second process gets :class:`SceneBusyError`
    naming the holder.  Where there is no ``fcntl`` (not POSIX) the lock is
    the file's exclusive creation, and a run killed there leaves a stale
    ``.lock`` to remove by hand (the message says so).
    """

    def __init__(self, folder):
        self.path = os.path.join(os.fspath(folder), LOCK_FILE)
        self._fd = None

    def __enter__(self):
        if fcntl is None:
            return self._enter_exclusive()
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise OutputError(f"cannot create {self.path}: {exc.strerror or exc}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = _read_holder(fd)
                os.close(fd)
                if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                    folder = os.path.dirname(self.path)
                    raise SceneBusyError(f"{folder} is being run by another process ({holder}); wait "
                                         "for it or stop it", holder=holder) from None
                raise OutputError(f"cannot lock {self.path}: {exc.strerror or exc}") from None
            # The holder before us may have unlinked the file after we opened it: then our
            # lock is on a dead inode; try again on the path's current file.
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        info = f"pid {os.getpid()} on host {platform.node()} since {time.strftime('%Y-%m-%d %H:%M:%S')}"
        try:
            os.ftruncate(fd, 0)
            os.write(fd, info.encode())
        except OSError as exc:
            os.close(fd)
            raise OutputError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        self._fd = fd
        return self

    def _enter_exclusive(self):
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            with open(self.path, errors="replace") as fh:
                holder = fh.read(200).strip() or "holder unknown"
            raise SceneBusyError(f"{os.path.dirname(self.path)} is being run by another process ({holder}); "
                                 f"wait for it, or remove {self.path} if no process holds it",
                                 holder=holder) from None
        except OSError as exc:
            raise OutputError(f"cannot create {self.path}: {exc.strerror or exc}") from None
        os.write(fd, f"pid {os.getpid()} on host {platform.node()}".encode())
        self._fd = fd
        return self

    def __exit__(self, *exc):
        # unlink while still holding the lock, so no one else can lock this inode meanwhile
        with contextlib.suppress(OSError):
            os.unlink(self.path)
        os.close(self._fd)
        self._fd = None
        return False


def _read_holder(fd):
    try:
        text = os.pread(fd, 200, 0).decode("utf-8", "replace").strip()
    except OSError:
        text = ""
    return text or "holder unknown"


def save_checkpoint(folder, state, scene, classes):
    """Write the running scene's ``state`` to ``folder/checkpoint.npz`` atomically.

    Parameters
    ----------
    state : dict
        Plain values, arrays and instances of ``classes`` (see :mod:`shearjam._state`).
    scene : Scene
        Its hash and parameters are stored beside the state.
    classes : iterable of type
        The classes allowed in the state.
    """
    header = {"scene_sha256": scene_hash(scene), "scene": scene.to_dict()}
    _state.save(os.path.join(folder, CHECKPOINT_FILE), state, classes, header=header)


def load_checkpoint(folder, scene, classes):
    """The state saved by :func:`save_checkpoint`, or ``None`` if the folder has no checkpoint.

    Raises
    ------
    shearjam.errors.InputError
        One line: an old pickle checkpoint (never loaded: a pickle can run
        code), a corrupt or altered file (checksum), or a checkpoint of
        another scene (its scene hash differs; the differing parameters are named).
    """
    folder = os.fspath(folder)
    old = os.path.join(folder, OLD_CHECKPOINT_FILE)
    if os.path.exists(old):
        raise InputError(f"{old} is a pickle checkpoint of an older shearjam; it is not loaded (a "
                         "pickle can run code): delete it to rerun the scene from the start")
    path = os.path.join(folder, CHECKPOINT_FILE)
    try:
        state, header = _state.load(path, classes)
    except FileNotFoundError:
        return None
    except _state.StateFileError as exc:
        raise InputError(f"{exc}; delete it to rerun the scene from the start") from None
    except OSError as exc:
        raise InputError(f"{path} cannot be read ({exc.strerror or exc})") from None
    if header.get("scene_sha256") != scene_hash(scene):
        saved = header.get("scene") if isinstance(header.get("scene"), dict) else {}
        diff = [k for k, v in scene.to_dict().items() if saved.get(k) != v]
        raise InputError(f"{path} belongs to another scene (different {', '.join(diff) or 'scene hash'}); "
                         "delete it or run it with its own scene")
    if not isinstance(state, dict):
        raise InputError(f"{path} does not hold a scene's state; delete it to rerun the scene")
    return state


def collect_results(out_dir, scenes=None, *, write=True):
    """Combine the ``result.json`` of every finished scene into one table, verifying each.

    Parameters
    ----------
    out_dir : str
        The sweep's output folder.
    scenes : list of Scene, optional
        Keep only these (default: every scene folder found).
    write : bool
        Also write ``out_dir/results.csv`` atomically.

    Raises
    ------
    shearjam.errors.InputError
        A damaged scene (see :func:`load_result`), naming its file.
    """
    if scenes is None:
        names = sorted(d for d in os.listdir(out_dir) if is_finished(os.path.join(out_dir, d)))
    else:
        names = [s.name for s in scenes]
    rows = []
    for name in names:
        result = load_result(os.path.join(out_dir, name))
        if result is not None:
            rows.append(flatten_result(result))
    table = pd.DataFrame(rows)
    if write:
        atomic_write_csv(os.path.join(out_dir, RESULTS_FILE), table)
    return table


def flatten_result(result):
    """One table row from a scene's ``result.json``.

    The sections (``scene``, ``provenance``, ``observables``) are merged into
    one flat row; lists become comma-separated strings; a key met twice with
    different values keeps its section as a prefix (``provenance.seed``);
    nested objects (the checksums) stay in ``result.json``.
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
