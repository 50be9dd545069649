"""The prelude through the real engine: a prompt scene plans, expands and builds; the
explicit fields win field by field; a motion edit recomputes plan and simulate but not
lift; a failing plan stops only its scene; bad prompt input is exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cp4d_graph import build
from cp4d_graph.engine import load_scenes
from nodes.pipeline import PIPELINE

from .conftest import built_plan, cli, executed, index, write_yaml

GRAMMAR = {"parse": {"name": "grammar"}}


def prompt_file(tmp_path: Path, stem: str, prompt: str, **fields) -> Path:
    return write_yaml(tmp_path / f"{stem}.yaml", {"prompt": prompt, "backends": GRAMMAR, **fields})


def expanded(store: Path, path: Path):
    """The scene of ``path`` after its plan was built (the expand hook's output)."""
    from cp4d_graph import open_scene

    scene = PIPELINE.load_scene(path, {}, {})
    report = build(PIPELINE, [scene], str(store), until=["plan"], progress=False)
    assert report.ok, report.records
    return PIPELINE.expand(scene, open_scene(str(store), scene.name))


def test_explicit_fields_override_field_by_field(tmp_path):
    path = prompt_file(
        tmp_path, "ov", "In a park, a steel ball falls onto a jelly cube.",
        duration=0.4, ground={"friction": 0.9},
        objects=[{"name": "cube", "material": {"E": 3.0e4}},
                 {"name": "ball", "color": [0.1, 0.2, 0.9], "position": [0.0, 0.9, 0.0]}],
    )  # fmt: skip
    sc = expanded(tmp_path / "store", path)
    p = sc.params
    from nodes.plan.estimate import table

    cube, ball = p["materials"]["cube"], p["materials"]["ball"]
    # the written E wins; nu and density stay the table's (field by field)
    assert cube["E"] == 3.0e4
    assert cube["nu"] == table()["jelly"]["nu"] and cube["density"] == table()["jelly"]["density"]
    assert ball["density"] == table()["steel"]["density"]
    assert p["geometry"]["ball"]["color"] == [0.1, 0.2, 0.9]
    assert p["initial"]["ball"]["position"] == [0.0, 0.9, 0.0]
    assert p["time"]["duration"] == 0.4
    # ground: friction written, restitution and texture from the plan's background
    assert p["ground"]["collider"]["friction"] == 0.9
    assert p["ground"]["look"]["texture"] == "grass"
    plan = p["plan"]
    assert plan["objects"]["cube"]["material"]["source"]["E"] == "scene file"
    assert plan["objects"]["cube"]["material"]["source"]["nu"].startswith("table:jelly")
    assert "objects.cube.material.E" in plan["overrides"]
    # the contract keys
    for k in ("prompt", "T_b", "T_f", "background", "objects", "forces", "warnings"):
        assert k in plan
    assert list(plan["objects"]) == p["objects"]


def test_kind_override_takes_the_kinds_parameters(tmp_path):
    path = prompt_file(
        tmp_path, "kind", "On a floor, a wooden block falls.",
        objects=[{"name": "block", "material": {"kind": "plastic"}}],
    )  # fmt: skip
    m = expanded(tmp_path / "store", path).params["materials"]["block"]
    assert m["kind"] == "plastic" and m["yield_stress"] > 0


def test_motion_edit_recomputes_plan_and_simulate_not_lift(tmp_path):
    store = tmp_path / "store"
    small = {"position": [0.0, 0.6, 1.2], "look_at": [0.0, 0.25, 0.0], "width": 64, "height": 48}
    fields = {"duration": 0.3, "name": "edit", "cameras": {"reference": small},
              "settings": {"place": {"iters": 3, "rounds": 1, "blur": [0.0]}}}  # fmt: skip
    a = prompt_file(tmp_path, "a", "On a wooden floor, a steel ball falls.", **fields)
    r1 = build(PIPELINE, load_scenes(PIPELINE, a, False), str(store), until=["simulate"],
               progress=False)  # fmt: skip
    stage1 = {"background_image", "composite_image", "segment", "depth", "lift_background",
              "foreground", "lift_foreground", "place"}  # fmt: skip
    assert r1.ok and executed(r1, "edit") == {"plan", "lift", "refine", "simulate"} | stage1
    b = prompt_file(tmp_path, "b", "On a wooden floor, a steel ball is thrown.", **fields)
    r2 = build(PIPELINE, load_scenes(PIPELINE, b, False), str(store), until=["simulate"],
               progress=False)  # fmt: skip
    assert r2.ok
    # refine starts from the new initial conditions (a pass-through without guidance)
    assert executed(r2, "edit") == {"plan", "refine", "simulate"}
    assert r2.executed == 3
    st = index(store, "edit")["stages"]
    assert st["lift"]["event"]["kind"] == "hit"
    assert st["simulate"]["event"]["reason"] == "params-changed"
    assert "initial" in st["simulate"]["event"]["detail"]
    # the same prompt again: everything is a hit
    r3 = build(PIPELINE, load_scenes(PIPELINE, b, False), str(store), until=["simulate"],
               progress=False)  # fmt: skip
    assert r3.executed == 0 and executed(r3, "edit") == set()


def test_failing_plan_stops_only_its_scene(tmp_path):
    ds = write_yaml(tmp_path / "ds.yaml", {
        "defaults": {"backends": GRAMMAR, "duration": 0.3},
        "prompts": [{"prompt": "On a floor, a wooden block falls.", "name": "good"},
                    {"prompt": "Slowly, quickly and gently.", "name": "bad"}],
    })  # fmt: skip
    store = tmp_path / "store"
    assert cli("build", str(ds), "--store", str(store), "--until", "lift") == 1
    good, bad = index(store, "good"), index(store, "bad")
    assert good["status"] == "ok" and good["stages"]["lift"]["status"] == "ok"
    assert bad["stages"]["plan"]["status"] == "failed"
    assert "found no object" in bad["stages"]["plan"]["error"]["message"]
    assert bad["stages"]["lift"]["status"] == "skipped"
    assert bad["stages"]["lift"]["error"]["node"] == "plan"


def test_until_plan_builds_only_the_plan(tmp_path, capsys):
    store = tmp_path / "store"
    text = "On a snowy field, two red rubber balls fall from a height of 2 m."
    assert cli("run", text, "--store", str(store), "--until", "plan") == 0
    (rec,) = [json.loads(p.read_text()) for p in (store / "_index").glob("*.json")]
    assert list(rec["stages"]) == ["plan"] and rec["status"] == "ok"
    p = built_plan(store, rec["scene"])
    assert p["objects"]["ball_1"]["motion"]["height_m"] == 2.0
    assert p["background"]["surface"] == "snow"
    assert cli("status", "--store", str(store), "--explain") == 0
    assert "plan" in capsys.readouterr().out


def test_backend_identity_in_the_key_never_a_secret(tmp_path, monkeypatch):
    monkeypatch.setenv("CP4D_TEST_KEY", "sk-not-in-any-artifact")
    path = prompt_file(tmp_path, "llm", "On a floor, a wooden block falls.")
    scene = PIPELINE.load_scene(path, {}, {})
    assert scene.params["backends"]["parse"]["name"] == "grammar"
    path2 = write_yaml(tmp_path / "llm2.yaml", {
        "prompt": "On a floor, a wooden block falls.",
        "backends": {"llm": {"name": "openai", "base_url": "http://127.0.0.1:9/v1",
                             "model": "tiny", "api_key_env": "CP4D_TEST_KEY"}},
    })  # fmt: skip
    s2 = PIPELINE.load_scene(path2, {}, {})
    store = tmp_path / "store"
    build(PIPELINE, [scene, s2], str(store), until=["plan"], progress=False)
    parts = index(store, "llm2")["stages"]["plan"]["parts"]["params"]
    assert parts["backends.llm"]["api_key_env"] == "CP4D_TEST_KEY"
    assert (
        index(store, "llm")["stages"]["plan"]["key"]
        != index(store, "llm2")["stages"]["plan"]["key"]
    )
    for f in store.rglob("*"):
        if f.is_file():
            assert b"sk-not-in-any-artifact" not in f.read_bytes(), f


def test_infeasible_plan_gets_the_scene_file_error(tmp_path):
    store = tmp_path / "store"
    p = prompt_file(tmp_path, "stiff", "On a floor, a jelly cube falls.", duration=0.3,
                    objects=[{"name": "cube", "material": {"E": 1.0e10}}])  # fmt: skip
    explicit = write_yaml(tmp_path / "stiff_file.yaml", {
        "name": "stiff_file", "duration": 0.3, "preset": "draft",
        "ground": {"height": 0.0},
        "objects": [{"name": "cube", "shape": {"box": {"extents": [0.2, 0.2, 0.2]}},
                     "position": [0, 0.7, 0],
                     "material": {"kind": "elastic", "E": 1.0e10, "nu": 0.3, "density": 1050}}],
    })  # fmt: skip
    # A scene file is refused at load (exit 2); the plan's scene, known only after `plan`,
    # stops in simulate before any solver work.
    from cp4d_graph.scene.load import SceneError

    with pytest.raises(SceneError) as file_error:
        PIPELINE.load_scene(explicit, {}, {})
    r = build(PIPELINE, [PIPELINE.load_scene(p, {}, {})], str(store), until=["simulate"],
              progress=False)  # fmt: skip
    e1 = r.records["stiff"]["stages"]["simulate"]["error"]
    assert e1["type"] == "InfeasibleSceneError"
    # the same message, naming the object (same size, so the same dx and wave speed)
    assert e1["message"].startswith("object 'cube': E=1e+10 Pa")
    assert "object 'cube': E=1e+10 Pa" in str(file_error.value)
    assert "lower E" in e1["message"] and "lower E" in str(file_error.value)


BAD = [
    ({"prompt": 5}, "prompt: must be a sentence"),
    ({"prompt": "A ball falls.", "duraton": 1}, "did you mean 'duration'"),
    ({"prompt": "A ball falls.", "objects": [{"material": {"E": 1e5}}]}, "missing required key 'name'"),
    ({"prompt": "A ball falls.", "objects": [{"name": "ball", "material": {"nu": 0.5}}]}, "objects[0].material.nu"),
    ({"prompt": "A ball falls.", "backends": {"parse": {"name": "gramar"}}}, "did you mean 'grammar'"),
    ({"prompt": "A ball falls.", "backends": {"llm": {"name": "openai", "base_url": "u", "model": "m",
                                                      "api_key": "sk"}}}, "never write a key"),
]  # fmt: skip


@pytest.mark.parametrize(("doc", "message"), BAD)
def test_bad_prompt_input_is_exit_2_with_file_and_line(tmp_path, capsys, doc, message):
    path = write_yaml(tmp_path / "bad.yaml", doc)
    assert cli("run", str(path), "--store", str(tmp_path / "s")) == 2
    err = capsys.readouterr().err
    assert message in err
    assert f"{path}:" in err  # file:line
    assert not (tmp_path / "s" / "_index").exists()  # nothing written


def test_not_a_file_nor_a_prompt_is_exit_2(tmp_path, capsys):
    assert cli("run", "two words", "--store", str(tmp_path / "s")) == 2
    assert "scene file not found" in capsys.readouterr().err
    bad = write_yaml(tmp_path / "ds.yaml", {"prompts": [{"prompt": "A ball falls.", "colour": 1}]})
    assert cli("build", str(bad), "--store", str(tmp_path / "s")) == 2


def test_expand_failure_is_recorded_for_that_scene(tmp_path):
    # the written position puts the ball inside the cube: found once the plan has placed
    # the cube, so the scene fails at <expand> (exit 1) with the file's line; others build
    bad = prompt_file(tmp_path, "overlap", "In a park, a steel ball falls onto a jelly cube.",
                      objects=[{"name": "ball", "position": [0.0, 0.1, 0.0]}])  # fmt: skip
    good = prompt_file(tmp_path, "fine", "On a floor, a wooden block falls.")
    ds = write_yaml(tmp_path / "ds.yaml", {"scenes": [bad.name, good.name]})
    store = tmp_path / "store"
    assert cli("build", str(ds), "--store", str(store), "--until", "lift") == 1
    rec = index(store, "overlap")
    assert rec["status"] == "failed" and rec["error"]["node"] == "<expand>"
    assert f"{bad}:" in rec["error"]["message"] and "overlap" in rec["error"]["message"]
    assert rec["stages"]["plan"]["status"] == "ok"
    assert index(store, "fine")["status"] == "ok"


def test_a_lone_emitter_has_no_stage1_view(tmp_path):
    """physbench's fluid_juice_pour (issue 15): Stage I draws nothing for a lone emitter
    (its fluid is not there at t = 0); with a Stage I view the image editor refused it
    ("every object rests on another"). It now runs as a scene file does."""
    path = prompt_file(tmp_path, "pour", "On a checkered floor, orange juice pours onto the floor.")
    sc = expanded(tmp_path / "store", path)
    p = sc.params
    assert [o["template"] for o in p["plan"]["objects"].values()] == ["emitter"]
    assert "stage1" not in p and "placement" not in p
    # a drawn object keeps its view
    path = prompt_file(tmp_path, "drop", "On a checkered floor, a red ball falls.")
    assert list(expanded(tmp_path / "store2", path).params["stage1"]["objects"]) == ["ball"]
