"""The split and the plan: counts, colours, scale words, heights, relations, materials
with their sources, fallbacks for unknown nouns, clamping, LLM answers merged."""

from __future__ import annotations

import math

import pytest
import yaml

from backends.parse import TABLE, GrammarParser, lexicon, load_planner, resolve_parser_name
from nodes.plan.estimate import (
    RANGES,
    clamp_material,
    estimate,
    merge_answers,
    plan_material,
    scene_name,
    table,
)

P = GrammarParser()


def plan_of(text: str) -> dict:
    return estimate(text, P.split(text))


def test_table_has_40_materials_with_references():
    data = yaml.safe_load(TABLE.read_text())
    rows = data["materials"]
    assert len(rows) >= 40
    for must in ("rubber", "jelly", "steel", "wood", "glass", "foam", "clay", "plasticine",
                 "dough", "sand", "snow", "water", "honey"):  # fmt: skip
        assert must in table()
    kinds = {r["kind"] for r in rows}
    assert kinds == {"rigid", "elastic", "plastic", "granular", "snow", "fluid"}
    for r in rows:
        assert r["ref"], r["name"]
        for field, ref in r["ref"].items():
            assert ref in data["references"], (r["name"], field, ref)
            assert field in r or field in (r.get("params") or {}), (r["name"], field)
        if r["kind"] != "fluid":
            assert 0 <= r["nu"] < 0.5 and r["E"] > 0
        assert r["density"] > 0


def test_standard_format_split():
    s = P.split("On a wooden table, two red rubber balls fall from a height of 2 m and bounce.")
    assert s["T_b"] == "On a wooden table"
    assert s["T_f"] == "two red rubber balls fall from a height of 2 m and bounce"
    (ball,) = s["objects"]
    assert (ball["noun"], ball["count"], ball["colour_words"], ball["material_words"]) == (
        "ball", 2, ["red"], ["rubber"])  # fmt: skip
    assert s["motion"]["verb"] == "fall" and s["motion"]["height_m"] == 2.0
    p = estimate("x", s)
    assert list(p["objects"]) == ["ball_1", "ball_2"]
    for o in p["objects"].values():
        # bottom of the ball 2 m above the table: centre at 2 m + radius
        assert o["position"][1] == pytest.approx(2.0 + 0.5 * o["dims_m"][1])
        assert o["color"] == lexicon()["colours"]["red"]
    x = [o["position"][0] for o in p["objects"].values()]
    assert abs(x[0] - x[1]) > p["objects"]["ball_1"]["size_m"]  # side by side, no overlap
    assert p["background"]["surface"] == "wood" and p["background"]["surroundings"] == "room"
    assert p["forces"]["gravity"] == [0.0, -9.81, 0.0]
    # a fall from 2 m lasts sqrt(2 h / g); the clip shows it and the bounce
    assert p["duration"] >= math.sqrt(2 * 2.0 / 9.81)


def test_multi_object_relation_and_materials():
    p = plan_of("In a park, a steel ball falls onto a jelly cube.")
    ball, cube = p["objects"]["ball"], p["objects"]["cube"]
    assert (ball["category"], cube["category"]) == ("rigid", "elastic")
    assert ball["relation"] == {"type": "onto", "target": "cube"}
    assert cube["motion"]["rest_on"] == "ground"
    assert cube["position"][1] == pytest.approx(0.5 * cube["dims_m"][1])
    # above the cube: x aligned, bottom above the cube's top
    assert ball["position"][0] == pytest.approx(cube["position"][0])
    assert ball["position"][1] - 0.5 * ball["dims_m"][1] > cube["dims_m"][1]
    assert ball["material"]["E"] == table()["steel"]["E"]
    assert ball["material"]["source"]["E"].startswith("table:steel")
    assert cube["material"]["source"]["kind"].startswith("table:jelly")
    assert p["background"]["surroundings"] == "open_sky" and p["background"]["surface"] == "grass"


@pytest.mark.parametrize(("word", "factor"), [("tiny", 0.35), ("large", 1.6), ("huge", 2.5)])
def test_scale_words(word, factor):
    base = plan_of("On a floor, a wooden block falls.")["objects"]["block"]["size_m"]
    got = plan_of(f"On a floor, a {word} wooden block falls.")["objects"]["block"]
    assert got["size_m"] == pytest.approx(base * factor)
    assert word in got["size_source"]


def test_explicit_size_and_speed():
    p = plan_of("On a floor, a 30 cm rubber ball is thrown at 4 m/s.")
    ball = p["objects"]["ball"]
    assert ball["size_m"] == pytest.approx(0.3)
    assert ball["motion"]["velocity"][0] == pytest.approx(4.0)


@pytest.mark.parametrize(
    ("text", "verb", "check"),
    [
        ("On a floor, a wooden block is thrown.", "throw", lambda o: o["motion"]["velocity"][0] > 0),
        ("On a floor, a wooden block slides.", "slide", lambda o: o["motion"]["velocity"][1] == 0),
        ("On a floor, a wooden block is pushed.", "push", lambda o: o["motion"]["rest_on"] == "ground"),
        ("On a floor, a steel ball rolls.", "roll",  # rolling without slipping: w = -v / r
         lambda o: o["motion"]["angular_velocity"][2] == pytest.approx(
             -o["motion"]["velocity"][0] / (0.5 * o["dims_m"][0]))),
        ("On a floor, a lump of clay is squashed.", "squash", lambda o: o["motion"]["velocity"][1] < 0),
        ("On a floor, a gold coin spins.", "spin", lambda o: o["motion"]["angular_velocity"][1] > 0),
        ("On a floor, a pile of sand collapses.", "collapse", lambda o: o["motion"]["velocity"] == [0, 0, 0]),
    ],
)  # fmt: skip
def test_motion_verbs(text, verb, check):
    p = plan_of(text)
    o = next(iter(p["objects"].values()))
    assert o["motion"]["verb"] == verb
    assert check(o)


