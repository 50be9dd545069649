"""The Zarr v3 artifact store.

Layout under the store root::

    zarr.json                         root group (so xr.open_zarr(root, group=...) works)
    <node>/zarr.json                  one group per node
    <node>/<key>/                     one committed artifact: a Zarr v3 group written by
                                      xarray, consolidated, with files/ (side files) and
                                      cp4d-manifest.json (size + sha256 of every file)
    <node>/.tmp-<key>-<host>-<pid>-<rand>/   a write in progress (never read)
    _quarantine/<node>/<key>-<time>/  corrupt artifacts moved aside
    _index/<scene>.json               scene indexes (see index.py)
    _locks/                           advisory lock files

A commit writes the whole group under a temporary name, verifies it, writes the
manifest last and publishes with one ``rename``: a reader sees either nothing or the
complete artifact, and a ``kill -9`` leaves only a temporary that nothing ever reads.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import shutil
import socket
import time
import uuid
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from solvers.errors import ConfigError

MANIFEST = "cp4d-manifest.json"
FILES_DIR = "files"
TMP_PREFIX = ".tmp-"
_GROUP_JSON = json.dumps({"zarr_format": 3, "node_type": "group", "attributes": {}})
_CHUNK = 1 << 20


# Targeted, process-wide: catch_warnings() is not thread-safe, and these two are known.
# Consolidated metadata is what makes opening an artifact one read; files/ holds side
# files that are deliberately not Zarr nodes.
def _quiet() -> None:
    warnings.filterwarnings("ignore", message="Consolidated metadata is currently not part")
    warnings.filterwarnings("ignore", message="Object at .* is not recognized as a component")


_quiet()


class CorruptArtifactError(Exception):
    """An artifact failed its checksum (names the node, the key and what differed)."""

    def __init__(self, node: str, key: str, detail: str) -> None:
        super().__init__(f"corrupt artifact {node}/{key}: {detail}")
        self.node, self.key, self.detail = node, key, detail


class MissingArtifactError(KeyError):
    """No committed artifact for this node and key."""


def to_jsonable(value: Any) -> Any:
    """Params and metadata as JSON (numpy to lists, paths to strings, sets sorted)."""
    import numpy as np

    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, (set, frozenset)):
        return sorted((to_jsonable(v) for v in value), key=repr)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, float) and value != value:
        return "NaN"
    if isinstance(value, bytes):
        return value.hex()
    return value


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _manifest_of(group: Path) -> dict[str, list]:
    files = {}
    for dirpath, _dirs, names in os.walk(group):
        for name in names:
            p = Path(dirpath) / name
            rel = p.relative_to(group).as_posix()
            if rel != MANIFEST:
                files[rel] = [p.stat().st_size, _sha256_file(p)]
    return dict(sorted(files.items()))


def _total(files: dict[str, list]) -> str:
    return hashlib.sha256(json.dumps(files, sort_keys=True).encode()).hexdigest()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@dataclass(frozen=True)
class ArtifactRef:
    """A committed artifact's address."""

    node: str
    key: str
    path: Path


