"""LLM planner backend: prompt split, materials and external forces from a local chat server.

The paper (Appendix "Automated initialization estimation of materials and external
forces") asks GPT-4o, through two prompt templates, for each foreground object's material
(with the choice of elastic or plastic constitutive model) and for the external loading:
gravity, additional forces, initial velocities and damping. This module sends those two
templates, plus a third that splits the prompt T into T_b and T_f with its objects, to any
server speaking the OpenAI chat-completions API (llama.cpp ``llama-server``, vLLM,
Ollama), using the standard library only.

Every answer must be one JSON object that follows the template's JSON schema (``SCHEMAS``,
also sent in the prompt). The schema check is written here by hand (a small subset of JSON
Schema, no dependency) and followed by the checks a schema cannot say (per-kind required
parameters, the constitutive model fitting the kind, relation targets naming another
object, one entry per object asked for). An invalid answer is sent back once with the
error appended to the conversation; a second invalid answer raises ``LLMAnswerError``
with the raw text. Transport trouble raises ``LLMConnectionError`` naming the URL and the
fix.

The API key is read from the environment variable named by ``api_key_env`` at call
time, sent as ``Authorization: Bearer``, and kept out of the planner's fields, its
``repr``, ``identity()`` (the cache key), every error message and every returned value:
text that comes back from the server is scrubbed of it before it is parsed or shown.

>>> planner = get_planner({"name": "openai", "base_url": "http://127.0.0.1:8080/v1",
...                        "model": "qwen2.5-7b-instruct"})
>>> prompt = "On a wooden table, a red rubber ball falls and bounces."
>>> plan = planner.split(prompt)       # {"T_b", "T_f", "objects": [...]}
>>> mats = planner.materials(prompt, plan["objects"])   # [{"kind", "model", "E", ...}]
>>> q = planner.forces(prompt, plan["objects"])         # {"gravity", "objects": {...}}
"""

from __future__ import annotations

import hashlib
import http.client
import json
import math
import os
import re
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

# --- vocabulary shared with the plan (see BRIEF "The scene plan") ---------------------

KINDS = ("rigid", "elastic", "plastic", "granular", "snow", "fluid")
# Constitutive model per kind, named as the solvers implement them: the elastic models of
# solvers/mpm/constitutive.py, von Mises / Drucker-Prager / Stomakhin snow return mappings
# (on the Hencky-strain elastic part), the rigid-body solver and the PBD fluid.
MODELS: dict[str, tuple[str, ...]] = {
    "rigid": ("rigid",),
    "elastic": ("fixed_corotated", "neo_hookean", "stvk"),
    "plastic": ("von_mises",),
    "granular": ("drucker_prager",),
    "snow": ("snow",),
    "fluid": ("pbd",),
}
RELATIONS = ("onto", "into", "against", "beside")

# Parameters each kind must have (non-null) in a material answer, beyond name, noun,
# kind, model and density; and the kind's own optional parameters (None when absent).
_SOLID = ("E", "nu", "friction", "restitution")
REQUIRED_BY_KIND: dict[str, tuple[str, ...]] = {
    "rigid": _SOLID,
    "elastic": _SOLID,
    "plastic": _SOLID + ("yield_stress",),
    "granular": _SOLID + ("friction_angle",),
    "snow": _SOLID + ("theta_c", "theta_s", "hardening"),
    "fluid": ("viscosity",),
}
OPTIONAL_BY_KIND: dict[str, tuple[str, ...]] = {
    "rigid": (),
    "elastic": (),
    "plastic": ("hardening",),
    "granular": ("cohesion",),
    "snow": (),
    "fluid": ("E", "nu", "friction", "restitution"),
}
_COMMON = ("E", "nu", "density", "friction", "restitution")


# --- errors ----------------------------------------------------------------------------


class LLMError(Exception):
    """Base class of the LLM backend's errors."""


class LLMSettingsError(LLMError, ValueError):
    """The backend settings (``backends.llm`` of a scene file) are invalid."""


class SchemaError(LLMError, ValueError):
    """An answer does not follow its template's schema; the message names the field path."""


class LLMAnswerError(LLMError, ValueError):
    """The server answered, but not with a valid answer, even after the retry.

    ``template`` is the template's name, ``error`` the last validation error, ``raw`` the
    last raw answer (scrubbed of the key), ``attempts`` how many answers were tried.
    """

    def __init__(self, message: str, *, template: str, error: str, raw: str, attempts: int):
        super().__init__(message)
        self.template = template
        self.error = error
        self.raw = raw
        self.attempts = attempts

    def __reduce__(self):  # keyword-only fields: pickle (Dask workers) must pass them back
        fields = {k: getattr(self, k) for k in ("template", "error", "raw", "attempts")}
        return (_rebuild_answer_error, (str(self), fields))


def _rebuild_answer_error(message: str, fields: dict) -> LLMAnswerError:
    return LLMAnswerError(message, **fields)


class LLMConnectionError(LLMError, ConnectionError):
    """The server could not be reached, timed out, failed (HTTP error) or does not speak
    the OpenAI chat-completions protocol. The message names the URL and the fix."""


# --- JSON schemas of the answers (a subset of JSON Schema, validated by hand) ----------


def _num(lo: float | None = None, hi: float | None = None, *, null: bool = False, **kw) -> dict:
    s: dict[str, Any] = {"type": ["number", "null"] if null else "number"}
    if lo is not None:
        s["minimum"] = lo
    if hi is not None:
        s["maximum"] = hi
    s.update(kw)
    return s