def test_roll_down_adds_an_incline():
    p = plan_of("A steel ball rolls down a wooden ramp.")
    assert "ramp" in p["props"] and p["objects"]["ball"]["motion"]["rest_on"] == "ramp"


def test_pour_is_an_emitter():
    p = plan_of("In a kitchen, honey is poured onto a plate.")
    honey = p["objects"]["honey"]
    assert honey["template"] == "emitter" and honey["category"] == "fluid"
    em = honey["material"]["emitter"]
    assert em["rate"] > 0 and 0 < em["stop"] < p["duration"]
    # honey's XSPH viscosity is above water's (its dynamic viscosity is 5000 x)
    water = plan_of("In a kitchen, water is poured onto a plate.")["objects"]["water"]
    assert honey["material"]["viscosity"] > water["material"]["viscosity"]


def test_melt_makes_a_soft_plastic():
    p = plan_of("On a table, a cube of ice melts into a puddle.")
    o = p["objects"]["cube"]
    assert o["category"] == "plastic"
    assert any("melt" in w for w in p["warnings"])


def test_defaults_and_fallbacks_are_recorded():
    # a ball is rubber by default; a cube of jelly is jelly
    assert plan_of("A ball falls.")["objects"]["ball"]["material"]["row"] == "rubber"
    assert plan_of("A cube of jelly falls.")["objects"]["cube"]["material"]["row"] == "jelly"
    # an unknown noun falls back through the lexical hierarchy, recorded as a fallback
    p = plan_of("A kettlebell falls onto the floor.")
    kb = p["objects"]["kettlebell"]
    assert kb["material"]["row"] == "metal" and kb["category"] == "rigid"
    assert "fallback" in kb["material"]["source"]["kind"]
    assert any("kettlebell" in w and "fell back" in w for w in p["warnings"])
    # a misspelt noun: the closest known word
    p = plan_of("A rubbr ball falls.")
    assert p["objects"]["ball"]["material"]["row"] == "rubber"
    p = plan_of("A zorbbel falls.")
    assert any("zorbbel" in w for w in p["warnings"])


def test_out_of_range_values_are_clamped_with_a_warning():
    mat = plan_material(table()["jelly"], "test")
    mat["E"], mat["nu"] = 1.0e12, 0.7
    warnings: list[str] = []
    clamp_material("cube", mat, warnings)
    assert mat["E"] == 1.0e8 and mat["nu"] == RANGES["nu"][1]
    assert len(warnings) == 2 and "clamped" in mat["source"]["E"]


def test_llm_answers_merge_value_by_value():
    split = P.split("In a park, a steel ball falls onto a jelly cube.")
    from nodes.plan.estimate import material_row

    groups = []
    warnings: list[str] = []
    for obj in split["objects"]:
        row, why = material_row(obj, warnings)
        groups.append({"split": obj, "mat": plan_material(row, why)})
    motion = dict(split["motion"])
    merge_answers(
        groups, motion,
        [{"density": 7800.0}, {"kind": "elastic", "E": 2.0e4, "nu": 0.35}],
        {"height_m": 0.8, "damping": 0.1},
        "llm:test-model", warnings,
    )  # fmt: skip
    ball, cube = groups[0]["mat"], groups[1]["mat"]
    assert ball["density"] == 7800.0 and ball["source"]["density"] == "llm:test-model"
    assert ball["source"]["E"].startswith("table:steel")  # not answered: the table's
    assert cube["E"] == 2.0e4 and cube["source"]["E"] == "llm:test-model"
    assert cube["source"]["density"].startswith("table:jelly")
    assert motion["height_m"] == 0.8 and motion["forces"] == {"damping": 0.1}
    # a kind change takes the other parameters of the new kind's reference row
    merge_answers(groups[:1], {}, [{"kind": "plastic"}], None, "llm:m", warnings)
    assert ball["kind"] == "plastic" and "yield_stress" in ball
    assert ball["source"]["kind"] == "llm:m"


def test_planner_registry_and_parser_names():
    assert load_planner(None) is None
    with pytest.raises(ValueError, match="unknown llm backend"):
        load_planner({"name": "nope"})
    assert resolve_parser_name("grammar") == "grammar"
    with pytest.raises(ValueError, match="unknown parser"):
        resolve_parser_name("bert")


def test_scene_name_is_index_safe_and_stable():
    a = scene_name("A red rubber ball falls onto a wooden table and bounces!")
    assert a == scene_name("A red rubber ball falls onto a wooden table and bounces!")
    assert a[0].isalpha() and "/" not in a and len(a) <= 48
    assert scene_name("3 balls fall").startswith("p_")


def test_no_object_is_a_clear_error():
    with pytest.raises(ValueError, match="found no object"):
        P.split("It is very quickly.")
