"""The ``plan`` node: a text prompt -> the cached, inspectable scene plan; and ``expand``,
the pipeline hook that turns a plan (plus the scene file's explicit fields, which win
field by field) into today's explicit scene parameters.

The node reads only ``prompt`` and ``backends.parse`` / ``backends.llm`` (name and
key-safe settings; an API key lives in the environment variable ``api_key_env`` names
and never enters a key or an artifact). Later nodes are keyed on the expanded
parameters' slices (``geometry``, ``materials``, ``initial`` ...), so a prompt edit that
changes only the motion recomputes ``plan`` and ``simulate`` but not ``lift``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from backends.parse import OBJECT_KEYS, SPLIT_KEYS, load_parser, load_planner
from cp4d_graph.contract import Artifact, node, param
from nodes.plan.estimate import estimate
from nodes.plan.layout import scene_document

VERSION = "2"  # 2: a spin on a target rests on it (motion.rest_on)


def check_split(split: Any, who: str) -> None:
    """A split answer has the keys of ``backends.parse.SPLIT_KEYS`` and >= 1 object."""
    if not isinstance(split, dict) or any(k not in split for k in SPLIT_KEYS):
        raise ValueError(f"{who}: split answer must be a mapping with {SPLIT_KEYS}, got {split!r}")
    objs = split["objects"]
    if not isinstance(objs, list) or not objs:
        raise ValueError(f"{who}: split answer names no object: {split!r}")
    for o in objs:
        missing = [k for k in OBJECT_KEYS if k not in o]
        if missing:
            raise ValueError(f"{who}: split object {o!r} lacks {missing}")


def plan_dataset(p: dict[str, Any]) -> xr.Dataset:
    """Per-object arrays for a notebook, the whole plan as JSON in ``attrs['plan']``."""
    names = list(p["objects"])
    objs = [p["objects"][n] for n in names]
    mat = [o["material"] for o in objs]

    def num(k: str) -> np.ndarray:
        return np.array([float(m.get(k, np.nan)) for m in mat])

    ds = xr.Dataset(
        {
            "category": ("object", np.array([o["category"] for o in objs], dtype=str)),
            "template": ("object", np.array([o["template"] for o in objs], dtype=str)),
            "noun": ("object", np.array([o["noun"] for o in objs], dtype=str)),
            "count": ("object", np.array([o["count"] for o in objs], dtype=np.int64)),
            "size_m": ("object", np.array([o["size_m"] for o in objs]), {"units": "m"}),
            "dims_m": (("object", "xyz"), np.array([o["dims_m"] for o in objs]), {"units": "m"}),
            "color": (("object", "rgb"), np.array([o["color"] for o in objs])),
            "E": ("object", num("E"), {"units": "Pa"}),
            "nu": ("object", num("nu")),
            "density": ("object", num("density"), {"units": "kg/m^3"}),
            "position": (
                ("object", "xyz"),
                np.array([o["position"] for o in objs]),
                {"units": "m"},
            ),
            "velocity": (
                ("object", "xyz"),
                np.array([o["motion"]["velocity"] for o in objs]),
                {"units": "m/s"},
            ),  # fmt: skip
            "angular_velocity": (
                ("object", "xyz"),
                np.array([o["motion"]["angular_velocity"] for o in objs]),
                {"units": "rad/s"},
            ),  # fmt: skip
        },
        coords={"object": names, "xyz": ["x", "y", "z"], "rgb": ["r", "g", "b"]},
    )
    ds.attrs["plan"] = json.dumps(p, sort_keys=True)
    ds.attrs["T_b"] = p["T_b"]
    ds.attrs["T_f"] = p["T_f"]
    ds.attrs["warnings"] = json.dumps(p["warnings"])
    return ds


@node(
    "plan",
    version=VERSION,
    params={
        "prompt": "prompt",
        "parse": "backends.parse",
        "llm": param("backends.llm", default=None),
    },
)
def plan(ctx, *, prompt: str, parse: dict, llm: dict | None) -> Artifact:
    """The scene plan of one prompt (module docstring)."""
    planner = load_planner(llm)
    backend: dict[str, Any] = {}
    if planner is not None:
        ident = planner.identity()
        backend["llm"] = ident
        parser = load_parser(parse["name"])
        backend["parse"] = parser.identity()
        split = from_llm_split(planner.split(prompt), parser.split(prompt))
        check_split(split, f"llm:{ident.get('model', '?')}")
    else:
        parser = load_parser(parse["name"])
        backend["parse"] = parser.identity()
        split = parser.split(prompt)
        check_split(split, f"parser {parser.name}")
    p = estimate(prompt, split, planner)
    p["backend"] = backend
    p["split"] = split
    return Artifact(plan_dataset(p), meta={"backend": backend, "warnings": p["warnings"]})


def from_llm_split(answer: dict[str, Any], parsed: dict[str, Any]) -> dict[str, Any]:
    """The LLM's split (T_b, T_f, objects with phrase, noun, count, colour and material
    words, relation; backends/llm.py) in the parser's shape. The LLM decides the split and
    the objects; the descriptors the LLM is not asked for (background words, the motion
    verbs, size words) come from the offline parser's reading of the same prompt."""
    objs = []
    for i, o in enumerate(answer["objects"]):
        match = next((p for p in parsed["objects"] if p["noun"] == o["noun"]), None)
        objs.append({
            "phrase": o["phrase"], "noun": o["noun"], "count": int(o.get("count") or 1),
            "colour_words": list(o.get("colour_words") or []),
            "material_words": list(o.get("material_words") or []),
            "size_words": list(match["size_words"]) if match else [],
            "size_m": match["size_m"] if match else None,
            "role": "mover" if i == 0 else "target",
        })  # fmt: skip
    rel = (answer["objects"][0].get("relation") or {}) if answer["objects"] else {}
    nouns = [o["noun"] for o in objs]
    target = rel.get("target")
    relation = {
        "type": rel.get("type"),
        "source": 0,
        "target": nouns.index(target) if target in nouns else None,
    }
    return {"T_b": answer["T_b"], "T_f": answer["T_f"], "background": parsed["background"],
            "objects": objs, "motion": parsed["motion"], "relation": relation}  # fmt: skip


