"""``segment`` ({I_f, M_f} = F_seg(I_bf)), ``depth`` (D_bf = F_depth(I_bf)) and
``foreground`` (exactly what F_3d^f reads: M_f, I_f and the depth under the masks).

All three are declared ``cutoff=True`` (early cut-off, docs/engine.md): their dependents
key on their output's content. A background edit that keeps the objects, the light and
the camera recomputes them with the same ``foreground`` bytes, so ``lift_foreground``
stays cached."""

from __future__ import annotations

import numpy as np

from backends.depth import make_depth
from backends.segment import make_segment
from cp4d_graph.contract import Artifact, node, param
from nodes.stage1.common import (
    artifact_meta,
    backend_settings,
    camera_from_meta,
    depth_png,
    write_png,
)


@node(
    "segment",
    version="3",  # 3: like-coloured stacked objects that touch split between rows, named by level
    when="stage1",
    cutoff=True,
    params={
        "objects": "stage1.objects",
        "seed": param("seed", default=0),
        "settings": param("backends.segment", default=None, weights=True),
    },
    inputs=["background_image", "composite_image"],
)
def segment(ctx, background_image, composite_image, *, objects, seed, settings) -> Artifact:
    """M_f (object, y, x) uint8 in plan order and I_f (y, x, rgb)."""
    s = backend_settings(settings, "segment")
    backend = make_segment(s)
    names = list(objects)
    out = backend.segment(composite_image["I_bf"].values, image_b=background_image["I_b"].values,
                          names=names, objects=objects, seed=int(seed or 0))  # fmt: skip
    union = out.masks.max(axis=0) if len(names) else np.zeros(out.alpha.shape, np.uint8)
    write_png(ctx.file("M_f.png"), union.astype(np.float64))
    meta = artifact_meta(composite_image)
    return Artifact(
        {
            "M_f": (("object", "y", "x"), out.masks.astype(np.uint8), {"units": "1"}),
            "I_f": (("y", "x", "rgb"), out.image_f.astype(np.float32), {"units": "1"}),
            "alpha_f": (("y", "x"), out.alpha.astype(np.float32), {"units": "1"}),
            "object": ("object", names),
            "rgb": ("rgb", ["r", "g", "b"]),
        },
        meta={
            "camera": meta["camera"],
            "backend": s["name"],
            "pixels": {n: int(out.masks[i].sum()) for i, n in enumerate(names)},
        },  # fmt: skip
        files=["M_f.png"],
    )


@node(
    "depth",
    version="1",
    when="stage1",
    cutoff=True,
    params={"settings": param("backends.depth", default=None, weights=True)},
    inputs=["composite_image", "segment"],
)
def depth(ctx, composite_image, segment, *, settings) -> Artifact:
    """D_bf (y, x): camera-z depth in metres."""
    s = backend_settings(settings, "depth")
    backend = make_depth(s)
    meta = artifact_meta(composite_image)
    cam, _ = camera_from_meta(meta["camera"])
    D_in = composite_image["D_bf"].values if "D_bf" in composite_image else None
    D = backend.estimate(composite_image["I_bf"].values, depth=D_in, camera=cam,
                         masks=segment["M_f"].values)  # fmt: skip
    write_png(ctx.file("D_bf.png"), depth_png(D))
    return Artifact(
        {"D_bf": (("y", "x"), np.asarray(D, np.float32), {"units": "m"})},
        meta={"camera": meta["camera"], "backend": s["name"]},
        files=["D_bf.png"],
    )


@node("foreground", version="1", when="stage1", inputs=["segment", "depth"], cutoff=True)
def foreground(ctx, segment, depth) -> Artifact:
    """M_f, I_f and D_f (D_bf under the union of the masks, 0 elsewhere): the input of
    F_3d^f and nothing else, so that what a background edit changes outside the objects
    (segment's matte, the background's depth) never reaches ``lift_foreground``'s key."""
    M = segment["M_f"].values
    union = M.max(axis=0) > 0 if len(M) else np.zeros(M.shape[1:], bool)
    D_f = np.where(union, depth["D_bf"].values, 0.0).astype(np.float32)
    return Artifact(
        {
            "M_f": (("object", "y", "x"), M.astype(np.uint8), {"units": "1"}),
            "I_f": (("y", "x", "rgb"), segment["I_f"].values.astype(np.float32), {"units": "1"}),
            "D_f": (("y", "x"), D_f, {"units": "m"}),
            "object": ("object", [str(v) for v in segment["object"].values]),
            "rgb": ("rgb", ["r", "g", "b"]),
        },
        meta={"camera": artifact_meta(depth)["camera"]},
    )