class ArtifactStore:
    """A local-directory Zarr v3 store of content-addressed artifacts.

    ``root`` is a path or a ``file://`` URL. Other fsspec URLs are part of the design
    (the layout and the manifest-last commit are storage-agnostic) but are refused for
    now: their publish step needs a commit marker instead of ``rename``.
    """

    def __init__(self, root: str | os.PathLike[str]) -> None:
        text = os.fspath(root)
        if "://" in text:
            scheme, _, rest = text.partition("://")
            if scheme != "file":
                raise ConfigError(
                    f"store {text!r}: the {scheme}:// backend is not implemented yet; use a "
                    "local or shared-filesystem path (NFS/Lustre work) or file://"
                )
            text = rest
        self.root = Path(text).absolute()

    def __repr__(self) -> str:
        return f"ArtifactStore({str(self.root)!r})"

    # -- layout -----------------------------------------------------------------
    def path(self, node: str, key: str) -> Path:
        return self.root / node / key

    def ensure(self, node: str | None = None) -> None:
        """Create the root (and the node's) group metadata if missing."""
        for d in [self.root] + ([self.root / node] if node else []):
            meta = d / "zarr.json"
            if not meta.exists():
                d.mkdir(parents=True, exist_ok=True)
                tmp = d / f".zarr.json.{uuid.uuid4().hex}"
                tmp.write_text(_GROUP_JSON)
                os.replace(tmp, meta)

    @contextlib.contextmanager
    def lock(self, name: str) -> Iterator[None]:
        """An advisory inter-process lock (flock; shared filesystems may ignore it,
        which costs duplicate work, never correctness: publishing is a rename)."""
        d = self.root / "_locks"
        d.mkdir(parents=True, exist_ok=True)
        with open(d / f"{name}.lock", "a") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(f, fcntl.LOCK_UN)

    def prune_locks(self) -> int:
        """Delete lock files nobody holds (one is created per key computed)."""
        n = 0
        d = self.root / "_locks"
        for p in d.glob("*.lock") if d.is_dir() else ():
            with open(p, "a") as f:
                try:
                    fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    continue
                p.unlink(missing_ok=True)
                n += 1
        return n

    # -- queries ----------------------------------------------------------------
    def has(self, node: str, key: str) -> bool:
        """Is there a committed artifact? (one stat; reads no data)"""
        return (self.root / node / key / MANIFEST).is_file()

    def manifest(self, node: str, key: str) -> dict[str, Any]:
        try:
            return json.loads((self.path(node, key) / MANIFEST).read_text())
        except FileNotFoundError:
            raise MissingArtifactError(f"{node}/{key}") from None

    def attrs(self, node: str, key: str) -> dict[str, Any]:
        """The group's attrs (provenance under ``cp4d``) without opening any array."""
        try:
            meta = json.loads((self.path(node, key) / "zarr.json").read_text())
        except FileNotFoundError:
            raise MissingArtifactError(f"{node}/{key}") from None
        return meta.get("attributes", {})

    def verify(self, node: str, key: str) -> None:
        """Re-hash every file against the manifest; raise CorruptArtifactError on a mismatch."""
        try:
            man = self.manifest(node, key)
        except json.JSONDecodeError as exc:
            raise CorruptArtifactError(node, key, f"unreadable manifest ({exc})") from exc
        group = self.path(node, key)
        recorded = man.get("files", {})
        if _total(recorded) != man.get("sha256"):
            raise CorruptArtifactError(node, key, "the manifest's own checksum does not match")
        found = {}
        for dirpath, _d, names in os.walk(group):
            for name in names:
                rel = (Path(dirpath) / name).relative_to(group).as_posix()
                if rel != MANIFEST:
                    found[rel] = True
        extra = sorted(set(found) - set(recorded))
        missing = sorted(set(recorded) - set(found))
        if extra or missing:
            raise CorruptArtifactError(node, key, f"files missing {missing}, unexpected {extra}")
        for rel, (size, digest) in recorded.items():
            p = group / rel
            if p.stat().st_size != size:
                raise CorruptArtifactError(node, key, f"{rel}: size {p.stat().st_size} != {size}")
            if _sha256_file(p) != digest:
                raise CorruptArtifactError(node, key, f"{rel}: sha256 mismatch")

    def open(self, node: str, key: str, *, verify: bool = True):
        """Open a committed artifact as an ``xarray.Dataset`` (lazy, not dask-backed).

        With ``verify`` (the default) every byte is checked against the manifest first.
        """
        import xarray as xr

        if not self.has(node, key):
            raise MissingArtifactError(f"{node}/{key}")
        if verify:
            self.verify(node, key)
        _quiet()
        return xr.open_zarr(self.path(node, key), consolidated=True, chunks=None)

    def files(self, node: str, key: str) -> dict[str, Path]:
        """The artifact's side files: ``{name: absolute path}``."""
        d = self.path(node, key) / FILES_DIR
        if not d.is_dir():
            return {}
        return {p.relative_to(d).as_posix(): p for p in sorted(d.rglob("*")) if p.is_file()}

    def artifacts(self) -> list[ArtifactRef]:
        """Every committed artifact in the store."""
        out = []
        if not self.root.is_dir():
            return out
        for nd in sorted(self.root.iterdir()):
            if not nd.is_dir() or nd.name.startswith(("_", ".")):
                continue
            for kd in sorted(nd.iterdir()):
                if kd.is_dir() and not kd.name.startswith(".") and (kd / MANIFEST).is_file():
                    out.append(ArtifactRef(nd.name, kd.name, kd))
        return out

    def stale_temporaries(self, max_age_s: float = 86400.0) -> list[Path]:
        """Temporaries of dead writers (same host, pid gone) or older than ``max_age_s``."""
        out = []
        if not self.root.is_dir():
            return out
        host = socket.gethostname()
        now = time.time()
        for nd in self.root.iterdir():
            if not nd.is_dir() or nd.name.startswith(("_", ".")):
                continue
            for td in nd.iterdir():
                if not td.name.startswith(TMP_PREFIX):
                    continue
                parts = td.name[len(TMP_PREFIX) :].split("~")
                dead = len(parts) >= 3 and parts[1] == host and not _pid_alive(int(parts[2]))
                if dead or now - td.stat().st_mtime > max_age_s:
                    out.append(td)
        return sorted(out)

    def quarantined(self) -> list[Path]:
        q = self.root / "_quarantine"
        return sorted(p for p in q.glob("*/*") if p.is_dir()) if q.is_dir() else []

    # -- writes -----------------------------------------------------------------
    def staging(self, node: str, key: str) -> Path:
        """A fresh temporary directory for one write of (node, key)."""
        self.ensure(node)
        name = f"{TMP_PREFIX}{key}~{socket.gethostname()}~{os.getpid()}~{uuid.uuid4().hex[:8]}"
        d = self.root / node / name
        d.mkdir()
        return d

    def commit(
        self,
        node: str,
        key: str,
        dataset,
        provenance: dict[str, Any],
        staging: Path,
        files_dir: Path | None = None,
    ) -> bool:
        """Write ``dataset`` + side files under ``staging``, verify, publish atomically.

        ``staging`` comes from :meth:`staging` and must hold nothing but what this call
        writes; ``files_dir`` holds the side files to publish under ``files/``.
        Returns ``False`` when another writer published the same key first (its
        artifact is kept; pure nodes make the two identical in data).
        """
        import zarr

        group = staging / "group"
        ds = dataset.copy()
        for var in ds.variables.values():
            var.encoding = {}
        _quiet()
        delayed = ds.to_zarr(group, mode="w-", consolidated=False, zarr_format=3, compute=False)
        delayed.compute(scheduler="synchronous")
        zarr.open_group(group, mode="r+").attrs.update({"cp4d": to_jsonable(provenance)})
        if files_dir is not None and files_dir.is_dir() and any(files_dir.iterdir()):
            os.rename(files_dir, group / FILES_DIR)
        zarr.consolidate_metadata(group)
        # Verify before publishing: the consolidated metadata (what readers open) must
        # describe every variable with its shape. Parsing JSON is enough; the bytes
        # themselves are pinned by the manifest below.
        meta = json.loads((group / "zarr.json").read_text())
        arrays = (meta.get("consolidated_metadata") or {}).get("metadata", {})
        for name, var in ds.variables.items():
            if name not in arrays or tuple(arrays[name].get("shape", ())) != var.shape:
                raise RuntimeError(
                    f"{node}/{key}: variable {name!r} is missing from the written group"
                )
        files = _manifest_of(group)
        man = {"format": 1, "node": node, "key": key, "files": files, "sha256": _total(files)}
        (group / MANIFEST).write_text(json.dumps(man, indent=1))
        final = self.path(node, key)
        try:
            os.rename(group, final)
        except OSError as exc:
            if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                raise
            return False
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        return True

    def quarantine(self, node: str, key: str, reason: str) -> Path | None:
        """Move a corrupt artifact aside (never deleted silently); None if already gone."""
        dest = (
            self.root
            / "_quarantine"
            / node
            / f"{key}-{time.strftime('%Y%m%dT%H%M%S')}-{uuid.uuid4().hex[:6]}"
        )
        dest.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.rename(self.path(node, key), dest)
        except FileNotFoundError:
            return None
        (dest.parent / f"{dest.name}.reason.txt").write_text(reason + "\n")
        return dest

    def remove(self, path: Path) -> None:
        """Delete an artifact/temporary: first renamed away (atomic), then removed."""
        trash = path.parent / f".trash-{path.name}-{uuid.uuid4().hex[:6]}"
        try:
            os.rename(path, trash)
        except FileNotFoundError:
            return
        shutil.rmtree(trash, ignore_errors=True)
