"""cp4d_graph: the cached graph engine of cp4d (nodes, keys, Zarr store, Dask builds).

Public API (imported lazily so that ``cp4d --help`` stays light)::

    from cp4d_graph import node, param, Artifact, NodeContext, Pipeline, Scene
    from cp4d_graph import build, open_scene, ArtifactStore, load_pipeline
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "node": "contract",
    "param": "contract",
    "Param": "contract",
    "Node": "contract",
    "Artifact": "contract",
    "NodeContext": "contract",
    "Pipeline": "pipeline",
    "Scene": "pipeline",
    "SceneFailure": "pipeline",
    "load_scene_file": "pipeline",
    "load_dataset": "pipeline",
    "load_pipeline": "pipeline",
    "lookup": "pipeline",
    "build": "engine",
    "plan": "engine",
    "compute": "engine",
    "open_scene": "engine",
    "load_scenes": "engine",
    "BuildReport": "engine",
    "ArtifactStore": "store",
    "CorruptArtifactError": "store",
    "MissingArtifactError": "store",
    "cache_key": "keys",
    "encode": "keys",
    "UnhashableValueError": "keys",
    "CacheEvent": "events",
    "EventKind": "events",
    "MissReason": "events",
    "StageStatus": "index",
    "read_index": "index",
    "plan_threads": "threads",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module 'cp4d_graph' has no attribute {name!r}")
