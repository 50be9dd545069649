"""The validated scene as the engine's parameter mapping, grouped by who reads what.

The engine keys each node on the values at the dotted paths it declares, so the layout
of this mapping *is* the partial-recompute policy:

========================  ==========================================  ===================
path                      content                                     read by
========================  ==========================================  ===================
``objects``               object names, in file order                 every node
``geometry.<obj>``        shape (with the asset's sha256), solver,    lift
                          colour
``settings.lift``,        sampling densities (MPM dx follows from      lift
``settings.mpm.cells_across`` ...)
``time``, ``gravity``     duration [s], fps, gravity [m/s^2]          simulate
``initial.<obj>``         position, orientation, velocity, spin        simulate
``materials.<obj>``       kind and constants (E, nu, density...)      simulate
``ground.collider``       height, friction, restitution               simulate
``settings.mpm|pbd|rigid``  solver settings                           simulate
``refine``                Stage II refinement settings                refine
``similarity.<obj>``      S and P, already applied to ``geometry``    (record only)
                          and ``initial`` by the loader
``ground.look``,          ground texture, sky, user PLY (sha256)      compose
``background``,
``settings.background``
``cameras``, ``outputs``  views, resolution, PLY export, the light     render
``settings.render``,
``light``
``seed``                  the scene's seed                            lift (sampling)
========================  ==========================================  ===================

So a camera edit changes only ``render``'s key; an object's E changes ``simulate``'s
(and, through the input keys, everything downstream) but not ``lift``'s; a render
preset changes only ``settings.render``.
"""

from __future__ import annotations

import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

from cp4d_graph.scene import schema as S
from cp4d_graph.scene.shapes import file_sha256


def _material(m) -> dict[str, Any]:
    d = asdict(m)
    d["kind"] = m.kind
    if isinstance(m, S.FluidMaterial) and m.emitter is not None:
        d["emitter"] = asdict(m.emitter)
    return d


def _refine(scene: S.Scene) -> dict[str, Any] | None:
    """Refinement settings; with active guidance they carry the reference camera the
    guidance videos are rendered from (so without guidance a camera edit never touches
    ``refine``)."""
    if scene.refine is None:
        return None
    out = dict(scene.refine)
    if (out.get("guidance") or {}).get("name", "none") != "none":
        out["camera"] = asdict(scene.cameras.reference)
    return out


def _relative(params: dict[str, Any], root: Path | None) -> dict[str, Any]:
    """An asset's ``path`` relative to the scene file's directory (POSIX), so that keys
    depend on the asset's bytes (``sha256``) and on the scene's layout, never on where
    the checkout lies; nodes resolve it against ``ctx.scene_dir`` (nodes/shapes.py)."""
    if root is None or "path" not in params:
        return params
    return {**params, "path": Path(os.path.relpath(params["path"], root)).as_posix()}


def scene_params(scene: S.Scene, root: str | Path | None = None) -> dict[str, Any]:
    """The engine parameter mapping of a validated scene (JSON-like values only).

    ``root``: the directory asset paths are keyed relative to (default: the scene
    file's directory; absolute paths when the scene has no file)."""
    if root is None and scene.file is not None:
        root = Path(scene.file).resolve().parent
    root = None if root is None else Path(root).resolve()
    names = [o.name for o in scene.objects]
    geometry = {}
    for o in scene.objects:
        shape = None if o.shape is None else _relative(o.shape.params(), root)
        geometry[o.name] = {
            "shape": None if shape is None else {"kind": o.shape.kind, **shape},
            "solver": o.solver or "static",
            "kind": o.material.kind,
            "color": list(o.color),
            "opacity": o.opacity,
        }
        if isinstance(o.material, S.FluidMaterial) and o.material.emitter is not None:
            # The nozzle sets the fluid's particle size when the object starts empty.
            geometry[o.name]["emitter_radius"] = o.material.emitter.radius
    g = scene.ground
    gh = scene.ground_height
    ground = {
        "collider": None
        if gh is None
        else {
            "height": gh,
            "friction": g.friction if g else 0.5,
            "restitution": g.restitution if g else 0.0,
        },
        "look": None
        if g is None
        else {"texture": g.texture, "color": list(g.color), "size": g.size, "height": g.height},
    }
    bg = scene.background
    background = {
        "splats": None
        if bg is None or bg.splats is None
        else _relative({"path": bg.splats, "sha256": file_sha256(bg.splats)}, root),
        "sky": None
        if bg is not None and bg.sky is None
        else asdict(bg.sky if bg is not None else S.Sky()),
    }
    cams = scene.cameras
    return {
        "objects": names,
        "seed": scene.seed,
        "time": {"duration": scene.duration, "fps": scene.fps},
        "gravity": list(scene.gravity),
        "geometry": geometry,
        "initial": {
            o.name: {
                "position": list(o.position),
                "orientation": list(o.orientation),
                "velocity": list(o.velocity),
                "angular_velocity": list(o.angular_velocity),
            }
            for o in scene.objects
        },
        "materials": {o.name: _material(o.material) for o in scene.objects},
        "similarity": {o.name: asdict(o.similarity) for o in scene.objects},
        "ground": ground,
        "background": background,
        "cameras": {
            "reference": asdict(cams.reference),
            "orbit": None if cams.orbit is None else asdict(cams.orbit),
        },
        "outputs": asdict(scene.outputs),
        "light": False if scene.light is None else asdict(scene.light),
        "settings": scene.settings,
        "refine": _refine(scene),
        "preset": {"simulate": scene.preset.simulate, "render": scene.preset.render},
    }


