"""The cp4d scene spine as the engine's pipeline: lift -> simulate -> compose -> render -> metrics
-> evaluate.

Select it with ``cp4d --pipeline nodes.pipeline:PIPELINE`` or ``CP4D_PIPELINE``; it is the
project's default once ``cp4d_graph/defaults.py`` names it.
"""

from __future__ import annotations

from cp4d_graph.pipeline import Pipeline
from cp4d_graph.scene.params import engine_scene
from nodes.compose import compose
from nodes.evaluate import evaluate
from nodes.lift import lift
from nodes.metrics import metrics
from nodes.render import render_node
from nodes.simulate import simulate

PIPELINE = Pipeline(
    "cp4d",
    [lift, simulate, compose, render_node, metrics, evaluate],
    load_scene=engine_scene,
    doc="scene file -> lift -> simulate -> compose -> render (videos) -> metrics -> evaluate",
)


def video_paths(store, scene: str) -> dict[str, str]:
    """The side files (videos, PLY frames) of a built scene's ``render`` stage, by name.

    ``cp4d run`` prints these after a build (the CLI calls this for the spine pipeline).
    """
    from cp4d_graph.index import read_index
    from cp4d_graph.store import ArtifactStore

    store = store if isinstance(store, ArtifactStore) else ArtifactStore(str(store))
    rec = read_index(store, scene)
    st = None if rec is None else rec["stages"].get("render")
    if st is None or st["status"] != "ok":
        return {}
    return {name: str(path) for name, path in store.files(st["node"], st["key"]).items()}