def _vec3(bound: float, desc: str, *, null: bool = False) -> dict:
    item = {"type": "number", "minimum": -bound, "maximum": bound}
    return {
        "type": ["array", "null"] if null else "array",
        "items": item,
        "minItems": 3,
        "maxItems": 3,
        "description": desc,
    }


_STR = {"type": "string", "minLength": 1}
_WORDS = {"type": "array", "items": {"type": "string"}, "maxItems": 16}

SPLIT_SCHEMA: dict = {
    "type": "object",
    "required": ["T_b", "T_f", "objects"],
    "properties": {
        "T_b": {**_STR, "description": "the background only: place, surface, surroundings, light"},
        "T_f": {**_STR, "description": "the foreground objects only, with their motion"},
        "objects": {
            "type": "array",
            "minItems": 1,
            "maxItems": 16,
            "items": {
                "type": "object",
                "required": ["phrase", "noun", "count", "colour_words", "relation"],
                "properties": {
                    "phrase": {**_STR, "description": "the noun phrase as written"},
                    "noun": {**_STR, "description": "head noun, singular, lower case"},
                    "count": {"type": "integer", "minimum": 1, "maximum": 1000},
                    "colour_words": {**_WORDS, "description": "colour words, lower case"},
                    "material_words": {**_WORDS, "description": "material words, lower case"},
                    "motion": {"type": ["string", "null"], "description": "its verb phrase"},
                    "relation": {
                        "type": ["object", "null"],
                        "required": ["type", "target"],
                        "properties": {
                            "type": {"type": ["string", "null"], "enum": [*RELATIONS, None]},
                            "target": {
                                "type": ["string", "null"],
                                "description": "noun of another foreground object, or null",
                            },
                        },
                    },
                },
            },
        },
    },
}

MATERIAL_SCHEMA: dict = {
    "type": "object",
    "required": ["name", "noun", "kind", "model", "density"],
    "properties": {
        "name": {**_STR, "description": "the object's name exactly as given"},
        "noun": _STR,
        "kind": {"type": "string", "enum": list(KINDS)},
        "model": {"type": "string", "enum": [m for ms in MODELS.values() for m in ms]},
        # Bounds are physical possibility, not plausibility (the plan clamps to a kind's
        # range with a warning): diamond's E is ~1.2e12 Pa, osmium's density 22590 kg/m^3.
        "E": _num(hi=1e13, null=True, exclusiveMinimum=0, description="Young's modulus [Pa]"),
        "nu": _num(0, null=True, exclusiveMaximum=0.5, description="Poisson's ratio"),
        "density": _num(hi=25000, exclusiveMinimum=0, description="[kg/m^3]"),
        "friction": _num(0, 5, null=True, description="Coulomb friction coefficient"),
        "restitution": _num(0, 1, null=True, description="coefficient of restitution"),
        "yield_stress": _num(hi=1e10, null=True, exclusiveMinimum=0, description="[Pa]"),
        "hardening": _num(0, 1e10, null=True, description="plastic: [Pa]; snow: xi [-]"),
        "friction_angle": _num(
            null=True, exclusiveMinimum=0, exclusiveMaximum=90, description="[deg]"
        ),
        "cohesion": _num(0, 1e9, null=True, description="[Pa]"),
        "theta_c": _num(null=True, exclusiveMinimum=0, exclusiveMaximum=1),
        "theta_s": _num(null=True, exclusiveMinimum=0, exclusiveMaximum=1),
        "viscosity": _num(0, 1e9, null=True, description="dynamic viscosity [Pa s]"),
        "reason": {"type": ["string", "null"], "description": "one short sentence"},
    },
}
MATERIALS_SCHEMA: dict = {
    "type": "object",
    "required": ["materials"],
    "properties": {"materials": {"type": "array", "minItems": 1, "items": MATERIAL_SCHEMA}},
}

FORCES_SCHEMA: dict = {
    "type": "object",
    "required": ["gravity", "objects"],
    "properties": {
        "gravity": _vec3(100.0, "gravitational acceleration [m/s^2], y up"),
        "objects": {
            "type": "array",
            "minItems": 1,
            "items": {
                "type": "object",
                "required": ["name", "height_m", "velocity", "angular_velocity", "damping"],
                "properties": {
                    "name": {**_STR, "description": "the object's name exactly as given"},
                    "height_m": _num(0, 1000, description="start height above its support [m]"),
                    "velocity": _vec3(1000.0, "initial velocity [m/s]"),
                    "angular_velocity": _vec3(1000.0, "initial spin [rad/s]"),
                    "force": _vec3(1e6, "additional constant force [N]", null=True),
                    "damping": _num(0, 100, description="linear damping rate [1/s]"),
                },
            },
        },
    },
}

SCHEMAS = {"split": SPLIT_SCHEMA, "materials": MATERIALS_SCHEMA, "forces": FORCES_SCHEMA}

_TYPES: dict[str, Callable[[Any], bool]] = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    # bool is an int in Python but not a number in JSON: `true` is no Young's modulus.
    "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool),
    "integer": lambda v: (
        (isinstance(v, int) and not isinstance(v, bool))
        or (isinstance(v, float) and math.isfinite(v) and v == int(v))
    ),
    "boolean": lambda v: isinstance(v, bool),
    "null": lambda v: v is None,
}


