"""Scene indexes: per scene, the key each stage resolved to, its status and its error.

One JSON file per scene at ``<store>/_index/<scene>.json``, replaced atomically under
an inter-process lock, so two builds of one store never lose a scene's record.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from solvers.errors import ConfigError

from .store import ArtifactStore, to_jsonable

INDEX_DIR = "_index"


class StageStatus(StrEnum):
    """The outcome of one stage of one scene."""

    OK = "ok"
    """The artifact is committed (built now or a cache hit)."""
    FAILED = "failed"
    """The node raised; ``error`` holds type, message and node."""
    SKIPPED = "skipped"
    """Not run because an input failed."""


@dataclass
class StageRecord:
    node: str
    key: str | None
    status: StageStatus
    parts: dict[str, Any] = field(default_factory=dict)
    event: dict[str, Any] | None = None
    error: dict[str, Any] | None = None
    wall_time_s: float | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "node": self.node,
            "key": self.key,
            "status": self.status.value,
            "parts": to_jsonable(self.parts),
            "event": self.event,
            "error": self.error,
            "wall_time_s": self.wall_time_s,
        }


def read_index(store: ArtifactStore, scene: str) -> dict[str, Any] | None:
    """A scene's index as stored, or None if the scene was never built.

    An unreadable index (edited by hand, a disk error) is kept aside as
    ``<scene>.json.unreadable`` with a warning, and the scene counts as not built: its
    artifacts are still there, so the next build resolves it again from cache hits.
    """
    rel = f"{INDEX_DIR}/{scene}.json"
    text = store.read_text(rel)
    if text is None:
        return None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        store.write_text(f"{rel}.unreadable", text)
        print(
            f"cp4d: warning: index of scene {scene!r} is unreadable ({exc}); kept as {rel}.unreadable",
            file=sys.stderr,
        )
        return None


def scenes(store: ArtifactStore) -> list[str]:
    return store.list_names(INDEX_DIR, ".json")


def scene_status(record: Mapping[str, Any]) -> str:
    """``ok``, or ``failed`` when loading or any stage failed or was skipped."""
    if record.get("error"):
        return "failed"
    bad = [s for s in record.get("stages", {}).values() if s["status"] != StageStatus.OK.value]
    return "failed" if bad else "ok"


def update_index(
    store: ArtifactStore,
    scene: str,
    stages: Mapping[str, StageRecord],
    *,
    source: str | None,
    pipeline: str,
    error: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Merge this build's stage records into the scene's index (other stages are kept)."""
    with store.lock(f"index-{scene}"):
        record = read_index(store, scene) or {"scene": scene, "stages": {}}
        record.update(
            source=source,
            pipeline=pipeline,
            updated=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            error=error,
        )
        # With a scene-level error the stages that did run (a prelude) are still recorded.
        for name, st in stages.items():
            record["stages"][name] = st.to_json()
        record["status"] = scene_status(record)
        store.write_text(f"{INDEX_DIR}/{scene}.json", json.dumps(record, indent=1))
    return record


def referenced(store: ArtifactStore) -> set[tuple[str, str]]:
    """Every (node, key) that some scene index points to."""
    out = set()
    for name in scenes(store):
        text = store.read_text(f"{INDEX_DIR}/{name}.json") or "{}"
        try:
            rec = json.loads(text)
        except json.JSONDecodeError as exc:
            # Never guess what an unreadable index referenced: gc would delete its data.
            raise ConfigError(
                f"index of scene {name!r} is unreadable ({exc}); rebuild that scene (or "
                f"remove {INDEX_DIR}/{name}.json) before collecting garbage"
            ) from exc
        for st in rec.get("stages", {}).values():
            if st.get("key"):
                out.add((st["node"], st["key"]))
    return out
