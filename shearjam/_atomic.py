"""Atomic file output, for every part of shearjam.

Content is written to a temporary file in the destination folder (named
``.<name>.<random>.tmp``), flushed to disk, and renamed over the destination
with :func:`os.replace`, which is atomic on POSIX file systems.  A ``kill -9``
at any moment therefore leaves the old file or the new one, never a
half-written one; any other interruption also removes the temporary file.

A failure of the file system (read-only folder or file system, full disk,
missing permission) is raised as :class:`shearjam.errors.OutputError`, one
line naming the file and the cause.

This module imports only the standard library at import time (and
:mod:`shearjam.errors` when it has an error to raise), so any part, even
``shearjam.collapse`` which imports nothing else of shearjam, can use it.
"""

import contextlib
import io
import json
import os
import tempfile

__all__ = ["atomic_open", "atomic_write_bytes", "atomic_write_text", "atomic_write_json",
           "atomic_write_csv", "TEMPORARY_SUFFIX", "temporary_name_pattern"]

#: Suffix of the temporary files; :func:`temporary_name_pattern` matches them.
TEMPORARY_SUFFIX = ".tmp"


def _current_umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


# Read once: os.umask is process-wide and not thread-safe to probe while threads write.
_FILE_MODE = 0o666 & ~_current_umask()


def temporary_name_pattern(name):
    """Glob pattern of the temporary files :func:`atomic_open` makes for a file called ``name``."""
    return f".{name}.*{TEMPORARY_SUFFIX}"


@contextlib.contextmanager
def atomic_open(path, mode="wb"):
    """Open a temporary file that replaces ``path`` when the ``with`` block ends normally.

    Parameters
    ----------
    path : str or os.PathLike
        Destination; its folder must exist.
    mode : {"wb", "w"}
        Binary or text (UTF-8).

    Yields
    ------
    file object
        Write to it; on an exception the temporary file is removed and
        ``path`` is left as it was.

    Raises
    ------
    shearjam.errors.OutputError
        The folder cannot be written (permissions, read-only, disk full).
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_open mode must be 'wb' or 'w', got {mode!r}")
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=TEMPORARY_SUFFIX,
                                   dir=folder)
    except OSError as exc:
        raise _output_error(path, exc) from None
    try:
        # mkstemp creates the file 0600; give it the mode an ordinary open() would
        os.fchmod(fd, _FILE_MODE)
        with os.fdopen(fd, mode, **({"encoding": "utf-8"} if mode == "w" else {})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        # Never leave the temporary file behind, whatever interrupted us.
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and not _is_output_error(exc):
            raise _output_error(path, exc) from None
        raise


def _is_output_error(exc):
    from .errors import OutputError
    return isinstance(exc, OutputError)


def _output_error(path, exc):
    from .errors import OutputError
    why = exc.strerror or str(exc)
    return OutputError(f"cannot write {path}: {why}")


def atomic_write_bytes(path, data):
    """Write ``data`` (bytes) to ``path`` atomically (see :func:`atomic_open`)."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def atomic_write_text(path, text):
    """Write a string (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path, obj):
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def atomic_write_csv(path, table):
    """Write a pandas DataFrame as CSV (no index) to ``path`` atomically.

    Floats are written with full precision (17 significant digits), so a table
    read back compares equal to the one written.
    """
    buf = io.StringIO()
    table.to_csv(buf, index=False, float_format="%.17g")
    atomic_write_text(path, buf.getvalue())


def _json_default(obj):
    # numpy scalars and arrays appear in result rows; JSON knows only Python types.
    import numpy as np
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"cannot write {type(obj).__name__} as JSON")