def check_schema(value: Any, schema: Mapping, path: str = "$") -> None:
    """Raise ``SchemaError`` naming the first field of ``value`` that breaks ``schema``.

    Supports the keywords the answer schemas use: type (one or a list), enum, required,
    properties, items, minItems, maxItems, minLength, minimum, maximum, exclusiveMinimum,
    exclusiveMaximum. Keys that the schema does not name are allowed (and ignored by the
    normalisers), so a model adding a "comment" field is not an error.
    """
    types = schema.get("type")
    if types is not None:
        names = [types] if isinstance(types, str) else list(types)
        if not any(_TYPES[t](value) for t in names):
            raise SchemaError(f"{path}: must be {' or '.join(names)} (got {_show(value)})")
    if "enum" in schema and value not in schema["enum"]:
        allowed = ", ".join("null" if e is None else str(e) for e in schema["enum"])
        raise SchemaError(f"{path}: must be one of {allowed} (got {_show(value)})")
    if isinstance(value, dict):
        for k in schema.get("required", ()):
            if k not in value:
                raise SchemaError(f"{path}: missing required field {k!r}")
        for k, sub in schema.get("properties", {}).items():
            if k in value:
                check_schema(value[k], sub, f"{path}.{k}")
    elif isinstance(value, list):
        if len(value) < schema.get("minItems", 0):
            raise SchemaError(
                f"{path}: needs at least {schema['minItems']} items (got {len(value)})"
            )
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            raise SchemaError(
                f"{path}: allows at most {schema['maxItems']} items (got {len(value)})"
            )
        if "items" in schema:
            for i, v in enumerate(value):
                check_schema(v, schema["items"], f"{path}[{i}]")
    elif isinstance(value, str):
        if len(value.strip()) < schema.get("minLength", 0):
            raise SchemaError(f"{path}: must not be empty")
    elif _TYPES["number"](value):
        if not math.isfinite(value):
            raise SchemaError(f"{path}: must be finite (got {value!r})")
        for key, ok, word in (
            ("minimum", lambda b: value >= b, ">="),
            ("maximum", lambda b: value <= b, "<="),
            ("exclusiveMinimum", lambda b: value > b, ">"),
            ("exclusiveMaximum", lambda b: value < b, "<"),
        ):
            if key in schema and not ok(schema[key]):
                why = f" ({schema['description']})" if "description" in schema else ""
                raise SchemaError(f"{path}: must be {word} {schema[key]:g}{why} (got {value!r})")


def _show(v: Any) -> str:
    s = json.dumps(v) if not isinstance(v, float) or math.isfinite(v) else repr(v)
    return s if len(s) <= 80 else s[:77] + "..."


# --- answer normalisers: schema check + what a schema cannot say ----------------------


def validate_split(data: Any) -> dict:
    """A split answer as ``{T_b, T_f, objects: [{phrase, noun, count, colour_words,
    material_words, motion, relation: {type, target}}]}``; raises ``SchemaError``.

    Nouns and words are lower-cased; a null relation becomes ``{type: None, target:
    None}``; a relation target must be another object's noun or phrase.
    """
    check_schema(data, SPLIT_SCHEMA)
    objs = []
    for o in data["objects"]:
        rel = o.get("relation") or {"type": None, "target": None}
        objs.append(
            {
                "phrase": o["phrase"].strip(),
                "noun": o["noun"].strip().lower(),
                "count": int(o["count"]),
                "colour_words": [w.strip().lower() for w in o["colour_words"]],
                "material_words": [w.strip().lower() for w in o.get("material_words") or []],
                "motion": (o.get("motion") or "").strip() or None,
                "relation": {
                    "type": rel["type"],
                    "target": (rel["target"] or "").strip().lower() or None,
                },
            }
        )
    for i, o in enumerate(objs):
        rel = o["relation"]
        if rel["target"] is None:
            continue
        if rel["type"] is None:
            raise SchemaError(
                f"$.objects[{i}].relation: a target needs a type ({', '.join(RELATIONS)})"
            )
        others = {w for j, p in enumerate(objs) if j != i for w in (p["noun"], p["phrase"].lower())}
        if rel["target"] not in others:
            raise SchemaError(
                f"$.objects[{i}].relation.target: {rel['target']!r} is not another foreground "
                f"object's noun ({', '.join(sorted(p['noun'] for p in objs))}); use null when "
                "the object moves onto the background"
            )
    return {"T_b": data["T_b"].strip(), "T_f": data["T_f"].strip(), "objects": objs}


_ALIASES = {
    "st_venant_kirchhoff": "stvk",
    "stvk_hencky": "stvk",
    "corotated": "fixed_corotated",
    "neohookean": "neo_hookean",
    "drucker_prager_sand": "drucker_prager",
}


def _token(v: Any) -> Any:
    """A kind or model name as a token: "Neo-Hookean" -> "neo_hookean", "St. Venant-
    Kirchhoff" -> "stvk" (the same answer in other spelling; the enum check then runs on
    the token)."""
    if not isinstance(v, str):
        return v
    t = re.sub(r"[^a-z0-9]+", "_", v.lower()).strip("_")
    return _ALIASES.get(t, t)


def _by_name(entries: list[dict], names: Sequence[str], where: str) -> list[tuple[int, dict]]:
    """(index in the answer, entry) reordered to ``names``; each name exactly once (case
    and surrounding spaces aside, unless two names differ only in case)."""
    fold = len({n.casefold() for n in names}) == len(names)
    norm = (lambda n: n.strip().casefold()) if fold else (lambda n: n.strip())
    got = [norm(e["name"]) for e in entries]
    if sorted(got) != sorted(norm(n) for n in names):
        raise SchemaError(
            f"$.{where}: names {[e['name'] for e in entries]} do not match the objects asked "
            f"for {list(names)}: give exactly one entry per object, with its name exactly as given"
        )
    index = {n: i for i, n in enumerate(got)}
    return [(index[norm(n)], entries[index[norm(n)]]) for n in names]


