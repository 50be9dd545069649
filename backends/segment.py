"""F_seg: I_bf (with I_b) -> {I_f, M_f}: one mask per plan object.

Backends (registry ``SEGMENT``, ``make_segment(settings)``):

- ``change`` (the offline default): change detection between I_b and I_bf. The changed
  pixels (|I_bf - I_b| above a noise-adapted threshold) are cleaned morphologically (open,
  close, fill holes, small specks dropped); an alpha matte sharpens the boundary:
  I_bf = alpha k c_f + (1 - alpha) I_b, with c_f the colour of the nearest interior pixel
  and k an unknown shading factor, solved per pixel; the mask is alpha > 0.5 (the same
  rule as the truth's coverage).
  The pixels are then matched to the plan's objects by colour (chromaticity, and a weak
  brightness term) and, for objects of like colour, by position (plan order from left to
  right; an object stacked on another lies above it, and where such objects touch the
  cut between them runs across the image rows); each object keeps its largest
  connected piece(s) (``count``).
- ``sam``: transformers ``SamModel`` + ``SamProcessor`` from a local folder, prompted with
  the box and the centre point of each changed region; among SAM's candidate masks the one
  agreeing best with the changed region and the object's colour is kept.

Masks are uint8 (object, y, x) in the plan's object order, one per plan object (the union
of its instances when its ``count`` > 1 and the plan did not name them one by one); I_f is
I_bf under the masks with each mask's rim pixel taking its object's nearest interior
colour (zero elsewhere; :func:`foreground_image`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi
from scipy.optimize import linear_sum_assignment

from backends.edit import instance_count, support_of
from solvers.errors import ConfigError


@dataclass(frozen=True)
class SegmentResult:
    masks: np.ndarray  # (K, H, W) uint8
    image_f: np.ndarray  # (H, W, 3) float32
    alpha: np.ndarray  # (H, W) float32 coverage of the union


def _chroma(c: np.ndarray) -> np.ndarray:
    return c / np.maximum(c.sum(axis=-1, keepdims=True), 1e-6)


def colour_cost(pixels: np.ndarray, colours: np.ndarray) -> np.ndarray:
    """(N, K) distance of shaded pixel colours to plan albedos: chromaticity L1 (shading
    scales intensity, it keeps chromaticity) plus 0.1 x |log brightness ratio|, which
    separates white, grey and black, discounted by the shading range."""
    cp, ck = _chroma(pixels), _chroma(colours)
    d = np.abs(cp[:, None, :] - ck[None, :, :]).sum(-1)
    lp = np.log(np.maximum(pixels.mean(-1), 1e-3))[:, None]
    lk = np.log(np.maximum(colours.mean(-1), 1e-3))[None, :]
    # A Lambertian + ambient surface is 0.3x to 1x as bright as its albedo: no penalty there.
    over = np.maximum(lp - lk, 0.0) + np.maximum(lk + np.log(0.3) - lp, 0.0)
    return d + 0.1 * over


def matte(diff: np.ndarray, cf: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-pixel coverage alpha of I_bf = alpha c + (1 - alpha) b, where the object's colour
    c = k c_f has the chromaticity of the nearest interior colour c_f but an unknown
    brightness k (shading darkens a silhouette): diff = (alpha k) c_f - alpha b is linear in
    (alpha k, alpha), solved by least squares per pixel. NaN where c_f and b are too alike
    (the system is singular)."""
    a11 = (cf * cf).sum(-1)
    a12 = -(cf * b).sum(-1)
    a22 = (b * b).sum(-1)
    r1 = (cf * diff).sum(-1)
    r2 = -(b * diff).sum(-1)
    det = a11 * a22 - a12 * a12
    good = det > 1e-4 * a11 * a22 + 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = (a11 * r2 - a12 * r1) / det
    return np.where(good, np.clip(alpha, 0.0, 1.0), np.nan)


