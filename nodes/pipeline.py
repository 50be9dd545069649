"""The cp4d scene spine as the engine's pipeline: [plan ->] lift -> refine -> simulate -> compose
-> render -> metrics -> evaluate.

Select it with ``cp4d --pipeline nodes.pipeline:PIPELINE`` or ``CP4D_PIPELINE``; it is the
project's default once ``cp4d_graph/defaults.py`` names it.
"""

from __future__ import annotations

from cp4d_graph.pipeline import Pipeline
from cp4d_graph.scene.params import engine_scene, prompt_scene
from nodes.compose import compose
from nodes.estimate import describe, measured_rates
from nodes.evaluate import evaluate
from nodes.lift import lift
from nodes.metrics import metrics
from nodes.plan import expand, plan
from nodes.refine import refine
from nodes.render import render_node
from nodes.simulate import simulate
from nodes.warmup import start as start_warmup


def load_spine_scene(path, defaults=None, overrides=None):
    """The spine's scene loader: ``engine_scene`` (validation with file lines), then the
    checks that need the solvers' rules but no work: an MPM object too stiff for its
    preset's substep budget is bad input (``SceneError``, exit 2), found before any node
    runs rather than inside ``simulate``."""
    from cp4d_graph.scene.load import SceneError, SceneIssue
    from cp4d_graph.scene.marks import load_marked_file
    from nodes.runs import mpm_stiffness_problems
    from solvers.errors import ConfigError

    scene = engine_scene(path, defaults, overrides)
    if scene.expand:  # a prompt scene: its objects exist only after `plan` (checked there)
        return scene
    marked = None

    def line(at: tuple) -> int | None:
        nonlocal marked
        marked = marked or load_marked_file(scene.source)
        return marked.key_lines.get(at) or marked.line(at)

    try:
        problems = mpm_stiffness_problems(scene.params, scene.root)
    except ConfigError as exc:  # the solver refuses the MPM settings themselves
        at = ("settings", "mpm")
        raise SceneError(
            [SceneIssue(str(scene.source), line(at), "settings.mpm", str(exc))]
        ) from None
    if problems:
        names = list(scene.params["objects"])
        issues = []
        for name, msg in problems:
            at = ("objects", names.index(name), "material", "E")
            issues.append(
                SceneIssue(str(scene.source), line(at), f"objects[{at[1]}].material.E", msg)
            )
        raise SceneError(issues)
    return scene


PIPELINE = Pipeline(
    "cp4d",
    [plan, lift, refine, simulate, compose, render_node, metrics, evaluate],
    load_scene=load_spine_scene,
    doc="[prompt -> plan ->] scene -> lift -> refine (Theta, dGamma) -> simulate -> compose -> render (videos) -> metrics -> evaluate",
    prelude=("plan",),
    expand=expand,
    load_prompt=prompt_scene,
    estimate=describe,
    calibrate=measured_rates,
    warmup=start_warmup,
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