def validate_materials(data: Any, names: Sequence[str]) -> list[dict]:
    """A materials answer as one dict per name, in the order of ``names``:
    ``{name, noun, kind, model, E, nu, density, friction, restitution, <kind params>,
    reason}`` with floats (None where the kind does not need a value and none was given).
    Raises ``SchemaError``.
    """
    if isinstance(data, dict) and isinstance(data.get("materials"), list):
        tokens = ("kind", "model")
        data = {
            **data,
            "materials": [
                {**m, **{k: _token(m[k]) for k in tokens if k in m}} if isinstance(m, dict) else m
                for m in data["materials"]
            ],
        }
    check_schema(data, MATERIALS_SCHEMA)
    out = []
    for name, (j, m) in zip(names, _by_name(data["materials"], names, "materials")):
        kind = m["kind"]
        at = f"$.materials[{j}]"
        if m["model"] not in MODELS[kind]:
            raise SchemaError(
                f"{at}.model: {m['model']!r} is not a constitutive model of kind {kind!r} "
                f"(choose {' or '.join(MODELS[kind])})"
            )
        for k in REQUIRED_BY_KIND[kind]:
            if m.get(k) is None:
                raise SchemaError(f"{at}: kind {kind!r} needs a value for {k!r}")
        d: dict[str, Any] = {
            "name": name,
            "noun": m["noun"].strip().lower(),
            "kind": kind,
            "model": m["model"],
        }
        for k in _COMMON + REQUIRED_BY_KIND[kind] + OPTIONAL_BY_KIND[kind]:
            v = m.get(k)
            d[k] = None if v is None else float(v)
        d["reason"] = (m.get("reason") or "").strip() or None
        out.append(d)
    return out


def validate_forces(data: Any, names: Sequence[str]) -> dict:
    """A forces answer as ``{gravity: [x, y, z], objects: {name: {height_m, velocity,
    angular_velocity, force, damping}}}`` (floats, objects in the order of ``names``;
    a missing force is [0, 0, 0]). Raises ``SchemaError``."""
    check_schema(data, FORCES_SCHEMA)
    objs = {}
    for n, (_, o) in zip(names, _by_name(data["objects"], names, "objects")):
        objs[n] = {
            "height_m": float(o["height_m"]),
            "velocity": [float(x) for x in o["velocity"]],
            "angular_velocity": [float(x) for x in o["angular_velocity"]],
            "force": [float(x) for x in o.get("force") or (0.0, 0.0, 0.0)],
            "damping": float(o["damping"]),
        }
    return {"gravity": [float(x) for x in data["gravity"]], "objects": objs}


# --- prompt templates -------------------------------------------------------------------

TEMPLATE_VERSION = "1"

SYSTEM = (
    "You are a physics expert who sets up physically based simulations from text: the "
    "Material Point Method for deformable solids, granular media and snow, rigid-body "
    "dynamics for rigid objects and Position-Based Dynamics for liquids. You answer with "
    "exactly one JSON object that follows the JSON schema you are given, with no other text."
)

SPLIT_TEMPLATE = """\
Split the text prompt of a 4D scene generator into its static background and its moving \
foreground objects.

Prompt: {prompt}

Give:
- "T_b": a prompt for the background alone (the place, the surface, the surroundings and \
the lighting), without the moving objects. For "On a wooden table, a red rubber ball falls \
and bounces." T_b is "a wooden table".
- "T_f": a prompt for the foreground objects alone, with their appearance and motion, \
without the background ("a red rubber ball falls and bounces").
- "objects": one entry per foreground object that moves or deforms (never the table, \
floor, ground or container it lands on or in):
  - "phrase": its noun phrase as written ("a red rubber ball");
  - "noun": its head noun, singular, lower case ("ball");
  - "count": how many there are (an integer: "two ducks" gives 2, "a ball" and "some \
sand" give 1);
  - "colour_words": its colour words, lower case (["red"]), [] if none;
  - "material_words": the words naming its material, lower case (["rubber"]), [] if none;
  - "motion": the verb phrase of its motion ("falls and bounces"), or null;
  - "relation": how it moves with respect to another foreground object: {{"type": one of \
"onto", "into", "against", "beside", "target": the noun of that other object}}. When the \
other thing is the background, the target is null ("falls onto the table": {{"type": \
"onto", "target": null}}); with no relation both are null.

Reply with only a JSON object that follows this JSON schema:
{schema}
"""

