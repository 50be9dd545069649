"""Prompt split -> the scene plan: objects, materials (with the source of every value),
forces and initial conditions, background descriptors, warnings.

Everything here is a plain function of (the split answer, the knowledge table, the
lexicon, an optional LLM planner's answers): the ``plan`` node calls :func:`estimate`.
"""

from __future__ import annotations

import hashlib
import math
import re
from functools import cache
from typing import Any

from backends.parse import TABLE, closest_word, lexicon, material_words

G = 9.81
KINDS = ("rigid", "elastic", "plastic", "granular", "snow", "fluid")
# Physical ranges an estimate is clamped to (a warning is recorded). E is checked only
# for the kinds that use it; the rigid solver never reads E.
RANGES: dict[str, tuple[float, float]] = {
    "nu": (0.0, 0.49), "density": (10.0, 25000.0), "friction": (0.0, 1.5),
    "restitution": (0.0, 1.0), "yield_stress": (10.0, 1.0e7), "hardening": (0.0, 20.0),
    "friction_angle": (10.0, 60.0), "cohesion": (0.0, 1.0), "theta_c": (1e-3, 0.1),
    "theta_s": (1e-4, 0.05), "viscosity": (0.0, 0.5), "surface_tension": (0.0, 5.0),
    "linear_damping": (0.0, 10.0),
}  # fmt: skip
E_RANGE = {"elastic": (1.0e3, 1.0e8), "plastic": (1.0e3, 1.0e8), "granular": (1.0e4, 1.0e8),
           "snow": (1.0e4, 1.0e7)}  # fmt: skip
# The row a kind falls back to when an override changes an object's kind.
KIND_ROW = {"rigid": "plastic", "elastic": "rubber", "plastic": "plasticine",
            "granular": "sand", "snow": "snow", "fluid": "water"}  # fmt: skip
# Default drop heights (m, bottom above the surface) per kind: a stiff body bounces
# visibly from 1 m; soft bodies are dropped lower so the draft clip stays short.
DROP_HEIGHT = {"rigid": 1.0, "elastic": 0.5, "plastic": 0.3, "granular": 0.3, "snow": 0.3,
               "fluid": 0.25}  # fmt: skip
# MPM and PBD objects smaller than this need a grid finer than the draft budget allows.
MIN_SOFT_SIZE = 0.08
SIZE_RANGE = (0.01, 2.0)


@cache
def table() -> dict[str, dict[str, Any]]:
    import yaml

    data = yaml.safe_load(TABLE.read_text())
    return {row["name"]: row for row in data["materials"]}


@cache
def references() -> dict[str, str]:
    import yaml

    return yaml.safe_load(TABLE.read_text())["references"]


def xsph_from_viscosity(mu: float) -> float:
    """Dynamic viscosity [Pa s] -> the PBD solver's XSPH coefficient c (dimensionless).

    c = 0.01 for water (1e-3 Pa s, the value docs/pbd.md calls water-like) growing with the
    cube root of the viscosity ratio, capped at 0.5: a monotone heuristic, not a law.
    """
    return float(min(0.5, 0.01 * (max(mu, 1e-6) / 1.0e-3) ** (1.0 / 3.0)))


# --------------------------------------------------------------------------- materials
def _wordnet_chain(noun: str) -> list[str] | None:
    """WordNet hypernyms of ``noun`` down to the first known word, when nltk has WordNet."""
    try:
        from nltk.corpus import wordnet as wn

        synsets = wn.synsets(noun, pos="n")
    except Exception:  # noqa: BLE001 - nltk or its WordNet data not installed
        return None
    known = _known_words()
    for syn in synsets[:3]:
        chain: list[str] = []
        todo = [syn]
        for _ in range(12):
            nxt = []
            for s in todo:
                for h in s.hypernyms():
                    w = h.lemma_names()[0].lower().replace("_", " ")
                    chain.append(w)
                    if w in known:
                        return chain
                    nxt.append(h)
            todo = nxt
    return None


def wordnet_available() -> bool:
    try:
        from nltk.corpus import wordnet as wn

        wn.synsets("ball")
        return True
    except Exception:  # noqa: BLE001
        return False


@cache
def _known_words() -> set[str]:
    lex = lexicon()
    return set(lex["nouns"]) | set(material_words())


def resolve_noun(noun: str) -> tuple[str, list[str], str]:
    """A noun -> (known noun or material word, the chain that led there, how).

    ``how`` is ``lexicon`` (known), ``wordnet`` or ``hierarchy`` (the curated hypernyms),
    or ``closest`` (the known word spelled most alike), or ``default``.
    """
    lex = lexicon()
    known = _known_words()
    if noun in known:
        return noun, [], "lexicon"
    chain = _wordnet_chain(noun)
    if chain:
        return chain[-1], chain, "wordnet"
    chain, cur = [], noun
    while cur in lex["hypernyms"] and len(chain) < 8:
        cur = lex["hypernyms"][cur]
        chain.append(cur)
        if cur in known:
            return cur, chain, "hierarchy"
    near = closest_word(noun, sorted(known))
    if near:
        return near, [near], "closest"
    return lex["default_material"], [], "default"