def deep_merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = (
            deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
        )
    return out


def engine_scene(path: str | Path, defaults: dict | None = None, overrides: dict | None = None):
    """The engine's scene loader: validate the file (a dataset's ``defaults`` lie under its
    values, an entry's ``overrides`` over them), then map it to a ``cp4d_graph.pipeline.Scene``."""
    from cp4d_graph.pipeline import Scene as EngineScene
    from cp4d_graph.scene.load import SceneError, SceneIssue, is_prompt_document, load_scene
    from cp4d_graph.scene.marks import YamlSyntaxError, load_marked_file

    path = Path(path).resolve()
    try:
        marked = load_marked_file(path)
    except YamlSyntaxError as exc:
        raise SceneError([SceneIssue(exc.file, exc.line, "", exc.message)]) from None
    if is_prompt_document(marked.value) or is_prompt_document(overrides):
        if defaults or overrides:
            marked.value = deep_merge(
                deep_merge(dict(defaults or {}), marked.value), dict(overrides or {})
            )
        return prompt_scene_from_marked(marked, path.parent, source=path, name=path.stem)
    scene = load_scene(path, defaults=dict(defaults or {}), overrides=dict(overrides or {}))
    params = scene_params(scene, path.parent)
    return EngineScene(name=scene.name, params=params, root=path.parent, source=path)


def prompt_scene_from_marked(
    marked, root: Path, source: Path | None = None, name: str | None = None
):
    """A prompt scene (``prompt:`` plus explicit fields): validated now, planned by the
    ``plan`` node, expanded by :func:`nodes.plan.expand` (``Scene.expand`` is True)."""
    from backends.parse import parser_identity
    from cp4d_graph.pipeline import Scene as EngineScene
    from cp4d_graph.scene.load import SceneError, SceneIssue, check_prompt_document
    from nodes.plan.estimate import scene_name

    check_prompt_document(marked, root)
    doc = dict(marked.value)
    prompt = " ".join(doc.pop("prompt").split())
    backends = dict(doc.pop("backends", None) or {})
    parse = (backends.get("parse") or {}).get("name", "auto")
    try:
        backends["parse"] = parser_identity(parse)
    except ValueError as exc:
        line = marked.line(("backends", "parse"))
        raise SceneError([SceneIssue(marked.file, line, "backends.parse.name", str(exc))]) from None
    llm = backends.get("llm")
    backends["llm"] = None if not llm else {"timeout_s": 60.0, **llm}
    name = doc.pop("name", None) or name or scene_name(prompt)
    lines = [[list(k), v] for k, v in marked.lines.items()]
    params = {"prompt": prompt, "backends": backends, "scene": doc, "scene_lines": lines,
              "scene_file": marked.file}  # fmt: skip
    return EngineScene(name=name, params=params, root=root, source=source, expand=True)


def prompt_scene(text: str, defaults: dict | None = None, overrides: dict | None = None,
                 root: Path | None = None):  # fmt: skip
    """A scene from a prompt given on the command line or in a dataset file."""
    from cp4d_graph.scene.marks import Marked

    value = deep_merge(deep_merge(dict(defaults or {}), {"prompt": text}), dict(overrides or {}))
    return prompt_scene_from_marked(Marked(value, "<prompt>"), root or Path.cwd())
