"""The cp4d scene spine as the engine's pipeline: lift -> simulate -> compose -> render -> metrics.

Select it with ``cp4d --pipeline nodes.pipeline:PIPELINE`` or ``CP4D_PIPELINE``; it is the
project's default once ``cp4d_graph/defaults.py`` names it.
"""

from __future__ import annotations

from cp4d_graph.pipeline import Pipeline
from cp4d_graph.scene.params import engine_scene
from nodes.compose import compose
from nodes.lift import lift
from nodes.metrics import metrics
from nodes.render import render_node
from nodes.simulate import simulate

PIPELINE = Pipeline(
    "cp4d",
    [lift, simulate, compose, render_node, metrics],
    load_scene=engine_scene,
    doc="scene file -> lift -> simulate -> compose -> render (videos) -> metrics",
)