def read_plan(ds: xr.Dataset) -> dict[str, Any]:
    return json.loads(ds.attrs["plan"])


# --------------------------------------------------------------------------- expand
def _merge(base: Any, over: Any) -> Any:
    if isinstance(base, dict) and isinstance(over, dict):
        out = dict(base)
        for k, v in over.items():
            out[k] = _merge(out[k], v) if k in out else v
        return out
    return over


def merge_explicit(doc: dict, explicit: dict, p: dict) -> tuple[dict, dict[int, int], list[str]]:
    """The plan's scene document with the file's explicit fields on top, field by field.

    Objects are matched by name. An explicit object that names no plan object is added
    as is (it must then be complete). Returns (merged, {file index: merged index}, the
    dotted paths overridden). A changed material kind keeps the plan's E, nu, density and
    takes the other parameters of that kind from the kind's reference row.
    """
    from nodes.plan.layout import scene_material

    out = {k: v for k, v in doc.items() if k != "objects"}
    overridden: list[str] = []
    for k, v in explicit.items():
        if k == "objects":
            continue
        out[k] = _merge(out.get(k), v) if k in out else v
        overridden.append(k)
    objects = [dict(o) for o in doc["objects"]]
    by_name = {o["name"]: i for i, o in enumerate(objects)}
    index: dict[int, int] = {}
    for i, eo in enumerate(explicit.get("objects") or []):
        if not isinstance(eo, dict):
            continue
        j = by_name.get(eo.get("name"))
        if j is None:
            objects.append(dict(eo))
            index[i] = len(objects) - 1
            overridden.append(f"objects.{eo.get('name')}")
            continue
        index[i] = j
        o = objects[j]
        for k, v in eo.items():
            if k == "material" and isinstance(v, dict):
                name = o["name"]
                pm = dict(p["objects"][name]["material"]) if name in p["objects"] else {}
                pm.update({mk: mv for mk, mv in v.items()})
                if v.get("kind") not in (None, p["objects"].get(name, {}).get("category")):
                    pm = {mk: mv for mk, mv in pm.items() if mk in ("E", "nu", "density", "kind")}
                    pm.update(v)
                if pm.get("kind") == "static":
                    o[k] = {
                        mk: mv for mk, mv in pm.items() if mk in ("kind", "friction", "restitution")
                    }
                else:
                    o[k] = {**scene_material(pm), **v}
                overridden += [f"objects.{o['name']}.material.{mk}" for mk in v]
            elif k != "name":
                if k == "shape":
                    o.pop("shape", None)
                o[k] = v
                overridden.append(f"objects.{o['name']}.{k}")
        if o.get("material", {}).get("kind") == "fluid" and "emitter" in o["material"]:
            o.pop("shape", None) if "shape" not in eo else None
    out["objects"] = objects
    return out, index, overridden


