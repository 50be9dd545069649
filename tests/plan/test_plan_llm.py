"""The plan node with the LLM backend, end to end: the real HTTP client against a server
on 127.0.0.1, its answers merged into the plan with their source, and the key in no file
of the store."""

from __future__ import annotations

import json

from cp4d_graph import build
from nodes.pipeline import PIPELINE
from tests.backends.test_llm import serve  # noqa: F401 - the loopback server fixture

from .conftest import built_plan, write_yaml

PROMPT = "On a wooden table, a red rubber ball falls and bounces."
SPLIT = {
    "T_b": "a wooden table",
    "T_f": "a red rubber ball falls and bounces",
    "objects": [{"phrase": "a red rubber ball", "noun": "ball", "count": 1,
                 "colour_words": ["red"], "material_words": ["rubber"],
                 "motion": "falls and bounces", "relation": {"type": "onto", "target": None}}],
}  # fmt: skip
MATERIALS = {"materials": [{"name": "ball", "noun": "ball", "kind": "elastic", "model": "neo_hookean",
              "E": 2.5e5, "nu": 0.42, "density": 1150.0, "friction": 0.8, "restitution": 0.7,
              "reason": "rubber"}]}  # fmt: skip
FORCES = {"gravity": [0.0, -9.81, 0.0], "objects": [{"name": "ball",
    "height_m": 0.4, "velocity": [0.0, 0.0, 0.0], "angular_velocity": [0.0, 0.0, 0.0],
    "damping": 0.0}]}  # fmt: skip


def test_llm_answers_enter_the_plan_with_their_source_and_no_key_in_the_store(
    tmp_path,
    serve,  # noqa: F811 - the fixture imported above
    monkeypatch,
):
    secret = "sk-cp4d-loopback-secret-1234"
    monkeypatch.setenv("CP4D_LLM_API_KEY", secret)
    script, url = serve([json.dumps(SPLIT), json.dumps(MATERIALS), json.dumps(FORCES)])
    path = write_yaml(tmp_path / "llm.yaml", {
        "prompt": PROMPT, "duration": 0.3,
        "backends": {"parse": {"name": "grammar"},
                     "llm": {"name": "openai", "base_url": url, "model": "tiny-test", "timeout_s": 10}},
    })  # fmt: skip
    store = tmp_path / "store"
    scene = PIPELINE.load_scene(path, {}, {})
    report = build(PIPELINE, [scene], str(store), until=["plan"], progress=False)
    assert report.ok, json.dumps(report.records, default=str)[-1500:]
    assert len(script.requests) == 3  # split, materials, forces: one good answer each
    assert all(r["headers"].get("Authorization") == f"Bearer {secret}" for r in script.requests)
    plan = built_plan(store, scene.name)
    (ball,) = plan["objects"].values()
    mat = ball["material"]
    assert mat["E"] == 2.5e5 and mat["source"]["E"] == "llm:tiny-test"
    assert mat["density"] == 1150.0 and mat["source"]["density"] == "llm:tiny-test"
    assert ball["motion"]["height_m"] == 0.4
    # The key is in no file of the store: artifacts, attrs, index.
    for f in store.rglob("*"):
        if f.is_file():
            assert secret.encode() not in f.read_bytes(), f