def material_row(obj: dict[str, Any], warnings: list[str]) -> tuple[dict[str, Any], str]:
    """The table row of a split object, and where the choice came from."""
    lex = lexicon()
    mats = material_words()
    for w in obj.get("material_words") or []:
        if w in mats:
            return table()[mats[w]], f"material word {w!r}"
    noun = obj["noun"]
    if noun in lex["nouns"] and lex["nouns"][noun].get("material"):
        m = lex["nouns"][noun]["material"]
        return table()[m], f"default material of {noun!r}"
    if noun in mats:
        return table()[mats[noun]], f"noun {noun!r} is a material"
    if noun in lex["nouns"] or noun in lex["quantities"]:
        m = lex["default_material"]
        return table()[m], f"{noun!r} has no default material: {m}"
    known, chain, how = resolve_noun(noun)
    warnings.append(
        f"object {noun!r}: unknown noun, fell back through {how} "
        f"({' -> '.join([noun, *chain]) if chain else noun}) to {known!r}"
    )
    if known in mats:
        return table()[mats[known]], f"fallback ({how}): {' -> '.join([noun, *chain])}"
    m = lex["nouns"].get(known, {}).get("material") or lex["default_material"]
    return table()[m], f"fallback ({how}): {' -> '.join([noun, *chain, m])}"


def plan_material(row: dict[str, Any], why: str) -> dict[str, Any]:
    """A table row as the plan's material (every value with its source)."""
    ref = row.get("ref", {})
    mat: dict[str, Any] = {"kind": row["kind"], "model": row["model"], "row": row["name"]}
    source: dict[str, str] = {
        "kind": f"table:{row['name']} ({why})",
        "model": f"table:{row['name']}",
    }
    for k in ("E", "nu", "density", "friction", "restitution"):
        if k in row:
            mat[k] = float(row[k])
            source[k] = f"table:{row['name']}" + (f" [{ref[k]}]" if k in ref else "")
    if "viscosity_pa_s" in row:
        mat["viscosity_pa_s"] = float(row["viscosity_pa_s"])
        mat["viscosity"] = xsph_from_viscosity(row["viscosity_pa_s"])
        r = f" [{ref['viscosity_pa_s']}]" if "viscosity_pa_s" in ref else ""
        source["viscosity_pa_s"] = f"table:{row['name']}{r}"
        source["viscosity"] = "xsph_from_viscosity(viscosity_pa_s)"
    for k, v in (row.get("params") or {}).items():
        mat[k] = float(v)
        source[k] = f"table:{row['name']}" + (f" [{ref[k]}]" if k in ref else "")
    mat["source"] = source
    return mat


def clamp_material(name: str, mat: dict[str, Any], warnings: list[str]) -> None:
    """Values outside a kind's physical range are clamped, with a warning."""
    kind = mat["kind"]
    ranges = dict(RANGES)
    if kind in E_RANGE:
        ranges["E"] = E_RANGE[kind]
    for k, (lo, hi) in ranges.items():
        v = mat.get(k)
        if not isinstance(v, int | float) or isinstance(v, bool):
            continue
        if not math.isfinite(v) or v < lo or v > hi:
            new = lo if (not math.isfinite(v) or v < lo) else hi
            warnings.append(
                f"object {name!r}: material {k} = {v:g} is outside [{lo:g}, {hi:g}] for "
                f"kind {kind}; clamped to {new:g} (from {mat['source'].get(k, '?')})"
            )
            mat[k] = float(new)
            mat["source"][k] = f"{mat['source'].get(k, '?')}, clamped"


# --------------------------------------------------------------------------- background
def background(split: dict[str, Any]) -> dict[str, Any]:
    lex = lexicon()
    words = [w.lower() for w in split["background"].get("words", [])]
    lem = {w.rstrip("s") for w in words} | set(words)
    # The first word that names a surface wins: "a snowy field" is snow, not grass.
    surface = next(
        (s for w in words for s, ws in lex["surfaces"].items() if w in ws or w.rstrip("s") in ws),
        "wood",
    )
    around = "open_sky"
    for s, ws in lex["surroundings"].items():
        if lem & set(ws):
            around = s
            break
    else:
        if not words or surface in ("wood", "tiles", "carpet", "plain"):
            around = "room"
    light_name = next(
        (lex["lighting_words"][w] for w in words if w in lex["lighting_words"]), "default"
    )
    light = dict(lex["lighting"][light_name])
    d = light["direction"]
    n = math.sqrt(sum(x * x for x in d))
    light["direction"] = [round(x / n, 6) for x in d]
    light["name"] = light_name
    return {"surface": surface, "surroundings": around, "lighting": light, "words": words,
            "texture": lex["surface_texture"][surface], "color": lex["surface_color"][surface],
            "material": lex["surface_material"][surface]}  # fmt: skip


