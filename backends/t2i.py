"""F_t2i: text (the background sub-prompt T_b) -> the background image I_b.

Backends (registry ``T2I``, ``make_t2i(settings)``):

- ``procedural`` (the offline default; not a diffusion model): the plan's background
  descriptors become a 3D background (a textured ground or table surface; a room, a back
  wall, or an open sky; a sun direction, colour and ambient level), ray-cast analytically
  at the reference camera, 2x2 supersampled, with Lambertian + ambient shading. It is an
  RGB-D generator: it returns I_b *and* its exact camera-z depth D_b, and a label map
  (ground, wall, sky) that only the ground-truth record keeps.
- ``qwen-image``: diffusers ``QwenImagePipeline`` from a local ``save_pretrained`` folder.
- ``sd``: diffusers ``StableDiffusionPipeline`` / ``StableDiffusionXLPipeline``
  (``xl: true``) from a local folder.

Images are float32 in [0, 1], (H, W, 3); depth is float32 camera z in metres.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from cp4d_graph.splats.cameras import Camera
from nodes.background import _hash01, texture_color, value_noise
from solvers.errors import ConfigError

SURFACES = ("wood", "grass", "concrete", "tiles", "sand", "snow", "carpet", "water_edge",
            "plain")  # fmt: skip
SURROUNDINGS = ("room", "walls", "open_sky")
SKY_RADIUS = 30.0  # m: the sky dome around the look-at point (its depth in D_b)
ROOM_HALF_WIDTH = 1.8  # m
WALL_HEIGHT = 2.4  # m
LABEL_GROUND, LABEL_WALL, LABEL_SKY = 0, 1, 2

# Colour words the background descriptors may carry (walls, carpet and plain surfaces).
COLOUR_WORDS = {
    "white": (0.9, 0.9, 0.88), "grey": (0.55, 0.55, 0.55), "gray": (0.55, 0.55, 0.55),
    "beige": (0.85, 0.78, 0.64), "blue": (0.3, 0.42, 0.7), "green": (0.35, 0.55, 0.35),
    "red": (0.7, 0.25, 0.2), "yellow": (0.85, 0.75, 0.35), "brown": (0.5, 0.35, 0.22),
    "black": (0.12, 0.12, 0.12), "pink": (0.85, 0.6, 0.65), "orange": (0.85, 0.5, 0.2),
}  # fmt: skip


@dataclass(frozen=True)
class ImageResult:
    """I (H, W, 3) float32 in [0, 1]; depth (H, W) float32 metres or None (not RGB-D)."""

    rgb: np.ndarray
    depth: np.ndarray | None = None
    labels: np.ndarray | None = None  # procedural only: ground / wall / sky per pixel (truth)


def _words_colour(words, default) -> np.ndarray:
    for w in words or ():
        if str(w).lower() in COLOUR_WORDS:
            return np.asarray(COLOUR_WORDS[str(w).lower()])
    return np.asarray(default, dtype=np.float64)


def surface_albedo(surface: str, x: np.ndarray, z: np.ndarray, words=(), shore=None) -> np.ndarray:
    """Unshaded albedo (N, 3) of a ground surface at world (x, z).

    ``shore`` = (point (x, z), direction (x, z)): for ``water_edge``, sand before the line
    through the point, water beyond it along the direction."""
    if surface in ("wood", "grass", "concrete", "sand"):
        return texture_color(surface, x, z, (0.7, 0.7, 0.7))
    if surface == "tiles":
        return texture_color("tiles", x, z, _words_colour(words, (0.82, 0.8, 0.76)))
    if surface == "plain":
        return texture_color("plain", x, z, _words_colour(words, (0.6, 0.6, 0.6)))
    if surface == "snow":
        g = 0.93 + 0.04 * value_noise(x, z, 4.0, 7) + 0.03 * value_noise(x, z, 20.0, 8)
        return np.array([0.92, 0.95, 1.0]) * g[:, None]
    if surface == "carpet":
        base = _words_colour(words, (0.55, 0.25, 0.22))
        fibre = 0.85 + 0.15 * _hash01(np.floor(x / 0.006), np.floor(z / 0.006), 9)
        band = 0.92 + 0.08 * np.sign(np.sin(x * 2 * np.pi / 0.25))
        return base * (fibre * band)[:, None]
    if surface == "water_edge":
        sand = texture_color("sand", x, z, (0.7, 0.7, 0.7))
        (px, pz), (dx, dz) = shore if shore is not None else ((0.0, 0.0), (0.0, -1.0))
        s = (x - px) * dx + (z - pz) * dz + 0.05 * np.sin(3.0 * (x * dz - z * dx))
        wave = 0.9 + 0.1 * np.sin(40.0 * s + 4.0 * value_noise(x, z, 2.0, 10))
        water = np.array([0.16, 0.38, 0.5]) * wave[:, None]
        wet = np.clip(s / 0.15, 0.0, 1.0)[:, None]  # a darker wet band on the sand side
        sand = sand * (1.0 - 0.25 * np.clip(1 + s / 0.3, 0, 1)[:, None] * (1 - wet))
        return np.where((s > 0)[:, None], water, sand)
    raise ConfigError(
        f"unknown background surface {surface!r} (plan.background.surface); choose one of "
        f"{', '.join(SURFACES)}"
    )


def _lighting(background: Mapping) -> tuple[np.ndarray, np.ndarray, float]:
    light = dict(background.get("lighting") or {})
    d = np.asarray(light.get("direction", (0.3, 0.85, 0.4)), dtype=np.float64)
    if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) < 1e-9:
        raise ConfigError(
            f"plan.background.lighting.direction must be a non-zero 3-vector, got {d.tolist()}"
        )
    col = np.asarray(light.get("color", (1.0, 1.0, 1.0)), dtype=np.float64)
    amb = float(light.get("ambient", 0.35))
    if not 0.0 <= amb <= 1.0:
        raise ConfigError(f"plan.background.lighting.ambient must be in [0, 1], got {amb}")
    return d / np.linalg.norm(d), col, amb


def shade(albedo: np.ndarray, normals: np.ndarray, background: Mapping) -> np.ndarray:
    """Lambertian + ambient shading of albedos (N, 3) with unit normals (N, 3) under the
    plan's light: c = albedo * colour * (ambient + (1 - ambient) max(n . l, 0))."""
    l, col, amb = _lighting(background)
    k = amb + (1.0 - amb) * np.clip(normals @ l, 0.0, None)
    return np.clip(albedo * col[None, :] * k[:, None], 0.0, 1.0)


