"""F_depth: I_bf -> D_bf, camera-z depth in metres (H, W) float32.

Backends (registry ``DEPTH``, ``make_depth(settings)``):

- ``generator``: the image backend's own depth, where it is RGB-D (the procedural one):
  copied, nothing estimated.
- ``metrology`` (the default for images without depth): single-view metrology. The ground
  plane y = 0 follows from the camera's height and pitch (its pose), so every pixel whose
  ray meets the ground gets that ray's depth; rays above the horizon get the far depth
  (``far``). Each object stands on the ground where its mask is lowest: its pixels lie on
  the vertical plane through that contact point, facing the camera. An object whose
  lowest pixels touch another object's mask stands on that object's plane instead.
- ``depth-anything``: transformers ``DepthAnythingForDepthEstimation`` from a local
  folder. ``metric: true`` reads its output as metres; otherwise it is relative inverse
  depth, and a scale and shift are fitted (least squares on 1/z) to the metrology ground
  plane's inverse depth over the ground pixels (outside every mask, below the horizon).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from cp4d_graph.splats.cameras import Camera
from solvers.errors import ConfigError


def _rays(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Camera centre (3,) and world ray directions (H, W, 3) scaled to unit camera z."""
    H, W = int(camera.height), int(camera.width)
    j, i = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    dc = np.stack([(j - camera.cx) / camera.fx, (i - camera.cy) / camera.fy, np.ones_like(j)], -1)
    return camera.position, dc @ camera.world_to_camera[:3, :3]


def ground_depth(camera: Camera, ground_y: float = 0.0, far: float = 30.0) -> np.ndarray:
    """Camera-z depth of the plane y = ground_y through each pixel (``far`` above the horizon)."""
    o, d = _rays(camera)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ground_y - o[1]) / d[..., 1]
    return np.where((d[..., 1] < 0) & (t > 0) & (t < far), t, far)


def metrology_depth(camera: Camera, masks: np.ndarray, ground_y: float = 0.0,
                    far: float = 30.0) -> np.ndarray:  # fmt: skip
    """Single-view metrology (see the module docstring); masks (K, H, W)."""
    o, d = _rays(camera)
    D = ground_depth(camera, ground_y, far)
    masks = np.asarray(masks) > 0
    planes: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # object -> (point, normal)
    fwd = camera.world_to_camera[2, :3].copy()
    fwd[1] = 0.0
    nrm = fwd / max(np.linalg.norm(fwd), 1e-9)
    below = {}
    for k, m in enumerate(masks):
        if not m.any():
            continue
        rows = np.nonzero(m.any(axis=1))[0]
        bottom = rows.max()
        cols = np.nonzero(m[bottom])[0]
        below[k] = (bottom, int(np.median(cols)))
        # Which other mask lies right under this one's lowest pixels (it stands on it)?
        # Its lower outline: mask pixels with no mask below them, in the lowest 20% of rows.
        low = m & ~np.roll(m, -1, axis=0)
        low[: bottom - max(1, int(0.2 * (bottom - rows.min()))), :] = False
        under = np.zeros_like(m)
        for dy in (1, 2, 3):
            under |= np.roll(low, dy, axis=0)
        under &= ~m
        others = [j for j in range(len(masks)) if j != k and (masks[j] & under).sum() >= 3]
        below[k] = (*below[k], others[0] if others else None)
    for _ in range(len(masks) + 1):  # supports first, then what stands on them
        for k, (row, col, sup) in below.items():
            if k in planes:
                continue
            if sup is None:
                p = o + D[row, col] * d[row, col]
            elif sup in planes:
                pp, pn = planes[sup]
                t = ((pp - o) @ pn) / (d[row, col] @ pn)
                p = o + t * d[row, col]
            else:
                continue
            planes[k] = (p, nrm)
    for k, (p, n) in planes.items():
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((p - o) @ n) / (d @ n)
        D = np.where(masks[k] & (t > 0), t, D)
    return D.astype(np.float32)