# --------------------------------------------------------------------------- objects
def _dims(template: str, size: float, ratio: list[float] | None) -> list[float]:
    r = ratio or ([1.0, 1.0, 1.0] if template != "cone" else [1.0, 1.0, 1.0])
    m = max(r)
    return [round(size * x / m, 6) for x in r]


def _shape_of(obj: dict[str, Any], row: dict[str, Any]) -> tuple[str, float, list[float] | None]:
    """(template, size_m, ratio) from the noun, a quantity noun or the material's form."""
    lex = lexicon()
    noun = obj["noun"]
    if noun in lex["nouns"]:
        e = lex["nouns"][noun]
    elif noun in lex["quantities"]:
        e = lex["quantities"][noun]
    elif noun in material_words():
        e = lex["material_forms"][row["kind"]]
    else:
        known, _, _ = resolve_noun(noun)
        e = lex["nouns"].get(known) or lex["material_forms"][row["kind"]]
    return e["template"], float(e["size_m"]), e.get("ratio")


def _colour(words: list[str], kind: str) -> list[float]:
    from cp4d_graph.scene.load import _DEFAULT_COLORS

    cols = [lexicon()["colours"][w] for w in words if w in lexicon()["colours"]]
    if not cols:
        return [float(x) for x in _DEFAULT_COLORS[kind]]
    return [round(sum(c[i] for c in cols) / len(cols), 4) for i in range(3)]


def _name(noun: str) -> str:
    s = re.sub(r"[^a-z0-9]+", "_", noun.lower()).strip("_") or "object"
    return s if s[0].isalpha() else f"o_{s}"


def scene_name(prompt: str) -> str:
    """A scene name from the text: its first words as a slug plus 6 hex of its hash."""
    words = re.findall(r"[a-z0-9]+", prompt.lower())
    stop = {"a", "an", "the", "of", "on", "in", "at", "and", "is", "onto", "into"}
    slug = "_".join(w for w in words if w not in stop)[:40].strip("_") or "prompt"
    if not slug[0].isalpha():
        slug = f"p_{slug}"
    return f"{slug}-{hashlib.sha256(prompt.encode()).hexdigest()[:6]}"


# --------------------------------------------------------------------------- estimate
def estimate(prompt: str, split: dict[str, Any], planner=None) -> dict[str, Any]:
    """The plan of one prompt from its split answer (and an LLM planner's answers)."""
    from nodes.plan.layout import layout

    warnings: list[str] = []
    bg = background(split)
    groups = []
    for obj in split["objects"]:
        row, why = material_row(obj, warnings)
        mat = plan_material(row, why)
        template, size, ratio = _shape_of(obj, row)
        size_src = f"noun {obj['noun']!r}"
        if obj.get("size_m"):
            size, size_src = float(obj["size_m"]), "prompt (explicit size)"
        for w in obj.get("size_words") or []:
            size *= float(lexicon()["sizes"][w])
            size_src += f" x {w!r}"
        groups.append({"split": obj, "mat": mat, "template": template, "size": size,
                       "ratio": ratio, "size_src": size_src})  # fmt: skip
    motion = dict(split["motion"])
    verb = motion.get("verb")
    if verb == "melt":
        g = groups[0]
        if g["mat"]["kind"] != "plastic":
            old = g["mat"]["kind"]
            row = table()["butter"]
            mat = plan_material(row, f"'melts' turns a {old} object into a soft plastic heap")
            g["mat"] = mat
            warnings.append(
                f"object {g['split']['noun']!r}: 'melt' is modelled as a soft plastic heap "
                f"(no phase change): kind {old} -> plastic (table:butter)"
            )
        g["mat"]["yield_stress"] = g["mat"].get("yield_stress", 1e3) * 0.2
        g["mat"]["source"]["yield_stress"] = (
            g["mat"]["source"].get("yield_stress", "") + " x 0.2 (melts)"
        )
    if planner is not None:
        merge_llm(planner, prompt, groups, motion, warnings)
    objects: dict[str, dict[str, Any]] = {}
    names: dict[str, int] = {}
    for gi, g in enumerate(groups):
        obj, mat = g["split"], g["mat"]
        kind = mat["kind"]
        size = g["size"]
        lo, hi = SIZE_RANGE
        if kind != "rigid":
            lo = MIN_SOFT_SIZE
        if not lo <= size <= hi:
            new = min(max(size, lo), hi)
            warnings.append(
                f"object {obj['noun']!r}: size {size:g} m is outside [{lo:g}, {hi:g}] m "
                f"for a {kind} object; clamped to {new:g} m"
            )
            size = new
        base = _name(obj["noun"])
        count = max(1, int(obj.get("count") or 1))
        for _ in range(count):
            names[base] = names.get(base, 0) + 1
            name = base if count == 1 and names[base] == 1 else f"{base}_{names[base]}"
            m = {k: (dict(v) if isinstance(v, dict) else v) for k, v in mat.items()}
            clamp_material(name, m, warnings)
            objects[name] = {
                "phrase": obj["phrase"], "noun": obj["noun"], "category": kind,
                "colour_words": list(obj.get("colour_words") or []),
                "color": _colour(obj.get("colour_words") or [], kind), "count": count,
                "group": gi, "role": obj.get("role", "mover"), "template": g["template"],
                "size_m": round(size, 6), "dims_m": _dims(g["template"], size, g["ratio"]),
                "size_source": g["size_src"], "material": m,
            }  # fmt: skip
    rel = split.get("relation") or {}
    out = {
        "prompt": prompt,
        "T_b": split["T_b"],
        "T_f": split["T_f"],
        "background": bg,
        "objects": objects,
        "forces": {"gravity": [0.0, -G, 0.0], "damping": 0.0},
        "motion": motion,
        "relation": {
            "type": rel.get("type"),
            "source": rel.get("source", 0),
            "target": rel.get("target"),
        },
        "warnings": warnings,
    }
    if motion.get("forces"):
        out["forces"].update(motion.pop("forces"))
    layout(out)
    return out


