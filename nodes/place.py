"""``place``: Stage III's scale S and position P of every foreground object, before simulation.

Paper Sec. "Automated 4D Scene Composition": G_f* = S G_f + P.  From the Stage I artifacts
(``segment``: M_f; ``depth``: D_bf; ``lift_background``: G_b in the physics frame with the
camera-to-physics transform and the ground plane; ``lift_foreground``: each object's G_f in
its canonical frame; ``composite_image``: I_bf and the reference camera):

1. P0 = Phi(D_bf[centroid(M_f)]) moved from the visible surface to the object's centre, S0
   from the frustum formula (``solvers.compose.init_placement``); objects that rest on
   something (``placement.rest_on.<name>``: "ground" | <object> | null, the plan's
   ``motion.rest_on`` copied there so that a motion edit leaves this node's key alone)
   are snapped onto it;
2. (S, P) = argmin ||Î_bf(P, S) - I_bf||² (+ the masked depth term), sequentially S then P
   (``settings.place.mode``), all objects together, occlusion by the rasterizer.

It runs *before* ``simulate``: placing a simulated trajectory would scale space but not time
(gravity S g).  The artifact holds S, P, S0, P0, the loss history, the re-rendered reference
view and G_f* in metric world units (the splat dataset with ``gaussian_object``); simulate
takes the placed geometry from :func:`placed_params`.  Ground truth (``stage1_truth``) is
never read here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from cp4d_graph.contract import Artifact, node, param
from solvers.errors import ConfigError

if TYPE_CHECKING:  # xarray is imported where used: `cp4d` startup stays light
    import xarray as xr

VERSION = "1"
SPLAT_KEYS = ("position", "scale", "rotation", "opacity", "color")


def _meta(ds: xr.Dataset) -> dict:
    """A Stage I artifact's meta (the engine stores it under attrs['cp4d']['meta'])."""
    cp = ds.attrs.get("cp4d", {})
    return dict(cp.get("meta", {})) if isinstance(cp, dict) else {}


def reference_camera(meta: dict) -> dict:
    """The reference camera {fx, fy, cx, cy, width, height, world_to_camera} of an artifact's
    meta (under 'camera' or 'reference_camera', or at the top level)."""
    for key in ("camera", "reference_camera"):
        if isinstance(meta.get(key), dict):
            meta = meta[key]
            break
    missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height") if k not in meta]
    if missing:
        raise ConfigError(
            f"place: composite_image's meta has no reference camera field(s) {missing}; Stage I "
            "must store OpenCV intrinsics {fx, fy, cx, cy, width, height} and world_to_camera"
        )
    cam = {k: meta[k] for k in ("fx", "fy", "cx", "cy", "width", "height")}
    cam["world_to_camera"] = np.asarray(meta.get("world_to_camera", np.eye(4)), dtype=np.float64)
    return cam


def ground_height(meta: dict) -> float | None:
    """The ground plane's height y of lift_background's meta ('ground': {height} or
    'ground_height'), None if it has none."""
    g = meta.get("ground", meta.get("ground_plane"))
    if isinstance(g, dict) and "height" in g:
        return float(g["height"])
    if isinstance(g, (int, float)):
        return float(g)
    return float(meta["ground_height"]) if "ground_height" in meta else None


def _splats(ds: xr.Dataset, sel=None) -> dict[str, np.ndarray]:
    return {k: (ds[k].values if sel is None else ds[k].values[sel]) for k in SPLAT_KEYS}


def foreground_objects(lift_fg: xr.Dataset, objects: list[str]) -> list[dict[str, np.ndarray]]:
    """Each object's canonical G_f from lift_foreground (``gaussian_object`` names, or
    indexes into its ``object`` coordinate)."""
    owner = lift_fg["gaussian_object"].values
    if owner.dtype.kind in "iu":
        names = (
            [str(n) for n in lift_fg["object"].values] if "object" in lift_fg.coords else objects
        )
        owner = np.array([names[i] for i in owner])
    owner = owner.astype(str)
    out = []
    for n in objects:
        sel = owner == n
        if not sel.any():
            raise ConfigError(f"place: lift_foreground has no Gaussians of object {n!r}")
        out.append(_splats(lift_fg, sel))
    return out


def supports_of(objects: list[str], rest_on: dict | None, ground: float | None) -> list:
    """Per object what it rests on (``rest_on[name]``: "ground", another object or None):
    the ground's height, that object's index, or None."""
    out: list[Any] = []
    for n in objects:
        on = (rest_on or {}).get(n)
        if on is None:
            out.append(None)
        elif on == "ground":
            if ground is None:
                raise ConfigError(
                    f"place: placement.rest_on.{n} = 'ground', but lift_background's meta has no ground plane"
                )
            out.append(ground)
        elif on in objects and on != n:
            out.append(objects.index(on))
        else:
            raise ConfigError(
                f"place: placement.rest_on.{n} = {on!r}: use 'ground', null or another object "
                f"({', '.join(o for o in objects if o != n)})"
            )
    return out


