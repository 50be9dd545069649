"""F_edit: (I_b, the foreground sub-prompt T_f) -> the composite I_bf.

Backends (registry ``EDIT``, ``make_edit(settings)``):

- ``procedural`` (the offline default; not a diffusion model): the plan's objects are built
  from the template library (``solvers/templates.py``), shaped (``dims_m`` or ``size_m``
  with the template's proportions) and coloured (``color``) from the plan, laid out on the
  ground in plan order from left to right (an object stands where its motion starts: on
  the ground, on what it rests on, or, when it falls or is thrown ``onto``/``into``
  another object, at rest on that object: ``support_of``), turned by a seeded yaw, shaded (Lambertian +
  ambient from the template's smooth normals, under the plan's light) and rendered as
  surface Gaussians with the project's Numba rasterizer and composited over I_b as opaque
  solids (``opaque_coverage``). It returns I_bf, D_bf, and the ground-truth record (masks,
  depth, poses, surface samples; per plan object, instances united) for metrics only.
- ``qwen-image-edit``: diffusers ``QwenImageEditPipeline`` from a local folder.
- ``instruct-pix2pix``: diffusers ``StableDiffusionInstructPix2PixPipeline`` from a local folder.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from backends.t2i import _horizontal_frame, shade
from cp4d_graph.splats.cameras import Camera
from solvers.errors import ConfigError
from solvers.templates import sample_template, template_dims

# Templates whose look does not change under a turn about y: no yaw is drawn for them.
ROUND = {"sphere", "cylinder", "capsule", "cone", "torus", "bottle", "bowl"}
STACKING = ("onto", "into")


@dataclass
class EditResult:
    """I_bf (H, W, 3) float32; depth (H, W) float32 or None; truth: the generator's record."""

    rgb: np.ndarray
    depth: np.ndarray | None = None
    truth: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Placed:
    """One object of the procedural composite, in the world frame (y up, ground y = 0)."""

    name: str
    template: str
    dims: np.ndarray  # extents (x, y, z) in the object's frame, m
    color: np.ndarray
    position: np.ndarray  # bounding-box centre, m
    yaw: float  # rad about +y
    instance: int = 0  # which copy of a plan object with count > 1


def instance_count(objects: Mapping, name: str) -> int:
    """How many copies of plan object ``name`` the image shows: its ``count``, unless the
    plan already names every instance (nodes/plan turns "two balls" into ``ball_1`` and
    ``ball_2``, each with ``count: 2`` and one ``group``): then one each."""
    obj = objects[name]
    count = max(1, int(obj.get("count") or 1))
    group = obj.get("group")
    if group is None:
        return count
    named = sum(1 for o in objects.values() if o.get("group") == group)
    return max(1, round(count / max(named, 1)))


def drop_height(obj: Mapping) -> float:
    """The plan's ``motion.height_m`` (bottom above its support), 0 when unset."""
    h = (obj.get("motion") or {}).get("height_m")
    return max(0.0, float(h)) if h is not None else 0.0


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def support_of(name: str, objects: Mapping) -> str | None:
    """What plan object ``name`` stands on in the composite (None: the ground).

    Stage I draws every object at rest where its motion starts: an object whose motion
    starts on the ground (``motion.rest_on: ground``: it slides, rolls or is pushed *into*
    something) stands on the ground; one that rests on another object (``rest_on: <object>``)
    on that object; one that starts in the air (``rest_on`` unset: it falls, drops or is
    thrown ``onto``/``into`` a target) is drawn at rest on that target, its drop height being
    the start offset. The one rule of the generator, the segmenter's layout prior and
    ``place``'s supports (``nodes.plan.layout.image_support``)."""
    obj = objects[name]
    rest = (obj.get("motion") or {}).get("rest_on")
    if rest == "ground":
        return None
    if rest is not None and rest != name:
        return str(rest)
    rel = obj.get("relation") or {}
    if rel.get("type") in STACKING and rel.get("target") and rel["target"] != name:
        return str(rel["target"])
    return None


