"""The guidance video V(theta, dGamma): the scene simulated with theta, rendered small.

Only the foreground objects are rendered (over a neutral grey), from the reference
camera at the preset's guidance resolution, at ``frames`` evenly spaced frames: what a
video model or a target clip judges is the objects' motion. Each call is an independent
simulation, so a batch of them runs in parallel (see fd.run_all).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

GREY = (0.5, 0.5, 0.5)


@dataclass
class Clip:
    rgb: np.ndarray  # (T, H, W, 3) float64 in [0, 1]
    alpha: np.ndarray  # (T, H, W)
    frames: np.ndarray  # simulated frame index of each video frame


def guidance_camera(reference: dict[str, Any], resolution: int):
    """The reference camera with its longer side at ``resolution`` pixels."""
    from cp4d_graph.splats import Camera, look_at

    w, h = float(reference["width"]), float(reference["height"])
    s = resolution / max(w, h)
    W, H = max(8, int(round(w * s))), max(8, int(round(h * s)))
    eye = np.asarray(reference["position"], float)
    V = look_at(eye, np.asarray(reference["look_at"], float), reference.get("up", (0, 1, 0)))
    return Camera.from_fov(reference["fov_deg"], W, H, V)


def frame_indices(n_frames: int, k: int) -> np.ndarray:
    return np.unique(np.round(np.linspace(0, n_frames - 1, min(k, n_frames))).astype(int))


def empty_compose(objects: list[str], sim, dGamma: np.ndarray | None = None):
    """A compose-like dataset with no background and per-object translation dGamma."""
    from nodes import background as B
    from nodes.compose import _first_finite

    k = len(objects)
    g = B.concat([])
    P = np.zeros((k, 3)) if dGamma is None else np.asarray(dGamma, float)
    return g.assign(
        similarity_scale=(("object",), np.ones(k)),
        similarity_translation=(("object", "xyz"), P),
        similarity_center=(("object", "xyz"), _first_finite(sim["com"].values)),
    ).assign_coords(object=list(objects))


def render_clip(lift, sim, objects, camera, frames, dGamma=None) -> Clip:
    from cp4d_graph.splats import render
    from nodes.render import FrameBuilder

    fb = FrameBuilder(lift, sim, empty_compose(objects, sim, dGamma), objects)
    rgb, alpha = [], []
    for f in frames:
        r = render(fb.frame(int(f)), camera, background=GREY, allow_empty=True, validate=False)
        rgb.append(r.rgb)
        alpha.append(r.alpha)
    return Clip(np.asarray(rgb, float), np.asarray(alpha, float), np.asarray(frames))


def simulate_scene(lift, sim_params: dict[str, Any], ctx=None):
    """The ``simulate`` node's function on in-memory inputs (no store, no key); ``ctx``
    (the calling node's) resolves the scene's relative asset paths."""
    from nodes.simulate import simulate

    out = simulate.fn(ctx, lift, **sim_params)
    return out.dataset() if hasattr(out, "dataset") else out
