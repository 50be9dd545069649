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
``similarity.<obj>``      S and P, already applied to ``geometry``    (record only)
                          and ``initial`` by the loader
``ground.look``,          ground texture, sky, user PLY (sha256)      compose
``background``,
``settings.background``
``cameras``, ``outputs``  views, resolution, PLY export               render
``settings.render``
``seed``                  the scene's seed                            lift (sampling)
========================  ==========================================  ===================

So a camera edit changes only ``render``'s key; an object's E changes ``simulate``'s
(and, through the input keys, everything downstream) but not ``lift``'s; a render
preset changes only ``settings.render``.
"""

from __future__ import annotations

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


def scene_params(scene: S.Scene) -> dict[str, Any]:
    """The engine parameter mapping of a validated scene (JSON-like values only)."""
    names = [o.name for o in scene.objects]
    geometry = {}
    for o in scene.objects:
        geometry[o.name] = {
            "shape": None if o.shape is None else {"kind": o.shape.kind, **o.shape.params()},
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
        else {"path": bg.splats, "sha256": file_sha256(bg.splats)},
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
        "settings": scene.settings,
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
    from cp4d_graph.scene.load import load_scene

    path = Path(path).resolve()
    scene = load_scene(path, defaults=dict(defaults or {}), overrides=dict(overrides or {}))
    return EngineScene(name=scene.name, params=scene_params(scene), root=path.parent, source=path)