# The paper's material template (its Fig. "Prompt template for automated material
# estimation"): the kind, the elastic or plastic constitutive model, E, nu, rho.
MATERIALS_TEMPLATE = """\
Estimate the material of each foreground object of a scene, to initialise its physics \
simulation.

Scene prompt: {prompt}
Objects: {objects}

For each object:
1. Decide its material kind, that is, how the simulator treats it:
   - "rigid": does not visibly deform (steel, wood, glass, stone, hard plastic); rigid-body \
solver;
   - "elastic": deforms and springs back (rubber, jelly, foam, soft toys); MPM;
   - "plastic": deforms permanently (clay, plasticine, dough, soft metal being crushed); MPM;
   - "granular": grains that flow and pile up (sand, sugar, rice, gravel); MPM;
   - "snow": compacts and breaks apart (snow, a snowball); MPM;
   - "fluid": a liquid (water, milk, oil, honey); Position-Based Dynamics.
2. Choose its constitutive model (the elastic model, or the plastic return mapping):
   - elastic: "fixed_corotated" (robust under large rotations, the usual choice), \
"neo_hookean" (rubber-like, large stretch), "stvk" (St. Venant-Kirchhoff on the Hencky \
strain, small strain);
   - plastic: "von_mises" (yield stress and linear hardening);
   - granular: "drucker_prager" (friction angle, optional cohesion);
   - snow: "snow" (Stomakhin et al. 2013: critical compression theta_c, critical stretch \
theta_s, hardening coefficient);
   - rigid: "rigid"; fluid: "pbd".
3. Estimate its parameters in SI units, as the real material has them:
   - "E": Young's modulus in Pa (jelly about 1e4 to 1e5, rubber 1e6 to 1e7, wood 1e10, \
steel 2e11);
   - "nu": Poisson's ratio, 0 <= nu < 0.5 (rubber 0.45 to 0.49, metals 0.3, foam 0.1 to 0.3);
   - "density": in kg/m^3 (foam 30, wood 600, water 1000, glass 2500, steel 7850);
   - "friction": Coulomb friction coefficient against an ordinary surface; "restitution": \
coefficient of restitution in [0, 1];
   - plastic: "yield_stress" in Pa and "hardening" in Pa; granular: "friction_angle" in \
degrees and "cohesion" in Pa; snow: "theta_c", "theta_s" and "hardening" (dimensionless, \
about 2.5e-2, 7.5e-3 and 10); fluid: "viscosity", the dynamic viscosity in Pa s (water \
1e-3, honey 2 to 10).
   Use null for a value that does not apply (the Young's modulus of a liquid).
   - "reason": one short sentence on why.

Give one entry per object, with its "name" exactly as given above, as {{"materials": [...]}}.
Reply with only a JSON object that follows this JSON schema:
{schema}
"""

# The paper's external-forces template (its Fig. "Prompt template for automated external
# forces estimation"): gravity, additional forces, initial velocities, damping.
FORCES_TEMPLATE = """\
Estimate the external forces and the initial conditions of each foreground object of a \
scene, to initialise its physics simulation.

Scene prompt: {prompt}
Objects: {objects}

The world frame is in metres and seconds, y up, x to the right and z towards the camera; \
the surface the objects start over is at y = 0.

Give:
- "gravity": the gravitational acceleration [gx, gy, gz] in m/s^2 ([0, -9.81, 0] on Earth \
unless the prompt says otherwise, e.g. on the Moon [0, -1.62, 0]);
- "objects": for each object, with its "name" exactly as given above:
  - "height_m": the height of its lowest point above the surface below it at the start, \
in m (0 when it starts resting on it; "falls from a height of 2 m" gives 2);
  - "velocity": its initial velocity [vx, vy, vz] in m/s (a thrown or tossed object moves, \
a dropped or resting one starts at [0, 0, 0]);
  - "angular_velocity": its initial spin [wx, wy, wz] in rad/s (a rolling object spins \
about its rolling axis);
  - "force": an additional constant external force [fx, fy, fz] in N besides gravity \
(a push, wind), [0, 0, 0] when there is none;
  - "damping": its linear velocity damping rate c in 1/s (dv/dt = -c v): 0 to 0.1 in air, \
larger in water or honey.

Reply with only a JSON object that follows this JSON schema:
{schema}
"""

TEMPLATES = {"split": SPLIT_TEMPLATE, "materials": MATERIALS_TEMPLATE, "forces": FORCES_TEMPLATE}

RETRY_MESSAGE = (
    "Your answer is invalid: {error}\n"
    "Reply again with only the corrected JSON object, following the same JSON schema."
)


def template_versions() -> dict[str, str]:
    """Each template's version: TEMPLATE_VERSION plus a hash of everything sent with it
    (system message, template text, schema, retry message), so an edit is a cache miss."""
    out = {}
    for name, text in TEMPLATES.items():
        blob = json.dumps([SYSTEM, text, SCHEMAS[name], RETRY_MESSAGE], sort_keys=True)
        out[name] = f"{TEMPLATE_VERSION}-{hashlib.sha256(blob.encode()).hexdigest()[:12]}"
    return out


# --- answer text -> JSON ----------------------------------------------------------------