@node(
    "place",
    version=VERSION,
    params={
        "objects": "objects",
        "rest_on": param("placement.rest_on", default=None),
        "settings": "settings.place",
    },
    inputs={
        "segment": "segment",
        "depth": "depth",
        "lift_background": "lift_background",
        "lift_foreground": "lift_foreground",
        "composite_image": "composite_image",
    },
)
def place(
    ctx, segment, depth, lift_background, lift_foreground, composite_image, *, objects, rest_on,
    settings,
) -> Artifact:  # fmt: skip
    """Estimate S and P of every foreground object against I_bf (module docstring)."""
    import xarray as xr

    from solvers.compose import Settings, init_placement, optimise_placement, render_composite

    cam = reference_camera(_meta(composite_image))
    bg_meta = _meta(lift_background)
    T_cp = bg_meta.get("camera_to_physics")
    T_cp = None if T_cp is None else np.asarray(T_cp, dtype=np.float64)
    G_b = _splats(lift_background)
    G_f = foreground_objects(lift_foreground, objects)
    names = [str(n) for n in segment["object"].values]
    M_f = (
        np.stack([segment["M_f"].sel(object=n).values for n in objects])
        if set(objects) <= set(names)
        else None
    )
    if M_f is None:
        raise ConfigError(
            f"place: segment's masks are of {names}, the scene's objects are {objects}"
        )
    D_bf = depth["D_bf"].values
    I_bf = composite_image["I_bf"].values
    supports = supports_of(objects, rest_on, ground_height(bg_meta))
    # Where G_b leaves the view uncovered the rasterizer shows this colour (lift_background's
    # meta 'background_color', black by default).
    bg = tuple(float(x) for x in bg_meta.get("background_color", (0.0, 0.0, 0.0)))
    st = dict(settings or {})
    mode = st.pop("mode", "sequential")
    bounds = st.pop("bounds", "mask")
    for k in ("blur",):
        if k in st:
            st[k] = tuple(st[k])
    cfg = Settings(**st)
    S0, P0 = init_placement(G_f, M_f, D_bf, cam, T_cp, bounds=bounds, supports=supports)
    res = optimise_placement(G_b, G_f, I_bf, M_f, cam, S0, P0, mode=mode, D_bf=D_bf,
                             camera_to_physics=T_cp, supports=supports, settings=cfg, background=bg)  # fmt: skip
    rgb, alpha, dep, vis = render_composite(G_b, G_f, res.S, res.P, cam, T_cp, background=bg)
    placed = [
        {**g, "position": s * g["position"] + p, "scale": s * g["scale"]}
        for g, s, p in zip(G_f, res.S, res.P)
    ]
    owner = np.concatenate([np.full(len(g["position"]), j) for j, g in enumerate(placed)])
    mse = float(np.mean((rgb - I_bf) ** 2))
    ds = xr.Dataset(
        {
            "S": (
                ("object",),
                res.S,
                {"units": "m", "long_name": "scale (canonical extent 1 -> metres)"},
            ),
            "P": (
                ("object", "xyz"),
                res.P,
                {"units": "m", "long_name": "centre in the physics frame"},
            ),
            "S0": (("object",), res.S0, {"units": "m"}),
            "P0": (("object", "xyz"), res.P0, {"units": "m"}),
            "loss": (("iteration",), res.loss),
            "loss_stage": (("iteration",), res.stage),
            "reference_rgb": (("y", "x", "rgb"), rgb.astype(np.float32)),
            "reference_alpha": (("y", "x"), alpha.astype(np.float32)),
            "reference_depth": (("y", "x"), dep.astype(np.float32), {"units": "m"}),
            "reference_visibility": (("object", "y", "x"), vis.astype(np.float32)),
            **{
                k: (
                    ("gaussian",) + (() if k == "opacity" else (_dim(k),)),
                    np.concatenate([g[k] for g in placed]),
                )
                for k in SPLAT_KEYS
            },  # fmt: skip
            "gaussian_object": (("gaussian",), owner.astype(np.int32)),
        },
        coords={
            "object": list(objects),
            "xyz": ["x", "y", "z"],
            "quat": ["w", "x", "y", "z"],
            "rgb": ["r", "g", "b"],
        },  # fmt: skip
    )
    ds["position"].attrs["units"] = "m"
    ds["scale"].attrs["units"] = "m"
    meta = {
        "mode": mode,
        "bounds": bounds,
        "stages": res.stages,
        "iterations": res.iterations,
        "reference_psnr_db": float(-10 * np.log10(max(mse, 1e-12))),
        "camera_to_physics": None if T_cp is None else T_cp.tolist(),
        "supports": [s if s is None or isinstance(s, (int, float)) else "points" for s in supports],
        "frame": "physics (y up, metres); G_f* = S G_f + P",
    }
    return Artifact(ds, meta=meta)


def _dim(k: str) -> str:
    return {"position": "xyz", "scale": "xyz", "rotation": "quat", "color": "rgb"}[k]


def placed_params(geometry: dict, initial: dict, objects: list[str], S, P) -> tuple[dict, dict]:
    """The ``geometry`` and ``initial`` parameter mappings that simulate reads, for objects
    placed at (S, P): each shape scaled by S about its model origin (``scaled``), the origin
    at P.  The same placement a scene file's explicit ``similarity`` gets from the loader
    (``SceneObject.placed``), here from estimated values."""
    from cp4d_graph.scene.shapes import scaled
    from nodes.shapes import shape_from_params

    geo, ini = dict(geometry), dict(initial)
    for j, n in enumerate(objects):
        g = dict(geo[n])
        if g.get("shape") is not None:
            sh = scaled(shape_from_params(g["shape"]), float(S[j]))
            g["shape"] = {"kind": sh.kind, **sh.params()}
        geo[n] = g
        ini[n] = {**ini[n], "position": [float(x) for x in P[j]]}
    return geo, ini
