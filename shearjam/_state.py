"""Plain-data state files: an object graph as JSON plus named numpy arrays, and back.

Checkpoints must never hold code (a pickle runs whatever it names when it is
loaded, so resuming someone else's folder would run their code).  This module
stores the state of a simulation and its accumulators -- plain Python objects
holding numpy arrays, numbers, strings, tuples, lists, dicts, sets, numpy
random generators and small helper objects -- as

- a JSON tree, where every value that JSON cannot say directly is a tagged
  node ``{"t": tag, ...}``;
- a mapping ``name -> numpy array`` of numeric arrays (no object arrays),

written together into one ``.npz`` file read back with ``allow_pickle=False``.
Objects of a class are rebuilt only when the class is in the allow-list the
caller passes (a mapping from a fixed name to the class): a name read from a
file is looked up in that mapping, never imported.

Shared references (one array or object reachable twice) and cycles are kept:
after a round trip, what was one object is one object again.

The file carries a sha256 checksum of its tree and arrays; :func:`load`
refuses a file whose content does not match it.
"""

import hashlib
import io
import json
import math
import zipfile

import numpy as np

from ._atomic import atomic_write_bytes
from .errors import InputError

__all__ = ["encode", "decode", "save", "load", "class_name", "StateFileError"]

#: Name of the JSON member inside the npz file.
_TREE = "__tree__"
_MAGIC = "shearjam-state"
_VERSION = 1

# numpy bit generators a file may name: a fixed table, never an attribute lookup by name.
_BIT_GENERATORS = {cls.__name__: cls for cls in (np.random.PCG64, np.random.PCG64DXSM, np.random.Philox,
                                                  np.random.SFC64, np.random.MT19937)}


class StateFileError(InputError):
    """A state file is unreadable, corrupt, altered or names a class that is not allowed."""


def class_name(cls):
    """The name under which ``cls`` is stored: ``module.qualname``."""
    return f"{cls.__module__}.{cls.__qualname__}"


def encode(obj, classes):
    """Turn an object graph into a JSON-able tree and a dict of arrays.

    Parameters
    ----------
    obj : object
        None, bool, int, float, str, numpy scalars and arrays (not of object
        dtype), tuple, list, dict, set, frozenset, ``numpy.random.Generator``,
        or an instance of one of ``classes`` whose ``__dict__`` holds such values.
    classes : iterable of type
        The classes whose instances may be stored.

    Returns
    -------
    tree : JSON-able object
    arrays : dict of str -> numpy.ndarray

    Raises
    ------
    TypeError
        A value of a type not listed above (naming it and where it was met).
    """
    allowed = {class_name(c): c for c in classes}
    encoder = _Encoder(allowed)
    return encoder.node(obj, "state"), encoder.arrays


def decode(tree, arrays, classes):
    """Rebuild the object graph :func:`encode` turned into ``(tree, arrays)``.

    Raises
    ------
    StateFileError
        A malformed node, a missing array, or a class not in ``classes``.
    """
    allowed = {class_name(c): c for c in classes}
    return _Decoder(allowed, arrays).node(tree)


