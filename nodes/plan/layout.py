"""Motion verbs -> initial conditions and placement; the plan -> a scene document.

The ground is the plane y = 0 (the background's surface). Targets of a relation rest on
it at x = 0; movers start where their motion needs them: above the target (falls onto),
to its left (thrown at, pushed against), at the top of a ramp (rolls down).
"""

from __future__ import annotations

import math
from typing import Any

from nodes.plan.estimate import DROP_HEIGHT, G

THROW_TIME = 0.45  # s of flight for a throw aimed at a target
RAMP_DEG = 20.0
# Clip length after the motion's main event (s), so a bounce or a splash is seen.
SETTLE = 0.4
DURATION_RANGE = (0.4, 2.0)


def _half_height(o: dict[str, Any]) -> float:
    return 0.5 * o["dims_m"][1]


def _shape(o: dict[str, Any]) -> dict[str, Any] | None:
    """The scene-file shape of a template with the object's extents (y up)."""
    dx, dy, dz = o["dims_m"]
    t = o["template"]
    if t == "emitter":
        return None
    if t == "sphere" and abs(dx - dy) < 1e-9 and abs(dy - dz) < 1e-9:
        return {"sphere": {"radius": round(0.5 * dx, 6)}}
    if t in ("sphere", "duck", "torus", "cone"):
        # No template mesh yet: an ellipsoid-like body is its bounding box's sphere for
        # spheres, a box otherwise (the template name stays in the plan for Stage I).
        if t == "sphere":
            return {"sphere": {"radius": round(0.5 * max(dx, dy, dz), 6)}}
        return {"box": {"extents": [dx, dy, dz]}}
    if t in ("cylinder", "capsule", "bottle", "bowl"):
        r = round(0.25 * (dx + dz), 6)
        if t == "capsule":
            return {"capsule": {"radius": r, "height": round(max(dy - 2 * r, 1e-3), 6)}}
        return {"cylinder": {"radius": r, "height": round(dy, 6)}}
    return {"box": {"extents": [dx, dy, dz]}}


