"""Atomic file output: kept as a name for :mod:`shearjam._atomic`, where every part finds it."""

from .._atomic import atomic_open, atomic_write_bytes, atomic_write_csv, atomic_write_json, atomic_write_text

__all__ = ["atomic_open", "atomic_write_bytes", "atomic_write_text", "atomic_write_json", "atomic_write_csv"]