def layout(objects: Mapping, camera: Camera, target, seed: int) -> list[Placed]:
    """Where the procedural generator puts the plan's objects (see the module docstring):
    every instance (``instance_count``) side by side, each object's bottom at its
    ``motion.height_m`` above the ground or its support's top (a drop starts in the air)."""
    rng = np.random.default_rng(seed)
    f, r = _horizontal_frame(camera, target)
    target = np.asarray(target, dtype=np.float64)
    shaped = {}
    for name, obj in objects.items():
        tpl = str(obj.get("template", "sphere"))
        dims = template_dims(tpl, obj.get("size_m"), obj.get("dims_m"))
        yaws = [0.0 if tpl in ROUND else float(rng.uniform(-0.6, 0.6))
                for _ in range(instance_count(objects, name))]  # fmt: skip
        col = np.asarray(obj.get("color", (0.7, 0.7, 0.7)), dtype=np.float64)
        if col.shape != (3,) or not ((col >= 0) & (col <= 1)).all():
            raise ConfigError(f"plan.objects.{name}.color must be 3 numbers in [0, 1], got {col}")
        shaped[name] = (tpl, dims, yaws, col)
    for name in objects:
        sup = support_of(name, objects)
        if sup is not None and sup not in objects:
            raise ConfigError(
                f"plan.objects.{name}: it rests on {sup!r}, which is not one of the plan's "
                f"objects ({', '.join(objects)})"
            )
    base = [(n, j) for n in objects if support_of(n, objects) is None
            for j in range(len(shaped[n][2]))]  # fmt: skip
    if not base:
        raise ConfigError("plan.objects: every object rests on another; one must be on the ground")
    widths = [float(np.max(shaped[n][1][[0, 2]])) for n, _ in base]
    gap = 0.3 * max(widths)
    total = sum(widths) + gap * (len(base) - 1)
    placed: dict[str, list[Placed]] = {}
    top: dict[tuple[str, int], float] = {}  # (object, instance) -> height of what is on it
    s = -0.5 * total
    for (n, j), w in zip(base, widths):
        tpl, dims, yaws, col = shaped[n]
        centre = target + (s + 0.5 * w) * r
        centre[1] = drop_height(objects[n]) + 0.5 * dims[1]
        placed.setdefault(n, []).append(Placed(n, tpl, dims, col, centre, yaws[j], j))
        top[(n, j)] = centre[1] + 0.5 * dims[1]
        s += w + gap
    pending = [n for n in objects if n not in placed]
    for _ in range(len(pending)):  # stacked objects, each on its (already placed) support
        for n in list(pending):
            sup = support_of(n, objects)
            if sup in placed:
                tpl, dims, yaws, col = shaped[n]
                for j, yaw in enumerate(yaws):  # instance j on the support's j-th copy
                    below = placed[sup][min(j, len(placed[sup]) - 1)]
                    c = below.position.copy()
                    c[1] = top[(sup, below.instance)] + drop_height(objects[n]) + 0.5 * dims[1]
                    placed.setdefault(n, []).append(Placed(n, tpl, dims, col, c, yaw, j))
                    top[(sup, below.instance)] = top[(n, j)] = c[1] + 0.5 * dims[1]
                pending.remove(n)
    if pending:
        raise ConfigError(f"plan.objects: a cycle of supports among {pending}")
    return [p for n in objects for p in placed[n]]


def object_splats(p: Placed, camera: Camera, background: Mapping, seed: int):
    """Shaded surface Gaussians of one placed object (discs about 0.5 px across at its
    distance, so edges are crisp) and its canonical surface samples (for metrics)."""
    from cp4d_graph.splats.mesh import _frames_from_normals
    from cp4d_graph.splats.model import make_splats, rotmat_to_quat

    z = float(camera.project(p.position[None])[1][0])
    px = max(z, 1e-3) / camera.fy
    area = 2.0 * float(np.sum(p.dims * np.roll(p.dims, 1)))  # box area: a size, not exact
    n = int(np.clip(1.44 * area / px**2, 800, 60_000))
    pts, nrm, true_area = sample_template(p.template, p.dims, n, seed)
    R = _rot_y(p.yaw)
    wp = pts @ R.T + p.position
    wn = nrm @ R.T
    col = shade(np.broadcast_to(p.color, wp.shape), wn, background)
    s = 0.6 * np.sqrt(true_area / len(pts))
    scale = np.tile([s, s, 0.1 * s], (len(pts), 1))
    q = rotmat_to_quat(_frames_from_normals(wn))
    ds = make_splats(wp, scale, q, np.full(len(pts), 0.99), col, name=p.name)
    return ds, pts


# Surface discs leave a solid's interior up to ~1.5% transparent (sampling, and the
# rasterizer's early stop); a solid is opaque, so coverage is remapped: alpha >= HI is
# fully covered, <= LO empty, linear between (the silhouette keeps its ~1 px soft edge).
# Fully covered pixels then show no background at all: with the same objects and light,
# a background edit leaves them bit-identical (what early cut-off of segment relies on).
COVER_LO, COVER_HI = 0.05, 0.8


def opaque_coverage(alpha: np.ndarray) -> np.ndarray:
    """Rendered splat alpha -> the opaque solid's pixel coverage in [0, 1]."""
    return np.clip((np.asarray(alpha, np.float64) - COVER_LO) / (COVER_HI - COVER_LO), 0.0, 1.0)


