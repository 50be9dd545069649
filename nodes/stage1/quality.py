"""Stage I quality against the procedural generator's ground truth (``stage1_truth``).

Metrics only: this module reads the truth; no node of the pipeline imports it.

- segmentation IoU per object (M_f vs the truth's coverage alpha > 0.5, front-most object);
- depth AbsRel = mean |D - D*| / D* and delta < 1.25 = fraction with max(D/D*, D*/D) < 1.25,
  over the objects' pixels and over every pixel nearer than the sky;
- the lifted foreground's Chamfer distance to the true surface after the best similarity
  (ICP with scale), in units of the object's largest extent;
- the background re-render PSNR: G_b rendered at the reference camera against I_b, and at
  azimuths of +-30 degrees about the look-at point against the generator's own render of
  the true background from there.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import xarray as xr

from backends.t2i import SKY_RADIUS, render_background
from nodes.stage1.common import artifact_meta, camera_from_meta
from nodes.stage1.lift_background import render_rgb
from solvers.lifting import chamfer_after_similarity


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2))
    return float("inf") if mse == 0 else 10.0 * np.log10(1.0 / mse)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a) > 0, np.asarray(b) > 0
    u = (a | b).sum()
    return 1.0 if u == 0 else float((a & b).sum() / u)


def depth_errors(D: np.ndarray, D_true: np.ndarray, where: np.ndarray) -> tuple[float, float]:
    """(AbsRel, delta < 1.25) over the pixels ``where``."""
    d, t = np.asarray(D, np.float64)[where], np.asarray(D_true, np.float64)[where]
    if d.size == 0:
        return float("nan"), float("nan")
    return float(np.mean(np.abs(d - t) / t)), float(np.mean(np.maximum(d / t, t / d) < 1.25))


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def orbit_camera(cam, target: np.ndarray, degrees: float):
    """The camera turned by ``degrees`` of azimuth about the vertical through ``target``."""
    R = _rot_y(np.radians(degrees))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = target - R @ target
    return cam.with_pose(cam.world_to_camera @ np.linalg.inv(T))


def background_psnr(G_b: xr.Dataset, I_b: np.ndarray, background: Mapping,
                    world_target: np.ndarray, degrees=(-30.0, 30.0)) -> dict:  # fmt: skip
    """PSNR of G_b re-rendered at the reference view and at the orbit azimuths."""
    meta = artifact_meta(G_b)
    cam_p, target_p = camera_from_meta(meta["camera_physics"])
    T = np.asarray(meta["world_to_physics"])
    out = {"ref": psnr(render_rgb(G_b, cam_p).rgb, I_b)}
    for deg in degrees:
        cp = orbit_camera(cam_p, target_p, deg)
        truth = render_background(background, cp.with_pose(cp.world_to_camera @ T), world_target)
        out[f"{deg:+.0f}"] = psnr(render_rgb(G_b, cp).rgb, truth.rgb)
    return out


def scene_quality(arts: Mapping[str, xr.Dataset], background: Mapping) -> dict:
    """All Stage I numbers of one built scene (its opened artifacts, ``open_scene``)."""
    truth = arts["stage1_truth"]
    seg = arts["segment"]
    names = [str(v) for v in seg["object"].values]
    tnames = [str(v) for v in truth["object"].values]
    M, Mt = seg["M_f"].values, truth["mask"].values
    ious = {n: iou(M[k], Mt[tnames.index(n)]) for k, n in enumerate(names)}
    D, Dt = arts["depth"]["D_bf"].values, truth["depth"].values
    obj = Mt.max(axis=0) > 0
    near = Dt < 0.99 * SKY_RADIUS
    absrel_o, delta_o = depth_errors(D, Dt, obj)
    absrel_a, delta_a = depth_errors(D, Dt, near)
    G_f = arts["lift_foreground"]
    chamfer = {}
    for k, n in enumerate(names):
        pred = G_f["position"].values[G_f["gaussian_object"].values == k]
        j = tnames.index(n)
        true = truth["surface"].values[j] @ _rot_y(float(truth["yaw"].values[j])).T
        chamfer[n] = chamfer_after_similarity(pred, true)
    cam, target = camera_from_meta(artifact_meta(arts["background_image"])["camera"])
    bg = background_psnr(arts["lift_background"], arts["background_image"]["I_b"].values,
                         background, target)  # fmt: skip
    return {
        "iou": ious,
        "depth_objects": (absrel_o, delta_o),
        "depth_all": (absrel_a, delta_a),
        "chamfer": chamfer,
        "psnr": bg,
    }