_THINK = re.compile(r"^\s*<think>.*?</think>", re.S)
_FENCE = re.compile(r"```[ \t]*(?:json|JSON)?[ \t]*\n?(.*?)```", re.S)


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def parse_answer(text: str) -> Any:
    """The JSON object in an answer: the whole text, or the first ```json fenced block
    (reasoning models' leading <think>...</think> is dropped). Raises ``SchemaError``."""
    t = _THINK.sub("", text).strip()
    m = _FENCE.search(t)
    if m:
        t = m.group(1).strip()
    if not t:
        raise SchemaError("the answer is empty; reply with the JSON object")
    try:
        data = json.loads(t, parse_constant=_reject_constant)
    except ValueError as exc:
        raise SchemaError(f"not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise SchemaError(f"$: must be a JSON object (got {type(data).__name__})")
    return data


# --- the client -------------------------------------------------------------------------

DEFAULT_KEY_ENV = "CP4D_LLM_API_KEY"
_RESPONSE_FORMATS = ("json_object", "json_schema", None)
_MIN_SECRET = 8  # shorter "keys" (Ollama's customary "ollama") are not scrubbed from text
_SHOWN = 1500  # characters of a raw answer shown in an error
_MAX_BODY = 8 * 1024 * 1024  # bytes: a plan's answer is a few kB; more is not an answer


def _scrub(text: str, key: str | None) -> str:
    if key and len(key) >= _MIN_SECRET:
        return text.replace(key, "[redacted]")
    return text


def _truncate(text: str, n: int = _SHOWN) -> str:
    if len(text) <= n:
        return text
    tail = 300
    return f"{text[: n - tail]} ... [{len(text) - n} characters omitted] ... {text[-tail:]}"


def _object_names(objects: Sequence[Mapping] | Mapping[str, Mapping]) -> list[tuple[str, dict]]:
    """(name, object) pairs: a mapping's keys, else each object's name, noun or phrase
    (repeats get _2, _3 ... so every name is unique)."""
    if isinstance(objects, Mapping):
        pairs = [(str(k), dict(v)) for k, v in objects.items()]
    else:
        pairs = []
        seen: dict[str, int] = {}
        for i, o in enumerate(objects):
            if not isinstance(o, Mapping):
                raise TypeError(f"objects[{i}] must be a mapping (got {type(o).__name__})")
            base = str(o.get("name") or o.get("noun") or o.get("phrase") or f"object{i + 1}")
            seen[base] = seen.get(base, 0) + 1
            pairs.append((base if seen[base] == 1 else f"{base}_{seen[base]}", dict(o)))
    if not pairs:
        raise ValueError("objects is empty: there is nothing to estimate")
    return pairs


_DESCRIBE = ("phrase", "noun", "count", "colour_words", "material_words", "motion", "relation")


def _describe(pairs: list[tuple[str, dict]]) -> str:
    """The objects as the LLM sees them: name plus the text-derived fields only (never a
    previous estimate, so the answer depends on the prompt and the split alone)."""
    rows = [{"name": n, **{k: o[k] for k in _DESCRIBE if o.get(k) is not None}} for n, o in pairs]
    return json.dumps(rows, ensure_ascii=False, default=str)


class Planner(Protocol):
    """What the plan node calls; the offline parser and every LLM backend provide it."""

    def split(self, prompt: str) -> dict: ...
    def materials(self, prompt: str, objects: Sequence[Mapping] | Mapping) -> list[dict]: ...
    def forces(self, prompt: str, objects: Sequence[Mapping] | Mapping) -> dict: ...
    def identity(self) -> dict: ...


_SETTINGS = (
    "name", "base_url", "model", "api_key_env", "timeout_s", "temperature", "seed",
    "max_retries", "response_format", "max_tokens",
)  # fmt: skip


@dataclass(frozen=True)
class OpenAIChatPlanner:
    """A client of an OpenAI-compatible ``POST {base_url}/chat/completions``.

    Holds no secret: the key is read from ``os.environ[api_key_env]`` on each request (no
    header is sent when the variable is unset or empty, as local servers need none).
    ``timeout_s`` bounds each socket operation (connect, each read), ``max_retries`` how
    often an invalid answer is sent back with its error; transport errors are not
    retried. ``response_format``: "json_object" (JSON mode), "json_schema" (constrained
    decoding with the template's schema; llama.cpp, vLLM, recent Ollama) or None (plain
    text, for servers that reject the field).
    """

    base_url: str
    model: str
    api_key_env: str = DEFAULT_KEY_ENV
    timeout_s: float = 60.0
    temperature: float = 0.0
    seed: int = 0
    max_retries: int = 1
    response_format: str | None = "json_object"
    max_tokens: int | None = None

    name = "openai"

    def __post_init__(self) -> None:
        _check_settings(self)
        # 0 and 0.0 are one setting: one cache key (identity() is hashed as JSON).
        for f in ("timeout_s", "temperature"):
            object.__setattr__(self, f, float(getattr(self, f)))

    @classmethod
    def from_settings(cls, settings: Mapping[str, Any]) -> OpenAIChatPlanner:
        """Build from ``backends.llm`` of a scene: {base_url, model, api_key_env,
        timeout_s, temperature, seed, max_retries, response_format, max_tokens}
        (``name`` may be present). Raises ``LLMSettingsError`` naming the field."""
        if not isinstance(settings, Mapping):
            raise LLMSettingsError(
                f"backends.llm: must be a mapping like {{name: openai, base_url: "
                f"http://127.0.0.1:8080/v1, model: ...}} (got {type(settings).__name__})"
            )
        unknown = sorted(set(settings) - set(_SETTINGS))
        if unknown:
            hint = ""
            secretish = ("key", "token", "secret", "password")
            if any(w in k.lower() for k in unknown for w in secretish):
                var = settings.get("api_key_env", DEFAULT_KEY_ENV)
                hint = f"; never write a key in a scene file: export {var} instead"
            raise LLMSettingsError(
                f"backends.llm: unknown field(s) {', '.join(unknown)} "
                f"(allowed: {', '.join(_SETTINGS)}){hint}"
            )
        if settings.get("name", cls.name) != cls.name:
            raise LLMSettingsError(f"backends.llm.name: {settings['name']!r} is not {cls.name!r}")
        for k in ("base_url", "model"):
            if k not in settings:
                raise LLMSettingsError(
                    f"backends.llm: missing required field {k!r} (e.g. base_url: "
                    "http://127.0.0.1:8080/v1, model: the name the server serves)"
                )
        return cls(**{k: v for k, v in settings.items() if k != "name"})

    # -- the cache key -------------------------------------------------------------------

    def identity(self) -> dict:
        """Everything that decides the answers, for the plan node's key: the server URL,
        the model, the sampling settings and the template versions. Not the key, its
        variable, the timeout or the retry count (they do not change a valid answer)."""
        return {
            "name": self.name,
            "base_url": self.base_url,
            "model": self.model,
            "temperature": self.temperature,
            "seed": self.seed,
            "response_format": self.response_format,
            "max_tokens": self.max_tokens,
            "templates": template_versions(),
        }

    # -- the three questions -------------------------------------------------------------

    def split(self, prompt: str) -> dict:
        """T -> {T_b, T_f, objects: [{phrase, noun, count, colour_words, material_words,
        motion, relation: {type, target}}]} (see ``validate_split``)."""
        text = SPLIT_TEMPLATE.format(prompt=json.dumps(prompt), schema=_compact(SPLIT_SCHEMA))
        return self._ask("split", text, validate_split)

    def materials(self, prompt: str, objects: Sequence[Mapping] | Mapping) -> list[dict]:
        """One material per object, in order (see ``validate_materials``). ``objects``:
        the split's list, or the plan's mapping name -> object."""
        pairs = _object_names(objects)
        names = [n for n, _ in pairs]
        text = MATERIALS_TEMPLATE.format(
            prompt=json.dumps(prompt), objects=_describe(pairs), schema=_compact(MATERIALS_SCHEMA)
        )
        return self._ask("materials", text, lambda d: validate_materials(d, names))

    def forces(self, prompt: str, objects: Sequence[Mapping] | Mapping) -> dict:
        """Gravity and each object's initial conditions (see ``validate_forces``)."""
        pairs = _object_names(objects)
        names = [n for n, _ in pairs]
        text = FORCES_TEMPLATE.format(
            prompt=json.dumps(prompt), objects=_describe(pairs), schema=_compact(FORCES_SCHEMA)
        )
        return self._ask("forces", text, lambda d: validate_forces(d, names))

    # -- transport -----------------------------------------------------------------------

    @property
    def url(self) -> str:
        return self.base_url.rstrip("/") + "/chat/completions"

    def _ask(self, template: str, text: str, validate: Callable[[Any], Any]) -> Any:
        messages: list[dict] = [
            {"role": "system", "content": SYSTEM},
            {"role": "user", "content": text},
        ]
        attempts = self.max_retries + 1
        for attempt in range(attempts):
            raw, finish = self._complete(template, messages)
            try:
                return validate(parse_answer(raw))
            except SchemaError as exc:
                error = str(exc)
                if finish == "length":
                    error += (
                        " (the answer was cut off at max_tokens: raise backends.llm.max_tokens)"
                    )
            if attempt + 1 < attempts:
                messages += [
                    {"role": "assistant", "content": raw},
                    {"role": "user", "content": RETRY_MESSAGE.format(error=error)},
                ]
        raise LLMAnswerError(
            f"the LLM's answer to the {template!r} template is invalid after {attempts} "
            f"attempt(s) (model {self.model!r} at {self.url}): {error}\n"
            f"raw answer: {_truncate(raw)}\n"
            "fix: use a model that follows JSON instructions (an instruction-tuned one, "
            "or a larger one), set backends.llm.response_format: json_schema if the server "
            "supports constrained decoding, or write the field explicitly in the scene file",
            template=template,
            error=error,
            raw=raw,
            attempts=attempts,
        )

    def _payload(self, template: str, messages: list[dict]) -> dict:
        p: dict[str, Any] = {
            "model": self.model,
            "messages": messages,
            "temperature": self.temperature,
            "seed": self.seed,
            "stream": False,
        }
        if self.response_format == "json_object":
            p["response_format"] = {"type": "json_object"}
        elif self.response_format == "json_schema":
            p["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": template, "schema": SCHEMAS[template]},
            }
        if self.max_tokens is not None:
            p["max_tokens"] = self.max_tokens
        return p

    def _complete(self, template: str, messages: list[dict]) -> tuple[str, str | None]:
        """(answer text scrubbed of the key, finish_reason) of one request."""
        key = os.environ.get(self.api_key_env) or None  # read now, never kept
        headers = {"Content-Type": "application/json", "Accept": "application/json"}
        if key:
            headers["Authorization"] = f"Bearer {key}"
        body = json.dumps(self._payload(template, messages)).encode()
        req = urllib.request.Request(self.url, data=body, headers=headers, method="POST")
        where = f"the LLM server at {self.url}"
        start = "start it (llama-server --port 8080, vllm serve --port 8000, ollama serve) or set backends.llm.base_url"
        try:
            with _opener(self.base_url).open(req, timeout=self.timeout_s) as resp:
                raw_body = resp.read(_MAX_BODY + 1)
        except urllib.error.HTTPError as exc:
            detail = _scrub(_read_error_body(exc), key)
            raise LLMConnectionError(
                f"{where} answered HTTP {exc.code} {exc.reason}: {_truncate(detail, 500)}\n"
                f"fix: {_http_fix(exc.code, self, detail)}"
            ) from None
        except TimeoutError:
            raise LLMConnectionError(
                f"{where} did not answer within timeout_s={self.timeout_s:g} s\n"
                "fix: check the server is up and not busy, or raise backends.llm.timeout_s "
                "(a large model on CPU needs minutes)"
            ) from None
        except urllib.error.URLError as exc:
            if isinstance(exc.reason, TimeoutError):
                raise LLMConnectionError(
                    f"{where} did not accept the connection within timeout_s="
                    f"{self.timeout_s:g} s\nfix: {start}"
                ) from None
            raise LLMConnectionError(
                f"cannot reach {where}: {_scrub(str(exc.reason), key)}\nfix: {start}"
            ) from None
        except (http.client.HTTPException, OSError) as exc:
            raise LLMConnectionError(
                f"{where} broke off the answer: {type(exc).__name__}: {_scrub(str(exc), key)}\n"
                "fix: check the server's log (out of memory? context too small?)"
            ) from None
        if len(raw_body) > _MAX_BODY:
            raise LLMConnectionError(
                f"{where} sent more than {_MAX_BODY} bytes for one answer\n"
                "fix: check base_url points at a chat-completions API; set max_tokens"
            )
        text = _scrub(raw_body.decode("utf-8", "replace"), key)
        try:
            data = json.loads(text)
            choice = data["choices"][0]
            content = choice["message"].get("content")
            finish = choice.get("finish_reason")
        except (ValueError, KeyError, IndexError, TypeError, AttributeError):
            raise LLMConnectionError(
                f"{where} did not answer in the OpenAI chat-completions format: "
                f"{_truncate(text, 300)}\nfix: base_url must be the server's OpenAI-compatible "
                "API root, usually ending in /v1 (http://127.0.0.1:8080/v1)"
            ) from None
        if isinstance(content, list):  # content parts: [{"type": "text", "text": ...}]
            content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
        return (content if isinstance(content, str) else ""), finish


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    """A redirect would resend the Authorization header to wherever it points; refuse it
    (the 30x then surfaces as an HTTPError naming the fix)."""

    def redirect_request(self, req, fp, code, msg, headers, newurl):  # noqa: ANN001
        return None