def layout(plan: dict[str, Any]) -> None:
    """Fill every object's ``motion`` and ``relation``, the props and the clip length."""
    motion = plan["motion"]
    verb = motion.get("verb") or "rest"
    rel = plan["relation"]
    objs = plan["objects"]
    groups: dict[int, list[str]] = {}
    for name, o in objs.items():
        groups.setdefault(o["group"], []).append(name)
    target_group = rel.get("target")
    targets = groups.get(target_group, []) if target_group is not None else []
    props: dict[str, Any] = {}
    # Targets rest on the ground, side by side at x ~ 0.
    x = 0.0
    for name in targets:
        o = objs[name]
        o["position"] = [x, _half_height(o), 0.0]
        o["motion"] = {"verb": "rest", "height_m": 0.0, "velocity": [0.0, 0.0, 0.0],
                       "angular_velocity": [0.0, 0.0, 0.0], "rest_on": "ground"}  # fmt: skip
        o["relation"] = {"type": None, "target": None}
        x += 1.3 * max(o["dims_m"][0], o["dims_m"][2])
    tgt = objs[targets[0]] if targets else None
    t_event = 0.5
    movers = [n for n in objs if n not in targets]
    spacing_x = 0.0
    for k, name in enumerate(movers):
        o = objs[name]
        kind = o["category"]
        hh = _half_height(o)
        w = max(o["dims_m"][0], o["dims_m"][2])
        h = motion.get("height_m")
        h = DROP_HEIGHT[kind] if h is None else float(h)
        speed = motion.get("speed_mps")
        pos = [spacing_x, hh, 0.0]
        vel = [0.0, 0.0, 0.0]
        spin = [0.0, 0.0, 0.0]
        rest_on: str | None = None
        top = 0.0
        if tgt is not None and rel.get("type") in ("onto", "into"):
            top = tgt["position"][1] + _half_height(tgt)
            pos[0] = tgt["position"][0] + spacing_x
        if verb in ("fall", "bounce", "splash", "wobble"):
            pos[1] = top + h + hh
            t_event = math.sqrt(2 * max(h, 1e-3) / G)
        elif verb == "squash":
            h = 0.1 if motion.get("height_m") is None else h
            pos[1] = top + h + hh
            vel = [0.0, -(speed or 3.0), 0.0]
            t_event = h / (speed or 3.0)
        elif verb == "throw":
            start = [-0.8 + spacing_x, max(0.4, top) + hh, 0.0]
            if tgt is not None:
                aim = [tgt["position"][0], tgt["position"][1] + 0.5 * _half_height(tgt), 0.0]
                T = THROW_TIME
                vel = [(aim[0] - start[0]) / T, (aim[1] - start[1] + 0.5 * G * T * T) / T, 0.0]
            else:
                v = speed or 2.5
                vel = [v, 0.8 * v, 0.0]
            pos = start
            t_event = THROW_TIME
        elif verb in ("push", "slide"):
            v = speed or (1.0 if verb == "push" else 1.5)
            if tgt is not None:
                pos = [tgt["position"][0] - 0.6 - w + spacing_x, hh, 0.0]
            vel = [v, 0.0, 0.0]
            rest_on = "ground"
            t_event = 0.6
        elif verb == "roll":
            v = speed or 1.5
            r = 0.5 * w
            if motion.get("incline"):
                ang = math.radians(RAMP_DEG)
                half = 0.5
                ramp_y = 0.02 / math.cos(ang) + half * math.sin(ang)
                props["ramp"] = {
                    "shape": {"box": {"extents": [2 * half, 0.04, max(0.4, 3 * w)]}},
                    "position": [0.0, round(ramp_y, 6), 0.0],
                    "orientation": [math.cos(ang / 2), 0.0, 0.0, math.sin(ang / 2)],
                    "material": {"kind": "static", "friction": 0.5},
                    "color": [0.55, 0.42, 0.3],
                }
                xs = 0.35
                surf = ramp_y + xs * math.tan(ang) + 0.02 / math.cos(ang)
                pos = [xs, surf + hh / math.cos(ang) + 0.02, 0.0]
                vel = [0.0, 0.0, 0.0]
                rest_on = "ramp"
                t_event = 1.0
            else:
                vel = [v, 0.0, 0.0]
                spin = [0.0, 0.0, -v / max(r, 1e-3)]
                rest_on = "ground"
                t_event = 0.8
        elif verb == "spin":
            spin = [0.0, 8.0, 0.0]
            pos[1] = top + hh
            rest_on = "ground" if not top else targets[0]
        elif verb == "pour":
            pos = [pos[0], top + 0.5, 0.0]
            t_event = 0.8
        else:  # rest, collapse, melt: start at rest on the ground (or on the target)
            pos[1] = top + hh + (0.002 if top else 0.0)
            rest_on = "ground" if not top else targets[0]
            t_event = 0.8
        o["position"] = [round(float(x), 6) for x in pos]
        o["motion"] = {"verb": verb, "height_m": round(h, 6) if verb in ("fall", "bounce",
                       "splash", "wobble", "squash") else None,
                       "velocity": [round(float(x), 6) for x in vel],
                       "angular_velocity": [round(float(x), 6) for x in spin],
                       "rest_on": rest_on}  # fmt: skip
        o["relation"] = {"type": rel.get("type") if targets else None,
                         "target": targets[0] if targets else None}  # fmt: skip
        spacing_x += 1.5 * w
        if k == 0 and o["template"] == "emitter" and verb != "pour":
            o["motion"]["verb"] = "pour"
    duration = min(max(t_event + SETTLE, DURATION_RANGE[0]), DURATION_RANGE[1])
    plan["duration"] = round(duration, 3)
    plan["props"] = props
    for o in objs.values():
        if o["category"] == "fluid" and (
            o["motion"]["verb"] == "pour" or o["template"] == "emitter"
        ):
            o["template"] = "emitter"
            o["material"]["emitter"] = {"rate": 4.0e-4, "velocity": [0.0, -1.0, 0.0],
                                        "radius": 0.03, "start": 0.0,
                                        "stop": round(0.6 * duration, 3)}  # fmt: skip
            o["material"]["source"]["emitter"] = "motion 'pour': 0.4 l/s nozzle of 3 cm"


# --------------------------------------------------------------------------- Stage I view
def image_support(name: str, objects: dict[str, Any]) -> str | None:
    """The plan object ``name`` stands on in the composite I_bf (None: the ground): the
    procedural generator's rule (``backends.edit.support_of``: where its motion starts),
    for a support that is one of the plan's objects."""
    from backends.edit import support_of

    sup = support_of(name, objects)
    return sup if sup in objects else None


def rest_heights(plan: dict[str, Any]) -> dict[str, float]:
    """Each object's centre height when it stands on its image support (ground y = 0)."""
    objs = plan["objects"]
    out: dict[str, float] = {}

    def height(n: str, depth: int = 0) -> float:
        if n not in out:
            sup = image_support(n, objs) if depth < len(objs) else None
            top = 0.0 if sup is None else height(sup, depth + 1) + _half_height(objs[sup])
            out[n] = top + _half_height(objs[n])
        return out[n]

    for n in objs:
        height(n)
    return out


def drawn(plan: dict[str, Any]) -> list[str]:
    """The plan objects Stage I draws, segments and lifts (an emitter's fluid is not there
    at t = 0)."""
    return [n for n, o in plan["objects"].items() if o["template"] != "emitter"]


def stage1_objects(plan: dict[str, Any]) -> dict[str, Any]:
    """The motion-free view of the plan's objects that the Stage I nodes read: what they look
    like and what they stand on, never how they move (a motion edit leaves the images,
    the masks, the lifts and ``place`` cached)."""
    objs = plan["objects"]
    keep = ("phrase", "noun", "colour_words", "color", "count", "template", "size_m", "dims_m")
    out = {}
    for n in drawn(plan):
        sup = image_support(n, objs)
        out[n] = {k: objs[n][k] for k in keep if k in objs[n]}
        out[n]["relation"] = {"type": "onto" if sup else None, "target": sup}
    return out