class ProceduralEdit:
    """The offline RGB-D default: the plan's objects from templates, rendered over I_b."""

    name = "procedural"
    rgbd = True

    def __init__(self, truth_points: int = 2048) -> None:
        self.truth_points = int(truth_points)

    def edit(
        self,
        image: np.ndarray,
        prompt: str = "",
        *,
        depth: np.ndarray,
        camera: Camera,
        objects: Mapping,
        background: Mapping,
        target,
        seed: int = 0,
    ) -> EditResult:
        from cp4d_graph.splats import render  # (not .render: see lift_background)
        from cp4d_graph.splats.model import concat_splats

        if depth is None:
            raise ConfigError(
                "edit procedural: needs the RGB-D background (D_b); use t2i procedural"
            )
        placed = layout(objects, camera, target, seed)
        parts, samples = [], []
        for i, p in enumerate(placed):
            ds, pts = object_splats(p, camera, background, seed + 1 + i)
            parts.append(ds)
            samples.append(pts)
        full = render(concat_splats(parts), camera)  # premultiplied over black
        a = opaque_coverage(full.alpha)
        colour = full.rgb / np.maximum(full.alpha, 1e-12)[..., None]
        rgb = a[..., None] * colour + (1.0 - a[..., None]) * np.asarray(image, np.float64)
        alphas, depths = [], []
        for ds in parts:
            r = render(ds, camera, allow_empty=True)
            alphas.append(opaque_coverage(r.alpha))
            depths.append(np.where(alphas[-1] > 0.5, r.depth, np.inf))
        dstack = np.stack(depths)
        front = np.argmin(dstack, axis=0)
        covered = np.isfinite(dstack.min(axis=0))
        # The truth is per plan object: the union of its instances (front-most wins).
        names = list(objects)
        owner = np.array([names.index(p.name) for p in placed])
        first = [int(np.nonzero(owner == k)[0][0]) for k in range(len(names))]
        masks = np.stack([covered & (owner[front] == k) for k in range(len(names))])
        cover = np.stack([np.max([alphas[i] for i in np.nonzero(owner == k)[0]], axis=0)
                          for k in range(len(names))])  # fmt: skip
        d_bf = np.where(a > 0.5, full.depth, depth).astype(np.float32)
        rng = np.random.default_rng(seed)
        pts_out = np.stack([samples[i][rng.choice(len(samples[i]), self.truth_points,
                            replace=len(samples[i]) < self.truth_points)] for i in first])  # fmt: skip
        truth = {
            "names": names,
            "masks": masks.astype(np.uint8),
            "depth": d_bf,
            "alpha": cover.astype(np.float32),
            "templates": [placed[i].template for i in first],
            "position": np.stack(
                [np.mean([p.position for p in placed if p.name == n], axis=0) for n in names]
            ),  # fmt: skip
            "yaw": np.array([placed[i].yaw for i in first]),
            "dims": np.stack([placed[i].dims for i in first]),
            "surface": pts_out,
            "instance_object": owner,
            "instance_position": np.stack([p.position for p in placed]),
        }
        return EditResult(np.clip(rgb, 0, 1).astype(np.float32), d_bf, truth)


class DiffusersEdit:
    """A diffusers image-edit pipeline loaded from a local directory (no download)."""

    rgbd = False

    def __init__(self, pipeline_class: str, path, name: str, steps: int = 30,
                 guidance_scale: float = 4.0, image_guidance_scale: float = 1.5,
                 dtype: str = "float32", device: str = "cpu") -> None:  # fmt: skip
        from backends.t2i import DiffusersT2I

        self._loader = DiffusersT2I(pipeline_class, path, name, steps, guidance_scale, dtype,
                                    device)  # fmt: skip
        self.pipe, self.name = self._loader.pipe, name
        self.image_guidance_scale = float(image_guidance_scale)

    def edit(self, image: np.ndarray, prompt: str = "", *, seed: int = 0, **_ignored) -> EditResult:
        from PIL import Image

        H, W = image.shape[:2]
        pil = Image.fromarray((np.clip(image, 0, 1) * 255 + 0.5).astype(np.uint8))
        kw = self._loader._guidance()
        if "Pix2Pix" in type(self.pipe).__name__:
            kw["image_guidance_scale"] = self.image_guidance_scale
        else:
            kw.update(width=W, height=H)
        out = self.pipe(image=pil, prompt=prompt, num_inference_steps=self._loader.steps,
                        generator=self._loader._generator(seed), output_type="np", **kw)  # fmt: skip
        rgb = np.asarray(out.images[0], dtype=np.float32)
        if rgb.shape[:2] != (H, W):  # a pipeline that rounds sizes: back to I_b's grid
            rgb = np.asarray(Image.fromarray((rgb * 255).astype(np.uint8)).resize((W, H)),
                             np.float32) / 255.0  # fmt: skip
        return EditResult(np.clip(rgb, 0.0, 1.0))


EDIT: dict[str, Callable[..., object]] = {
    "procedural": ProceduralEdit,
    "qwen-image-edit": lambda path=None, **kw: DiffusersEdit(
        "QwenImageEditPipeline", path, "qwen-image-edit", **kw
    ),
    "instruct-pix2pix": lambda path=None, **kw: DiffusersEdit(
        "StableDiffusionInstructPix2PixPipeline", path, "instruct-pix2pix", **kw
    ),
}


def make_edit(settings: Mapping | None):
    """An edit backend from its settings ``{name, path?, ...}`` (None: the procedural default)."""
    settings = dict(settings or {"name": "procedural"})
    name = settings.pop("name", "procedural")
    if name not in EDIT:
        raise ConfigError(
            f"unknown edit backend {name!r} (backends.edit.name); one of {sorted(EDIT)}"
        )
    return EDIT[name](**settings)