def _opener(base_url: str) -> urllib.request.OpenerDirector:
    """No redirects; no proxy for a loopback server (an http_proxy in the environment
    would otherwise carry a local request, and its key, off the machine)."""
    host = urllib.parse.urlsplit(base_url).hostname or ""
    loopback = host == "localhost" or host == "::1" or host.startswith("127.")
    handlers: list = [_NoRedirect()]
    if loopback:
        handlers.append(urllib.request.ProxyHandler({}))
    return urllib.request.build_opener(*handlers)


def _compact(schema: dict) -> str:
    return json.dumps(schema, separators=(",", ":"))


def _read_error_body(exc: urllib.error.HTTPError) -> str:
    try:
        return exc.read(4000).decode("utf-8", "replace")
    except Exception:  # noqa: BLE001 - the status line is the error; the body is a bonus
        return ""


def _http_fix(code: int, p: OpenAIChatPlanner, detail: str) -> str:
    if code in (401, 403):
        return (
            f"the server refused the credentials: export {p.api_key_env} with the key it "
            "expects (or unset it for a server without a key)"
        )
    if 300 <= code < 400:
        return (
            "the server redirects (not followed, so the key is not resent elsewhere): set "
            "backends.llm.base_url to the final URL"
        )
    if code == 404:
        return (
            f"base_url must be the OpenAI-compatible API root, usually ending in /v1, and "
            f"model {p.model!r} one the server serves (llama.cpp :8080/v1, vLLM :8000/v1, "
            "Ollama :11434/v1)"
        )
    if code in (400, 422) and "response_format" in detail:
        return "this server rejects response_format: set backends.llm.response_format: null"
    if code in (400, 422):
        return f"the server rejected the request: check model {p.model!r} and the server's log"
    return "the server failed: check its log (model loaded? context large enough?)"


