"""Atomic file output and checkpoints.

Every file a scene or a sweep writes goes through this module: the content is
written to a temporary file in the destination folder, flushed to disk, and
renamed over the destination with :func:`os.replace`, which is atomic on POSIX
file systems.  A ``kill -9`` at any moment therefore leaves either the old file
or the new one, never a half-written one.
"""

import io
import json
import os
import pickle
import tempfile

def _current_umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


# Read once: os.umask is process-wide and not thread-safe to probe while threads write.
_FILE_MODE = 0o666 & ~_current_umask()

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_write_json",
           "atomic_write_csv", "save_checkpoint", "load_checkpoint"]


def atomic_write_bytes(path, data):
    """Write ``data`` (bytes) to ``path`` atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination; its folder must exist.
    data : bytes
        Content.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=folder)
    try:
        # mkstemp creates the file 0600; give it the mode an ordinary open() would
        os.fchmod(fd, _FILE_MODE)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        # Never leave the temporary file behind, whatever interrupted us.
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_text(path, text):
    """Write a string (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path, obj):
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def atomic_write_csv(path, table):
    """Write a pandas DataFrame as CSV (no index) to ``path`` atomically.

    Floats are written with full precision (``repr``), so a table read back
    compares equal to the one written.
    """
    buf = io.StringIO()
    table.to_csv(buf, index=False, float_format="%.17g")
    atomic_write_text(path, buf.getvalue())


def save_checkpoint(path, state):
    """Pickle ``state`` to ``path`` atomically (highest pickle protocol)."""
    atomic_write_bytes(path, pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL))


def load_checkpoint(path):
    """Load a checkpoint written by :func:`save_checkpoint`, or ``None`` if absent.

    Only load checkpoints you wrote yourself: pickle can execute code.
    """
    try:
        with open(path, "rb") as fh:
            return pickle.load(fh)
    except FileNotFoundError:
        return None


def _json_default(obj):
    # numpy scalars and arrays appear in result rows; JSON knows only Python types.
    import numpy as np
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"cannot write {type(obj).__name__} as JSON")