class GeneratorDepth:
    """The RGB-D image backend's own depth."""

    name = "generator"

    def estimate(self, image: np.ndarray, *, depth=None, **_ignored) -> np.ndarray:
        if depth is None:
            raise ConfigError(
                "depth generator: the image backend gave no depth (it is not RGB-D); use "
                "backends.depth.name: metrology or depth-anything"
            )
        return np.asarray(depth, np.float32)


class MetrologyDepth:
    name = "metrology"

    def __init__(self, far: float = 30.0) -> None:
        self.far = float(far)

    def estimate(self, image: np.ndarray, *, camera: Camera, masks: np.ndarray,
                 **_ignored) -> np.ndarray:  # fmt: skip
        return metrology_depth(camera, masks, far=self.far)


class DepthAnythingDepth:
    """Depth Anything (transformers) from a local folder; metric, or relative inverse depth
    with scale and shift fitted to the metrology ground plane (module docstring)."""

    name = "depth-anything"

    def __init__(self, path=None, metric: bool | None = None, far: float = 30.0) -> None:
        from transformers import AutoImageProcessor, DepthAnythingForDepthEstimation

        from backends.weights import weights_dir

        root = weights_dir(path, "depth-anything", required=("config.json",))
        try:
            self.model = DepthAnythingForDepthEstimation.from_pretrained(
                str(root), use_safetensors=True, local_files_only=True).eval()  # fmt: skip
            self.processor = AutoImageProcessor.from_pretrained(str(root), local_files_only=True)
        except (OSError, ValueError) as exc:
            raise ConfigError(
                f"backend 'depth-anything': cannot load weights from {str(root)!r}: {exc}"
            ) from exc
        kind = getattr(self.model.config, "depth_estimation_type", "relative")
        self.metric = (kind == "metric") if metric is None else bool(metric)
        self.far = float(far)

    def predict(self, image: np.ndarray) -> np.ndarray:
        """The network's raw output resized to the image (metres, or relative disparity)."""
        import torch

        H, W = image.shape[:2]
        u8 = (np.clip(image, 0, 1) * 255 + 0.5).astype(np.uint8)
        inputs = self.processor(images=u8, return_tensors="pt")
        with torch.no_grad():
            pred = self.model(**inputs).predicted_depth
        pred = torch.nn.functional.interpolate(pred[:, None], size=(H, W), mode="bilinear",
                                               align_corners=False)  # fmt: skip
        return pred[0, 0].numpy().astype(np.float64)

    def estimate(self, image: np.ndarray, *, camera: Camera, masks: np.ndarray,
                 **_ignored) -> np.ndarray:  # fmt: skip
        raw = self.predict(image)
        if self.metric:
            return np.clip(raw, 1e-3, self.far).astype(np.float32)
        return fit_to_ground(raw, camera, masks, self.far)


def fit_to_ground(rel: np.ndarray, camera: Camera, masks: np.ndarray, far: float = 30.0):
    """Relative disparity -> metres: 1/z = a rel + b, least squares over the ground pixels
    (below the horizon, outside every mask) against the metrology ground plane."""
    Dg = ground_depth(camera, far=far)
    ground = (Dg < far) & (np.asarray(masks).max(axis=0) == 0 if len(masks) else True)
    if ground.sum() < 10:
        raise ConfigError("depth-anything: fewer than 10 ground pixels to fit scale and shift")
    A = np.stack([rel[ground], np.ones(int(ground.sum()))], axis=1)
    (a, b), *_ = np.linalg.lstsq(A, 1.0 / Dg[ground], rcond=None)
    disp = np.clip(a * rel + b, 1.0 / far, None)
    return (1.0 / disp).astype(np.float32)


DEPTH: dict[str, Callable[..., object]] = {
    "generator": GeneratorDepth,
    "metrology": MetrologyDepth,
    "depth-anything": DepthAnythingDepth,
}


def make_depth(settings: Mapping | None):
    """A depth backend from ``{name, path?, ...}`` (None: ``generator``)."""
    settings = dict(settings or {"name": "generator"})
    name = settings.pop("name", "generator")
    if name not in DEPTH:
        raise ConfigError(
            f"unknown depth backend {name!r} (backends.depth.name); one of {sorted(DEPTH)}"
        )
    return DEPTH[name](**settings)