def _horizontal_frame(camera: Camera, target) -> tuple[np.ndarray, np.ndarray]:
    """Unit horizontal forward and right vectors of the camera's view (world y up)."""
    fwd = np.asarray(target, dtype=np.float64) - camera.position
    f = np.array([fwd[0], 0.0, fwd[2]])
    if np.linalg.norm(f) < 1e-9:  # looking straight down: use the image's up direction
        f = -camera.world_to_camera[1, :3].copy()
        f[1] = 0.0
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 1.0, 0.0])
    return f, r / np.linalg.norm(r)


def cast_background(
    background: Mapping, camera: Camera, target, uv: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray-cast the procedural background through pixel coordinates uv (N, 2).

    Returns (colour (N, 3), camera-z depth (N,), label (N,))."""
    surface = str(background.get("surface", "wood"))
    surroundings = str(background.get("surroundings", "open_sky"))
    if surroundings not in SURROUNDINGS:
        raise ConfigError(
            f"unknown plan.background.surroundings {surroundings!r}; choose one of "
            f"{', '.join(SURROUNDINGS)}"
        )
    words = background.get("words") or ()
    R = camera.world_to_camera[:3, :3]
    o = camera.position
    dc = np.stack([(uv[:, 0] - camera.cx) / camera.fx, (uv[:, 1] - camera.cy) / camera.fy,
                   np.ones(len(uv))], axis=1)  # fmt: skip
    d = dc @ R  # world ray directions with camera-z component 1: t is camera z
    target = np.asarray(target, dtype=np.float64)
    f, r = _horizontal_frame(camera, target)
    n = len(uv)
    t_best = np.full(n, np.inf)
    label = np.full(n, LABEL_SKY)
    normal = np.zeros((n, 3))

    def hit(t, ok, lab, nrm):
        ok = ok & (t > 1e-6) & (t < t_best)
        t_best[ok] = t[ok]
        label[ok] = lab
        normal[ok] = nrm

    with np.errstate(divide="ignore", invalid="ignore"):
        tg = -o[1] / d[:, 1]
        hit(tg, d[:, 1] < 0, LABEL_GROUND, (0.0, 1.0, 0.0))
        if surroundings in ("room", "walls"):
            back = 1.6  # metres behind the target
            plane_d = target @ f + back
            tw = (plane_d - o @ f) / (d @ f)
            p = o + tw[:, None] * d
            ok = (p[:, 1] >= 0) & (p[:, 1] <= WALL_HEIGHT)
            if surroundings == "room":
                ok &= np.abs((p - target) @ r) <= ROOM_HALF_WIDTH
            hit(tw, ok, LABEL_WALL, -f)
            if surroundings == "room":
                for side in (-1.0, 1.0):
                    pd = target @ r + side * ROOM_HALF_WIDTH
                    ts = (pd - o @ r) / (d @ r)
                    p = o + ts[:, None] * d
                    ok = (p[:, 1] >= 0) & (p[:, 1] <= WALL_HEIGHT) & ((p - target) @ f <= back)
                    hit(ts, ok, LABEL_WALL, -side * r)
                tc = (WALL_HEIGHT - o[1]) / d[:, 1]
                p = o + tc[:, None] * d
                ok = (np.abs((p - target) @ r) <= ROOM_HALF_WIDTH) & ((p - target) @ f <= back)
                hit(tc, ok & (d[:, 1] > 0), LABEL_WALL, (0.0, -1.0, 0.0))
        # The sky dome: |o + t d - target| = SKY_RADIUS (o inside it).
        oc = o - target
        a = (d * d).sum(1)
        b = 2.0 * d @ oc
        c = oc @ oc - SKY_RADIUS**2
        ts = (-b + np.sqrt(b * b - 4 * a * c)) / (2 * a)
        sky = ~np.isfinite(t_best)
        t_best[sky] = ts[sky]
        # The ground reaches to the sky dome, no farther (a finite world, finite depth).
        far = (label == LABEL_GROUND) & (t_best > ts)
        label[far] = LABEL_SKY
        t_best[far] = ts[far]
    p = o + t_best[:, None] * d
    col = np.zeros((n, 3))
    g = label == LABEL_GROUND
    shore = (target[[0, 2]] + 0.6 * f[[0, 2]], f[[0, 2]])
    col[g] = shade(surface_albedo(surface, p[g, 0], p[g, 2], words, shore), normal[g], background)
    w = label == LABEL_WALL
    if w.any():
        base = _words_colour(words if surface not in ("carpet", "tiles", "plain") else (),
                             (0.86, 0.83, 0.77))  # fmt: skip
        tex = 0.94 + 0.06 * value_noise(p[w] @ r, p[w, 1], 6.0, 11)
        col[w] = shade(base[None, :] * tex[:, None], normal[w], background)
    s = label == LABEL_SKY
    if s.any():
        _, light, _ = _lighting(background)
        elev = np.clip(d[s, 1] / np.linalg.norm(d[s], axis=1), 0.0, 1.0) ** 0.6
        horizon, zenith = np.array([0.86, 0.9, 0.95]), np.array([0.38, 0.58, 0.88])
        col[s] = np.clip(((1 - elev)[:, None] * horizon + elev[:, None] * zenith) * light, 0, 1)
    return col, t_best, label


def pixel_grid(width: int, height: int, supersample: int = 1) -> np.ndarray:
    """Pixel coordinates (H*W*s*s, 2) of s x s sub-pixel samples, pixel-major (row, col)."""
    s = int(supersample)
    off = (np.arange(s) + 0.5) / s - 0.5
    j, i = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    ou, ov = np.meshgrid(off, off)
    u = j[:, :, None] + ou.reshape(1, 1, -1)
    v = i[:, :, None] + ov.reshape(1, 1, -1)
    return np.stack([u.reshape(-1), v.reshape(-1)], axis=1)


def render_background(
    background: Mapping, camera: Camera, target, supersample: int = 2
) -> ImageResult:
    """I_b (supersampled colour), D_b (camera z through each pixel centre) and labels."""
    W, H, s = int(camera.width), int(camera.height), int(supersample)
    col, _, _ = cast_background(background, camera, target, pixel_grid(W, H, s))
    rgb = col.reshape(H, W, s * s, 3).mean(axis=2)
    _, depth, label = cast_background(background, camera, target, pixel_grid(W, H, 1))
    return ImageResult(rgb.astype(np.float32), depth.reshape(H, W).astype(np.float32),
                       label.reshape(H, W).astype(np.uint8))  # fmt: skip


class ProceduralT2I:
    """The offline RGB-D default: a 3D procedural background from the plan's descriptors."""

    name = "procedural"
    rgbd = True

    def __init__(self, supersample: int = 2) -> None:
        if int(supersample) < 1:
            raise ConfigError(f"t2i procedural: supersample must be >= 1, got {supersample}")
        self.supersample = int(supersample)

    def generate(
        self, prompt: str, *, background: Mapping, camera: Camera, target, seed: int = 0
    ) -> ImageResult:
        # The procedural world is a deterministic function of the descriptors; the seed is
        # not needed (textures are hashed from world coordinates).
        return render_background(background, camera, target, self.supersample)


class DiffusersT2I:
    """A diffusers text-to-image pipeline loaded from a local directory (no download)."""

    rgbd = False

    def __init__(self, pipeline_class: str, path, name: str, steps: int = 30,
                 guidance_scale: float = 4.0, dtype: str = "float32", device: str = "cpu",
                 **call_kw) -> None:  # fmt: skip
        import diffusers
        import torch

        from backends.weights import weights_dir

        root = weights_dir(path, name, required=("model_index.json",))
        cls = getattr(diffusers, pipeline_class)
        try:
            self.pipe = cls.from_pretrained(str(root), dtype=getattr(torch, dtype),
                                            use_safetensors=True, local_files_only=True)  # fmt: skip
        except (OSError, ValueError) as exc:
            raise ConfigError(
                f"backend {name!r}: cannot load weights from {str(root)!r}: {exc}"
            ) from exc
        self.pipe.to(device)
        self.pipe.set_progress_bar_config(disable=True)
        self.name, self.steps, self.guidance_scale = name, int(steps), float(guidance_scale)
        self.device, self.call_kw = device, call_kw

    def _generator(self, seed: int):
        import torch

        return torch.Generator(device="cpu").manual_seed(int(seed) % 2**63)

    def generate(self, prompt: str, *, camera: Camera, seed: int = 0, **_ignored) -> ImageResult:
        out = self.pipe(prompt=prompt, width=int(camera.width), height=int(camera.height),
                        num_inference_steps=self.steps, generator=self._generator(seed),
                        output_type="np", **self._guidance(), **self.call_kw)  # fmt: skip
        rgb = np.asarray(out.images[0], dtype=np.float32)
        return ImageResult(np.clip(rgb, 0.0, 1.0))

    def _guidance(self) -> dict:
        if "Qwen" in type(self.pipe).__name__:
            return {"true_cfg_scale": self.guidance_scale}
        return {"guidance_scale": self.guidance_scale}


def _qwen(path=None, **kw) -> DiffusersT2I:
    return DiffusersT2I("QwenImagePipeline", path, "qwen-image", **kw)


def _sd(path=None, xl: bool = False, **kw) -> DiffusersT2I:
    cls = "StableDiffusionXLPipeline" if xl else "StableDiffusionPipeline"
    return DiffusersT2I(cls, path, "sdxl" if xl else "sd", **kw)


T2I: dict[str, Callable[..., object]] = {
    "procedural": ProceduralT2I,
    "qwen-image": _qwen,
    "sd": _sd,
}


def make_t2i(settings: Mapping | None):
    """A t2i backend from its settings ``{name, path?, ...}`` (None: the procedural default)."""
    settings = dict(settings or {"name": "procedural"})
    name = settings.pop("name", "procedural")
    if name not in T2I:
        raise ConfigError(f"unknown t2i backend {name!r} (backends.t2i.name); one of {sorted(T2I)}")
    return T2I[name](**settings)