def change_mask(image_b: np.ndarray, image_bf: np.ndarray, min_area: int | None = None):
    """(cleaned changed mask, alpha matte, diff) of I_bf against I_b."""
    diff = image_bf.astype(np.float64) - image_b.astype(np.float64)
    mag = np.abs(diff).max(axis=-1)
    tau = max(0.03, 4.0 * float(np.median(mag)))
    raw = mag > tau
    m = ndi.binary_opening(raw, iterations=1)
    m = ndi.binary_closing(m, iterations=2)
    m = ndi.binary_fill_holes(m)
    lab, n = ndi.label(m)
    H, W = m.shape
    min_area = max(12, H * W // 2000) if min_area is None else min_area
    if n:
        area = ndi.sum(m, lab, index=np.arange(1, n + 1))
        keep = np.zeros(n + 1, bool)
        keep[1:] = area >= min_area
        m = keep[lab]
    # Alpha matte near the boundary from the nearest interior colour.
    # Interior: well inside the pixels that really changed (not the filled holes or the
    # bridges the closing added between touching objects; the matte decides those).
    interior = ndi.binary_erosion(m & raw, iterations=2)
    if not interior.any():
        interior = m
    if not interior.any():
        return m, m.astype(np.float32), diff
    _, (ii, jj) = ndi.distance_transform_edt(~interior, return_indices=True)
    cf = image_bf[ii, jj].astype(np.float64)
    b = image_b.astype(np.float64)
    alpha = matte(diff, cf, b)
    band = ndi.binary_dilation(m, iterations=2) & ~interior
    a = np.where(interior, 1.0, 0.0)
    ok = np.isfinite(alpha)
    a = np.where(band & ok, alpha, a)
    a = np.where(band & ~ok, m.astype(float), a)
    mask = (a > 0.5) | interior
    return mask, a.astype(np.float32), diff


def foreground_image(image_bf: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """I_f: I_bf under the masks, zero elsewhere; a mask's rim (its pixels next to the
    outside, which a soft silhouette mixes with the background) takes the colour of the
    nearest pixel of that object's interior (the mask eroded by one pixel), so that the
    lifted G_f's rim is not painted in the background's colour. I_f is then a function of
    the masks and the object pixels of I_bf alone: a background edit that keeps them keeps
    I_f bit for bit."""
    out = np.zeros(image_bf.shape, np.float32)
    for m in np.asarray(masks) > 0:
        if not m.any():
            continue
        inner = ndi.binary_erosion(m, iterations=1)
        if not inner.any():
            out[m] = image_bf[m]
            continue
        _, (ii, jj) = ndi.distance_transform_edt(~inner, return_indices=True)
        out[m] = image_bf[ii[m], jj[m]]
    return out


def _position_cost(centroids: np.ndarray, names: Sequence[str], objects: Mapping) -> np.ndarray:
    """(regions, objects) cost of the plan's layout: ground objects in plan order from left
    to right; a stacked object above its support (its stack level, 0 on the ground, ranks
    the regions from the bottom of the image up)."""
    base = [n for n in names if support_of(n, objects) is None]
    rank = {n: i for i, n in enumerate(base)}

    def level(n: str, depth: int = 0) -> int:
        sup = support_of(n, objects)
        return 0 if sup not in objects or depth > len(objects) else 1 + level(sup, depth + 1)

    distinct = sorted({level(n) for n in names})
    levels = {n: distinct.index(level(n)) for n in names}  # among these regions' objects
    top = len(distinct) - 1
    x = centroids[:, 1]
    order = np.argsort(np.argsort(x))  # region rank by image x
    up = np.argsort(np.argsort(-centroids[:, 0]))  # region rank from the image's bottom
    nb = max(len(base), 1)
    cost = np.zeros((len(centroids), len(names)))
    for k, n in enumerate(names):
        if top > 0:  # a stack: the level from the bottom up
            cost[:, k] += np.abs(up / max(len(x) - 1, 1) - levels[n] / top)
        if n in rank and nb > 1:
            cost[:, k] += np.abs(order / max(len(x) - 1, 1) - rank[n] / max(nb - 1, 1))
    return cost


def assign_objects(mask: np.ndarray, image_bf: np.ndarray, names: Sequence[str],
                   objects: Mapping) -> np.ndarray:  # fmt: skip
    """Split a foreground mask into one mask per plan object (see the module docstring)."""
    H, W = mask.shape
    K = len(names)
    colours = np.array([objects[n].get("color", (0.5, 0.5, 0.5)) for n in names], float)
    out = np.zeros((K, H, W), np.uint8)
    if not mask.any() or K == 0:
        return out
    ys, xs = np.nonzero(mask)
    cost = colour_cost(image_bf[ys, xs].astype(np.float64), colours)
    # Objects of like colour (cost between their albedos < 0.12) form one colour group;
    # pixels are labelled with their group first, then split by position within a group.
    cc = colour_cost(colours, colours)
    group = np.arange(K)
    for a in range(K):
        for b in range(a):
            if cc[a, b] < 0.12 and cc[b, a] < 0.12:
                group[group == group[a]] = group[b]
    groups = np.unique(group)
    gcost = np.stack([cost[:, group == g].min(axis=1) for g in groups], axis=1)
    glab = np.full((H, W), -1)
    glab[ys, xs] = groups[np.argmin(gcost, axis=1)]
    # A majority filter removes the colour-blend pixels on edges that were mislabelled.
    votes = np.stack([ndi.uniform_filter((glab == g).astype(float), 5) for g in groups])
    glab = np.where(mask, groups[np.argmax(votes, axis=0)], -1)
    for g in groups:
        members = [k for k in range(K) if group[k] == g]
        lab, n = ndi.label(glab == g)
        if n == 0:
            continue
        area = ndi.sum(np.ones_like(lab), lab, index=np.arange(1, n + 1))
        regions = np.argsort(-area)[: max(sum(instance_count(objects, names[k])
                                               for k in members), len(members))]  # fmt: skip
        cents = np.array(ndi.center_of_mass(np.ones_like(lab), lab, regions + 1)).reshape(-1, 2)
        if len(members) == 1:
            k = members[0]
            keep = regions[: instance_count(objects, names[k])]
            out[k] = np.isin(lab, keep + 1)
            continue
        if len(regions) < len(members):  # like-coloured objects that touch: split
            group_names = {names[k] for k in members}
            stacked = any(support_of(names[k], objects) in group_names for k in members)
            lab, regions = _split_by_position(lab, regions, len(members), rows=stacked)
            cents = np.array(ndi.center_of_mass(np.ones_like(lab), lab, regions + 1)).reshape(-1, 2)
        pc = _position_cost(cents, [names[k] for k in members], objects)
        ri, ci = linear_sum_assignment(pc)
        for r, c in zip(ri, ci):
            out[members[c]] |= (lab == regions[r] + 1).astype(np.uint8)
    return out


def _split_by_position(lab: np.ndarray, regions: np.ndarray, k: int, rows: bool = False):
    """Split the labelled regions into k by k-means on pixel positions, for touching
    objects that colour cannot tell apart: 2D, seeded from the x quantiles, for objects
    side by side; ``rows``: on the image row alone, seeded from the y quantiles, for objects
    stacked on one another (a brick on a slab is wider than tall in the image, so a 2D
    split would cut the pair into a left and a right half)."""
    sel = np.isin(lab, regions + 1)
    ys, xs = np.nonzero(sel)
    q = (np.arange(k) + 0.5) / k
    if rows:
        X = np.stack([ys, np.zeros_like(xs)], 1).astype(np.float64)
        c = np.stack([np.quantile(ys, q), np.zeros(k)], 1)
    else:
        X = np.stack([ys, xs], 1).astype(np.float64)
        c = np.stack([np.full(k, ys.mean()), np.quantile(xs, q)], 1)
    for _ in range(20):
        a = np.argmin(((X[:, None, :] - c[None]) ** 2).sum(-1), axis=1)
        c = np.stack([X[a == j].mean(0) if (a == j).any() else c[j] for j in range(k)])
    out = np.zeros_like(lab)
    out[ys, xs] = a + 1
    return out, np.arange(k)


class ChangeSegmenter:
    """The offline default: change detection + matting + colour/position matching."""

    name = "change"

    def __init__(self, min_area: int | None = None) -> None:
        self.min_area = min_area

    def segment(self, image_bf: np.ndarray, *, image_b: np.ndarray, names: Sequence[str],
                objects: Mapping, seed: int = 0) -> SegmentResult:  # fmt: skip
        if image_b is None:
            raise ConfigError("segment change: needs I_b (the background image) beside I_bf")
        mask, alpha, _ = change_mask(image_b, image_bf, self.min_area)
        masks = assign_objects(mask, image_bf, names, objects)
        union = masks.max(axis=0) if len(masks) else np.zeros(mask.shape, np.uint8)
        image_f = foreground_image(image_bf, masks)
        return SegmentResult(masks, image_f, np.where(union > 0, alpha, 0.0).astype(np.float32))


class SamSegmenter:
    """SAM (transformers) prompted by the change detector: for each object, the box and
    the interior point of its changed region; of SAM's candidate masks the one with the
    best IoU with that region minus its colour cost to the plan's colour is kept."""

    name = "sam"

    def __init__(self, path=None, multimask: bool = True) -> None:
        from transformers import SamModel, SamProcessor

        from backends.weights import weights_dir

        root = weights_dir(path, "sam", required=("config.json",))
        try:
            self.model = SamModel.from_pretrained(str(root), use_safetensors=True,
                                                  local_files_only=True).eval()  # fmt: skip
            self.processor = SamProcessor.from_pretrained(str(root), local_files_only=True)
        except (OSError, ValueError) as exc:
            raise ConfigError(
                f"backend 'sam': cannot load weights from {str(root)!r}: {exc}"
            ) from exc
        self.multimask = bool(multimask)
        self.prompts = ChangeSegmenter()

    def segment(self, image_bf: np.ndarray, *, image_b: np.ndarray, names: Sequence[str],
                objects: Mapping, seed: int = 0) -> SegmentResult:  # fmt: skip
        import torch

        base = self.prompts.segment(image_bf, image_b=image_b, names=names, objects=objects)
        H, W = image_bf.shape[:2]
        u8 = (np.clip(image_bf, 0, 1) * 255 + 0.5).astype(np.uint8)
        masks = np.zeros_like(base.masks)
        for k, name in enumerate(names):
            region = base.masks[k] > 0
            if not region.any():
                continue
            ys, xs = np.nonzero(region)
            inner = ndi.distance_transform_edt(region)
            py, px = np.unravel_index(np.argmax(inner), inner.shape)  # deepest interior point
            inputs = self.processor(images=u8, input_boxes=[[[float(xs.min()), float(ys.min()),
                                    float(xs.max()), float(ys.max())]]],
                                    input_points=[[[[float(px), float(py)]]]],
                                    return_tensors="pt")  # fmt: skip
            with torch.no_grad():
                out = self.model(**inputs, multimask_output=self.multimask)
            cands = (
                self.processor.image_processor.post_process_masks(
                    out.pred_masks, inputs["original_sizes"], inputs["reshaped_input_sizes"]
                )[0]
                .numpy()
                .reshape(-1, H, W)
            )
            colour = np.asarray(objects[name].get("color", (0.5, 0.5, 0.5)), float)[None]
            best, best_score = region, -np.inf
            for c in cands:
                if not c.any():
                    continue
                inter = (c & region).sum() / max((c | region).sum(), 1)
                cc = float(
                    colour_cost(image_bf[c].mean(0, keepdims=True).astype(float), colour)[0, 0]
                )
                if inter - cc > best_score:
                    best, best_score = c, inter - cc
            masks[k] = best
        union = masks.max(axis=0) if len(masks) else np.zeros((H, W), np.uint8)
        image_f = foreground_image(image_bf, masks)
        return SegmentResult(masks, image_f, union.astype(np.float32))


SEGMENT: dict[str, Callable[..., object]] = {"change": ChangeSegmenter, "sam": SamSegmenter}


def make_segment(settings: Mapping | None):
    """A segment backend from its settings ``{name, path?, ...}`` (None: ``change``)."""
    settings = dict(settings or {"name": "change"})
    name = settings.pop("name", "change")
    if name not in SEGMENT:
        raise ConfigError(
            f"unknown segment backend {name!r} (backends.segment.name); one of {sorted(SEGMENT)}"
        )
    return SEGMENT[name](**settings)