def _check_settings(p: OpenAIChatPlanner) -> None:
    def bad(field: str, value: Any, want: str) -> LLMSettingsError:
        return LLMSettingsError(f"backends.llm.{field}: must be {want} (got {_show(value)})")

    u = urllib.parse.urlsplit(p.base_url) if isinstance(p.base_url, str) else None
    if u is None or u.scheme not in ("http", "https") or not u.hostname:
        raise bad("base_url", p.base_url, "an http(s) URL like http://127.0.0.1:8080/v1")
    if u.username or u.password or u.query or u.fragment:
        # The URL goes into the cache key and error messages: it must hold no secret.
        raise LLMSettingsError(
            "backends.llm.base_url: must hold no user, password, query or fragment (it "
            f"enters the cache key); pass a key through {p.api_key_env}"
        )
    if not isinstance(p.model, str) or not p.model.strip():
        raise bad("model", p.model, "the model name the server serves")
    if not isinstance(p.api_key_env, str) or not re.fullmatch(
        r"[A-Za-z_][A-Za-z0-9_]*", p.api_key_env
    ):
        raise bad(
            "api_key_env", p.api_key_env, f"an environment variable name like {DEFAULT_KEY_ENV}"
        )
    num = _TYPES["number"]
    if not (num(p.timeout_s) and math.isfinite(p.timeout_s) and p.timeout_s > 0):
        raise bad("timeout_s", p.timeout_s, "a number of seconds > 0")
    if not (num(p.temperature) and 0 <= p.temperature <= 2):
        raise bad("temperature", p.temperature, "a number in [0, 2] (0: deterministic)")
    for field, lo in (("seed", 0), ("max_retries", 0), ("max_tokens", 1)):
        v = getattr(p, field)
        if field == "max_tokens" and v is None:
            continue
        if not (isinstance(v, int) and not isinstance(v, bool) and v >= lo):
            raise bad(field, v, f"an integer >= {lo}")
    if p.response_format not in _RESPONSE_FORMATS:
        raise bad("response_format", p.response_format, "json_object, json_schema or null")


# --- registry ---------------------------------------------------------------------------

PLANNERS: dict[str, type] = {"openai": OpenAIChatPlanner}


def get_planner(settings: Mapping[str, Any]) -> Planner:
    """The planner named by ``settings["name"]`` (default "openai"), built from the rest."""
    if not isinstance(settings, Mapping):
        raise LLMSettingsError(
            f"backends.llm: must be a mapping with a name ({', '.join(PLANNERS)}) "
            f"(got {type(settings).__name__})"
        )
    name = settings.get("name", "openai")
    if name not in PLANNERS:
        raise LLMSettingsError(
            f"backends.llm.name: unknown planner {name!r} (known: {', '.join(PLANNERS)})"
        )
    return PLANNERS[name].from_settings(settings)
