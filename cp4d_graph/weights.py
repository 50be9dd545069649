"""The content hash of a model-weights directory, for cache keys (``param(weights=True)``).

The hash covers every file's relative path, size and bytes (configs, tokenizer files,
the safetensors index and the weight files), never the directory's own path: a moved
folder keeps its key, new weights change it. Reading a large model takes a while, so
each file's digest is remembered per process by (path, size, mtime).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from solvers.errors import ConfigError

_CHUNK = 1 << 22
_MEMO: dict[tuple[str, int, int], str] = {}


def _file_digest(p: Path) -> str:
    st = p.stat()
    key = (str(p), st.st_size, st.st_mtime_ns)
    if key not in _MEMO:
        h = hashlib.sha256()
        with open(p, "rb") as f:
            while chunk := f.read(_CHUNK):
                h.update(chunk)
        _MEMO[key] = h.hexdigest()
    return _MEMO[key]


def weights_sha256(path, where: str = "weights") -> str:
    """sha256 over (relative path, size, sha256) of every file under ``path``.

    Raises ConfigError naming ``where`` and the path if it is missing or unreadable."""
    root = Path(path)
    if not root.is_dir():
        raise ConfigError(
            f"{where}: weights directory {str(root)!r} does not exist or is not a directory"
        )
    h = hashlib.sha256()
    try:
        files = sorted(p for p in root.rglob("*") if p.is_file())
        for p in files:
            rel = p.relative_to(root).as_posix()
            h.update(f"{rel}\0{p.stat().st_size}\0{_file_digest(p)}\n".encode())
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read weights directory {str(root)!r}: {exc}") from exc
    if not files:
        raise ConfigError(f"{where}: weights directory {str(root)!r} is empty")
    if not os.access(root, os.R_OK):
        raise ConfigError(f"{where}: weights directory {str(root)!r} is not readable")
    return h.hexdigest()