def reference_camera(plan: dict[str, Any]) -> dict[str, Any]:
    """A reference camera from +z framing the objects as Stage I draws them (at rest, the
    ones on the ground side by side about the origin, as backends/edit.py lays them out)
    and up to each one's category drop height above that (the framing rule of a scene
    file's automatic camera).  It never reads the motion: Stage I renders I_b and I_bf
    from this camera, so a motion edit must leave it alone."""
    objs = plan["objects"]
    rest = rest_heights(plan)
    base = [n for n in objs if image_support(n, objs) is None]
    widths = [max(objs[n]["dims_m"][0], objs[n]["dims_m"][2]) for n in base] or [0.2]
    half_x = 0.5 * (sum(widths) + 0.3 * max(widths) * (len(widths) - 1))
    half_z = 0.5 * max(o["dims_m"][2] for o in objs.values())
    top = max(rest[n] + 0.5 * o["dims_m"][1] + DROP_HEIGHT.get(o["category"], 0.5)
              for n, o in objs.items())  # fmt: skip
    lo_v, hi_v = [-half_x, 0.0, -half_z], [half_x, top, half_z]
    c = [0.5 * (a + b) for a, b in zip(lo_v, hi_v)]
    r = max(0.5 * math.dist(lo_v, hi_v), 0.25)
    dist = r / math.tan(math.radians(25.0)) * 1.2
    pos = [c[0], c[1] + 0.35 * dist, c[2] + dist]
    return {"position": [round(x, 6) for x in pos], "look_at": [round(x, 6) for x in c]}


# --------------------------------------------------------------------------- scene doc
def scene_material(mat: dict[str, Any]) -> dict[str, Any]:
    """The plan's material as a scene file's ``material`` mapping (the kind's keys only)."""
    from cp4d_graph.scene.load import _MAT_KEYS
    from nodes.plan.estimate import KIND_ROW, plan_material, table

    kind = mat["kind"]
    full = dict(mat)
    if kind == "fluid":
        full.setdefault("rest_density", full.get("density", 1000.0))
    if kind == "elastic" and full.get("model") not in ("fixed_corotated", "neo_hookean", "stvk"):
        full["model"] = "fixed_corotated"
    # Kind parameters missing (an override changed the kind): the kind's reference row.
    ref = plan_material(table()[KIND_ROW[kind]], "kind default")
    for k in _MAT_KEYS[kind]:
        if k not in full and k in ref and k not in ("model",):
            full[k] = ref[k]
    out = {k: full[k] for k in _MAT_KEYS[kind] if k in full and k != "model" or k == "kind"}
    if kind == "elastic":
        out["model"] = full["model"]
    if kind == "rigid":
        out.pop("linear_damping", None)
    return out


def scene_document(plan: dict[str, Any], preset: str = "draft") -> dict[str, Any]:
    """The plan as a scene file's mapping (validated by ``cp4d_graph.scene.load``)."""
    from nodes.plan.estimate import table

    bg = plan["background"]
    surf = table()[bg["material"]]
    objects = []
    for name, o in plan["objects"].items():
        d: dict[str, Any] = {
            "name": name,
            "position": o["position"],
            "velocity": o["motion"]["velocity"],
            "angular_velocity": o["motion"]["angular_velocity"],
            "color": o["color"],
            "material": scene_material(o["material"]),
        }
        if o["category"] == "rigid" and plan["forces"].get("damping"):
            d["material"]["linear_damping"] = plan["forces"]["damping"]
        shape = _shape(o)
        if shape is not None:
            d["shape"] = shape
        if o["category"] == "fluid" and "emitter" in o["material"]:
            d["material"]["emitter"] = dict(o["material"]["emitter"])
            d.pop("shape", None)
        objects.append(d)
    for name, p in plan.get("props", {}).items():
        objects.append({"name": name, **p})
    sky = None
    if bg["surroundings"] == "room":
        sky = {"zenith": [0.78, 0.76, 0.72], "horizon": [0.9, 0.88, 0.84]}
    elif bg["lighting"]["name"] in ("sunset", "dusk"):
        sky = {"zenith": [0.35, 0.4, 0.65], "horizon": [0.95, 0.65, 0.45]}
    elif bg["lighting"]["name"] == "night":
        sky = {"zenith": [0.03, 0.04, 0.1], "horizon": [0.15, 0.17, 0.3]}
    doc = {
        "description": plan["prompt"],
        "duration": plan["duration"],
        "fps": 30,
        "gravity": plan["forces"]["gravity"],
        "preset": preset,
        "ground": {
            "height": 0.0,
            "friction": float(surf.get("friction", 0.5)),
            "restitution": float(surf.get("restitution", 0.0)),
            "texture": bg["texture"],
            "color": bg["color"],
        },
        "objects": objects,
        "cameras": {
            "reference": reference_camera(plan),
            "orbit": {"frames": 24, "elevation_deg": 15, "kind": "orbit-left"},
        },
    }
    if sky is not None:
        doc["background"] = {"sky": sky}
    return doc
