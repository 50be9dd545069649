"""Cache keys: a sha256 over an unambiguous, type-prefixed encoding.

Every value is written as ``<tag byte><length><payload>`` so that no two different
values share an encoding: ``("ab", "c")`` and ``("a", "bc")`` differ in their length
prefixes, ``1``, ``1.0``, ``True`` and ``"1"`` differ in their tags. Mappings are sorted
by the encoding of their keys, so insertion order never matters. Anything else (an
object, a function, a lambda) raises :class:`UnhashableValueError` naming where it was
found: a silent ``repr`` would hash memory addresses and make keys unstable.
"""

from __future__ import annotations

import hashlib
import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import PurePath
from typing import Any

import numpy as np

ENCODING_VERSION = "cp4d-key-v1"

# Libraries whose major.minor version can change numerical results. Nodes may add more.
RESULT_LIBS: tuple[str, ...] = ("numba", "numpy", "torch")


class UnhashableValueError(TypeError):
    """A value cannot be hashed deterministically (names where it was found)."""


def _frame(tag: bytes, payload: bytes) -> bytes:
    return tag + struct.pack(">Q", len(payload)) + payload


def encode(value: Any, where: str = "value") -> bytes:
    """The canonical, type-prefixed byte encoding of ``value``.

    Supported: None, bool, int, float, str, bytes, pure paths (as POSIX strings),
    sequences (list and tuple encode alike: YAML has no tuples), sets, mappings with
    encodable keys, numpy scalars and arrays (dtype, shape and bytes). ``where`` names
    the value in the error raised for anything else.
    """
    if value is None:
        return _frame(b"N", b"")
    if isinstance(value, (bool, np.bool_)):
        return _frame(b"B", b"\x01" if value else b"\x00")
    if isinstance(value, np.generic):
        arr = np.asarray(value)
        return _frame(b"S", encode(arr.dtype.str) + arr.tobytes())
    if isinstance(value, int):
        return _frame(b"I", str(value).encode())
    if isinstance(value, float):
        # float.hex is exact; NaNs of any payload are one value, -0.0 stays distinct.
        text = "nan" if math.isnan(value) else value.hex()
        return _frame(b"F", text.encode())
    if isinstance(value, str):
        return _frame(b"U", value.encode("utf-8"))
    if isinstance(value, (bytes, bytearray, memoryview)):
        return _frame(b"Y", bytes(value))
    if isinstance(value, PurePath):
        return _frame(b"P", value.as_posix().encode("utf-8"))
    if isinstance(value, np.ndarray):
        if value.dtype.hasobject:
            raise UnhashableValueError(f"{where}: numpy arrays of dtype object cannot be hashed")
        arr = np.ascontiguousarray(value)
        head = encode(arr.dtype.str) + encode(list(arr.shape))
        return _frame(b"A", head + arr.tobytes())
    if isinstance(value, Mapping):
        items = []
        for k, v in value.items():
            items.append(encode(k, f"{where} key") + encode(v, f"{where}[{k!r}]"))
        return _frame(b"M", b"".join(sorted(items)))
    if isinstance(value, (set, frozenset)):
        return _frame(b"T", b"".join(sorted(encode(v, f"{where} element") for v in value)))
    if isinstance(value, Sequence):
        return _frame(b"L", b"".join(encode(v, f"{where}[{i}]") for i, v in enumerate(value)))
    raise UnhashableValueError(
        f"{where}: a value of type {type(value).__qualname__} cannot be hashed "
        "deterministically; use numbers, strings, lists, mappings or numpy arrays"
    )


def lib_versions(libs: Sequence[str] = RESULT_LIBS) -> dict[str, str]:
    """``{lib: "major.minor"}`` read from the installed metadata (imports nothing)."""
    out = {}
    for lib in libs:
        try:
            parts = metadata.version(lib).split(".")
            out[lib] = ".".join(parts[:2])
        except metadata.PackageNotFoundError:
            out[lib] = "absent"
    return out


@dataclass(frozen=True)
class KeyParts:
    """Everything a key is made of; kept in the scene index to explain a miss."""

    node: str
    version: str
    params: dict[str, Any]
    inputs: dict[str, str]
    libs: dict[str, str] = field(default_factory=dict)

    def key(self) -> str:
        payload = encode(
            [ENCODING_VERSION, self.node, self.version, self.params, self.inputs, self.libs],
            where=f"node {self.node!r}",
        )
        return hashlib.sha256(payload).hexdigest()


def cache_key(
    node: str,
    version: str,
    params: Mapping[str, Any],
    inputs: Mapping[str, str],
    libs: Mapping[str, str] | None = None,
) -> str:
    """The sha256 cache key of one node evaluation (hex, 64 characters)."""
    return KeyParts(
        node, version, dict(params), dict(inputs), dict(lib_versions() if libs is None else libs)
    ).key()