def save(path, obj, classes, header=None):
    """Write ``obj`` to ``path`` (an npz file) atomically, with a sha256 checksum.

    Parameters
    ----------
    header : dict, optional
        JSON-able entries stored beside the state (e.g. what the state
        belongs to); :func:`load` returns them.
    """
    tree, arrays = encode(obj, classes)
    meta = {"format": _MAGIC, "version": _VERSION, "header": header or {}, "tree": tree}
    meta["sha256"] = _digest(meta, arrays)
    text = json.dumps(meta, allow_nan=False, sort_keys=True)
    buf = io.BytesIO()
    np.savez(buf, **{_TREE: np.frombuffer(text.encode("utf-8"), dtype=np.uint8)}, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def load(path, classes):
    """Read a file written by :func:`save`.

    Returns
    -------
    obj : object
        The rebuilt object graph.
    header : dict
        The ``header`` given to :func:`save`.

    Raises
    ------
    FileNotFoundError
        No file at ``path``.
    StateFileError
        One line naming the file and what is wrong with it: not an npz of
        this format (a pickle, say), object arrays, a checksum mismatch, a
        class outside ``classes``.
    """
    with open(path, "rb") as fh:
        head = fh.read(2)
    if head[:1] == b"\x80":
        raise StateFileError(f"{path} is a pickle, not a shearjam state file; it is not loaded "
                             "(a pickle can run code)")
    try:
        with np.load(path, allow_pickle=False) as npz:
            names = list(npz.files)
            if _TREE not in names:
                raise StateFileError(f"{path} is not a shearjam state file (no {_TREE} member)")
            arrays = {name: npz[name] for name in names if name != _TREE}
            text = npz[_TREE].tobytes().decode("utf-8")
    except StateFileError:
        raise
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, UnicodeDecodeError) as exc:
        raise StateFileError(f"{path} is not a readable shearjam state file ({_why(exc)})") from None
    try:
        meta = json.loads(text)
    except ValueError as exc:
        raise StateFileError(f"{path} is corrupt (its JSON part does not parse: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != _MAGIC:
        raise StateFileError(f"{path} is not a shearjam state file")
    if meta.get("version") != _VERSION:
        raise StateFileError(f"{path} has state-file version {meta.get('version')!r}; this shearjam "
                             f"reads version {_VERSION}")
    stored = meta.pop("sha256", None)
    if stored != _digest(meta, arrays):
        raise StateFileError(f"{path} is corrupt: its content does not match its sha256 checksum")
    try:
        obj = decode(meta["tree"], arrays, classes)
    except StateFileError as exc:
        raise StateFileError(f"{path}: {exc}") from None
    header = meta.get("header")
    return obj, header if isinstance(header, dict) else {}


def _why(exc):
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def _digest(meta, arrays):
    """sha256 of the JSON part (without the checksum) and of every array's dtype, shape and bytes."""
    h = hashlib.sha256()
    h.update(json.dumps(meta, allow_nan=False, sort_keys=True).encode("utf-8"))
    for name in sorted(arrays):
        arr = np.ascontiguousarray(arrays[name])
        h.update(f"\0{name}\0{arr.dtype.str}\0{arr.shape}\0".encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def _float(x):
    # JSON has no NaN or infinity: they are written as strings.
    x = float(x)
    return x if math.isfinite(x) else repr(x)


class _Encoder:
    def __init__(self, allowed):
        self.allowed = allowed
        self.arrays = {}
        self.memo = {}      # id(obj) -> reference number
        self.keep = []      # objects memoised, alive until the end (their ids stay unique)

    def node(self, obj, where):
        if obj is None or isinstance(obj, (bool, str)):
            return obj
        if type(obj) is int:
            return obj
        if type(obj) is float:
            return obj if math.isfinite(obj) else {"t": "float", "v": repr(obj)}
        if isinstance(obj, np.generic):
            return self._scalar(obj, where)
        if type(obj) is tuple:
            return {"t": "tuple", "items": [self.node(v, f"{where}[{i}]") for i, v in enumerate(obj)]}
        if type(obj) in (set, frozenset):
            return {"t": type(obj).__name__, "items": [self.node(v, f"{where} item") for v in obj]}
        ref = self.memo.get(id(obj))
        if ref is not None:
            return {"t": "ref", "id": ref}
        if type(obj) is np.ndarray:
            if obj.dtype.hasobject:
                raise TypeError(f"{where}: an array of Python objects cannot be stored")
            name = f"a{len(self.arrays)}"
            self.arrays[name] = obj
            return {"t": "array", "id": self._remember(obj), "name": name}
        if type(obj) is list:
            ref = self._remember(obj)
            return {"t": "list", "id": ref, "items": [self.node(v, f"{where}[{i}]") for i, v in enumerate(obj)]}
        if type(obj) is dict:
            ref = self._remember(obj)
            return {"t": "dict", "id": ref,
                    "items": [[self.node(k, f"{where} key"), self.node(v, f"{where}[{k!r}]")]
                              for k, v in obj.items()]}
        if type(obj) is np.random.Generator:
            bitgen = obj.bit_generator
            if type(bitgen).__name__ not in _BIT_GENERATORS:
                raise TypeError(f"{where}: bit generator {type(bitgen).__name__} cannot be stored")
            ref = self._remember(obj)
            return {"t": "rng", "id": ref, "state": self.node(bitgen.state, f"{where}.bit_generator.state")}
        name = class_name(type(obj))
        if self.allowed.get(name) is type(obj) and hasattr(obj, "__dict__"):
            ref = self._remember(obj)
            attrs = {k: self.node(v, f"{where}.{k}") for k, v in vars(obj).items()}
            return {"t": "object", "id": ref, "class": name, "attrs": attrs}
        raise TypeError(f"{where}: a {type(obj).__module__}.{type(obj).__qualname__} cannot be stored "
                        "(not a plain value and not in the allow-list of classes)")

    def _scalar(self, obj, where):
        kind = obj.dtype.kind
        if kind == "b":
            value = bool(obj)
        elif kind in "iu":
            value = int(obj)
        elif kind == "f":
            value = _float(obj)
        else:
            raise TypeError(f"{where}: numpy scalar of dtype {obj.dtype} cannot be stored")
        return {"t": "scalar", "dtype": obj.dtype.str, "v": value}

    def _remember(self, obj):
        ref = len(self.memo)
        self.memo[id(obj)] = ref
        self.keep.append(obj)
        return ref


class _Decoder:
    def __init__(self, allowed, arrays):
        self.allowed = allowed
        self.arrays = arrays
        self.memo = {}

    def node(self, tree):
        if tree is None or isinstance(tree, (bool, int, float, str)):
            return tree
        if isinstance(tree, list) or not isinstance(tree, dict):
            raise StateFileError(f"malformed node {str(tree)[:60]!r}")
        tag = tree.get("t")
        try:
            handler = getattr(self, f"_{tag}") if tag in _TAGS else None
            if handler is None:
                raise StateFileError(f"unknown node type {tag!r}")
            return handler(tree)
        except (KeyError, TypeError, ValueError) as exc:
            raise StateFileError(f"malformed {tag!r} node ({_why(exc)})") from None

    def _float(self, tree):
        value = float(tree["v"])
        if math.isfinite(value):
            raise ValueError("a tagged float must be nan or inf")
        return value

    def _scalar(self, tree):
        dtype = np.dtype(tree["dtype"])
        if dtype.kind not in "biuf":
            raise ValueError(f"dtype {dtype} is not a number")
        value = tree["v"]
        return dtype.type(float(value) if isinstance(value, str) else value)

    def _tuple(self, tree):
        return tuple(self.node(v) for v in tree["items"])

    def _set(self, tree):
        return {self.node(v) for v in tree["items"]}

    def _frozenset(self, tree):
        return frozenset(self.node(v) for v in tree["items"])

    def _ref(self, tree):
        ref = tree["id"]
        if ref not in self.memo:
            raise ValueError(f"reference {ref!r} to an object not yet defined")
        return self.memo[ref]

    def _array(self, tree):
        name = tree["name"]
        if name not in self.arrays:
            raise StateFileError(f"array {name!r} is missing")
        arr = np.array(self.arrays[name])  # a writable copy, as the object had
        self.memo[tree["id"]] = arr
        return arr

    def _list(self, tree):
        out = []
        self.memo[tree["id"]] = out
        out.extend(self.node(v) for v in tree["items"])
        return out

    def _dict(self, tree):
        out = {}
        self.memo[tree["id"]] = out
        for key, value in tree["items"]:
            out[self.node(key)] = self.node(value)
        return out

    def _rng(self, tree):
        state = self.node(tree["state"])
        bitgen_cls = _BIT_GENERATORS.get(state.get("bit_generator") if isinstance(state, dict) else None)
        if bitgen_cls is None:
            raise StateFileError(f"bit generator {state!r:.60} is not allowed")
        bitgen = bitgen_cls()
        bitgen.state = state
        gen = np.random.Generator(bitgen)
        self.memo[tree["id"]] = gen
        return gen

    def _object(self, tree):
        name = tree["class"]
        cls = self.allowed.get(name)
        if cls is None:
            raise StateFileError(f"class {name!r} is not in the allow-list; it is not rebuilt")
        obj = cls.__new__(cls)
        self.memo[tree["id"]] = obj
        attrs = tree["attrs"]
        if not isinstance(attrs, dict):
            raise ValueError("attrs must be a mapping")
        obj.__dict__.update({k: self.node(v) for k, v in attrs.items()})
        return obj


_TAGS = frozenset({"float", "scalar", "tuple", "set", "frozenset", "ref", "array", "list", "dict", "rng",
                   "object"})