def merge_llm(planner, prompt: str, groups: list[dict], motion: dict, warnings: list[str]) -> None:
    """Ask the LLM planner for materials and forces and merge its answers (below)."""
    tag = f"llm:{planner.identity().get('model', '?')}"
    objs = [{"phrase": g["split"]["phrase"], "noun": g["split"]["noun"]} for g in groups]
    merge_answers(
        groups, motion, planner.materials(prompt, objs), planner.forces(prompt, objs), tag, warnings
    )


def merge_answers(
    groups: list[dict],
    motion: dict,
    materials: list[dict] | None,
    forces: dict | None,
    tag: str,
    warnings: list[str],
) -> None:
    """The LLM's materials and forces answers on top of the table, value by value.

    ``materials``: one dict per object group (in order) with any of kind, E, nu,
    density, friction, restitution and the kind's parameters; ``forces``: ``{gravity?,
    damping?, height_m?, speed_mps?}``. Every value taken records ``source: <tag>``
    (``llm:<model>``); the plan clamps them afterwards like the table's.
    """
    for g, ans in zip(groups, materials or [], strict=False):
        mat = g["mat"]
        kind = ans.get("kind", mat["kind"])
        if kind not in KINDS:
            warnings.append(f"{tag}: kind {kind!r} is not one of {KINDS}; kept {mat['kind']}")
            kind = mat["kind"]
        if kind != mat["kind"]:
            base = plan_material(table()[KIND_ROW[kind]], f"{tag} chose kind {kind}")
            base.update({k: v for k, v in mat.items() if k in ("E", "nu", "density")})
            base["source"].update({k: mat["source"][k] for k in ("E", "nu", "density") if k in mat})
            mat.clear()
            mat.update(base)
            mat["source"]["kind"] = tag
        for k, v in ans.items():
            if k == "kind" or not isinstance(v, int | float) or isinstance(v, bool):
                continue
            mat[k] = float(v)
            mat["source"][k] = tag
    forces = dict(forces or {})
    # backends.llm answers per object ({gravity, objects: {name: {height_m, velocity,
    # damping, ...}}}); the plan has one motion, so the first object's answer sets it.
    per = forces.pop("objects", None)
    if isinstance(per, dict) and per:
        first = next(iter(per.values()))
        for k in ("height_m", "damping"):
            if isinstance(first.get(k), int | float):
                forces.setdefault(k, first[k])
        v = first.get("velocity")
        if isinstance(v, list) and len(v) == 3 and any(v):
            forces.setdefault("speed_mps", float(sum(x * x for x in v) ** 0.5))
    f: dict[str, Any] = {}
    for k in ("gravity", "damping"):
        if k in forces:
            f[k] = forces[k]
            motion.setdefault("source", {})[k] = tag
    for k in ("height_m", "speed_mps"):
        if isinstance(forces.get(k), int | float):
            motion[k] = float(forces[k])
            motion.setdefault("source", {})[k] = tag
    if f:
        motion["forces"] = f