def expand(scene, arts: dict[str, xr.Dataset]):
    """The pipeline hook: plan + explicit fields -> the scene's full engine params."""
    from cp4d_graph.pipeline import Scene
    from cp4d_graph.scene.load import scene_from_marked
    from cp4d_graph.scene.marks import Marked
    from cp4d_graph.scene.params import scene_params

    p = read_plan(arts["plan"])
    explicit = dict(scene.params["scene"])
    preset = explicit.get("preset", "draft")
    doc = scene_document(p, preset if isinstance(preset, str) else "draft")
    merged, index, overridden = merge_explicit(doc, explicit, p)
    merged["name"] = scene.name
    lines, key_lines = {}, {}
    for path, line in scene.params["scene_lines"]:
        path = tuple(path)
        if len(path) >= 2 and path[0] == "objects" and isinstance(path[1], int):
            if path[1] not in index:
                continue
            path = ("objects", index[path[1]], *path[2:])
        lines[path] = line
        key_lines[path] = line
    marked = Marked(merged, scene.params["scene_file"], lines, key_lines)
    validated = scene_from_marked(marked, Path(scene.root))
    params = scene_params(validated)
    for path in overridden:
        parts = path.split(".")
        if len(parts) == 4 and parts[2] == "material" and parts[1] in p["objects"]:
            m = p["objects"][parts[1]]["material"]
            m[parts[3]] = params["materials"][parts[1]].get(parts[3], m.get(parts[3]))
            m.setdefault("source", {})[parts[3]] = "scene file"
            if parts[3] == "kind":
                p["objects"][parts[1]]["category"] = m["kind"]
    p["overrides"] = overridden
    p.pop("split", None)
    params["plan"] = p
    params.update(stage1_params(p, params, scene.params.get("backends") or {}))
    return Scene(scene.name, params, scene.root, scene.source)


def stage1_params(p: dict, params: dict, backends: dict) -> dict[str, Any]:
    """The parameters Stage I and ``place`` read, and the start offsets ``simulate`` adds:

    - ``backends``: the prompt scene's backend settings (t2i, edit, segment, depth ...);
    - ``stage1.objects``: the motion-free view of the plan's objects (``stage1_objects``),
      ``stage1.T_f``: the edit's text, the objects' phrases ("a red rubber ball"): what
      F_edit adds to I_b, without the motion words of the plan's T_f;
    - ``placement.objects``, ``placement.rest_on``: the objects ``place`` places and what
      each stands on in I_bf ("ground" or an object): Stage I draws them at rest;
    - ``placement.start_offset``: where each object's motion starts relative to that pose
      (the plan's start height above its rest height, e.g. a drop height; x and z are
      I_bf's), read by refine, simulate and metrics, not by place.

    A plan with nothing Stage I draws (an emitter alone: "juice pours onto the floor", its
    fluid is not there at t = 0) has no Stage I view: there is no object to edit into I_b,
    segment or place, so the scene runs as a scene file does (the plan's poses, the
    ground's look for the background) instead of failing in the image editor."""
    from nodes.plan.layout import drawn, image_support, rest_heights, stage1_objects

    rest = rest_heights(p)
    names = drawn(p)
    if not names:
        return {"backends": dict(backends)}
    offsets = {}
    for n in names:
        dy = float(params["initial"][n]["position"][1]) - rest[n]
        offsets[n] = [0.0, round(max(dy, 0.0), 6), 0.0]
    return {
        "backends": dict(backends),
        "stage1": {
            "objects": stage1_objects(p),
            "T_f": " and ".join(p["objects"][n]["phrase"] for n in names),
        },  # fmt: skip
        "placement": {
            "objects": names,
            "rest_on": {n: image_support(n, p["objects"]) or "ground" for n in names},
            "start_offset": offsets,
        },
    }
