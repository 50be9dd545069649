"""``render``: the reference-view video and the orbit video (mp4), with depth and alpha.

Per frame the world Gaussians are: the composed background G_b, each rigid body's
Gaussians moved by its transform (q_t, com_t) about its model-frame centre of mass
(``transform_splats``, which also rotates higher-degree SH), each MPM particle's Gaussian moved to the
particle and deformed by F (Sigma_t = F Sigma_0 F^T, SH rotated by F's polar rotation), each fluid particle's Gaussian at
the particle; then every object's similarity (S, P) from ``compose``.  Rendering is the
Numba rasterizer of cp4d_graph.splats.  Arrays ``<view>_rgb`` (uint8, what the videos
encode), ``<view>_alpha`` and ``<view>_depth`` (camera z, 0 where empty) are stored; the
mp4 files (and per-frame 3DGS PLY files on request) are side files of the artifact.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cp4d_graph.contract import Artifact, node
from cp4d_graph.scene.geometry import rotation_matrix
from cp4d_graph.store import KEEPBITS_ATTR
from nodes import background as B

if TYPE_CHECKING:  # xarray is imported where used: `cp4d` startup stays light
    import xarray as xr

VERSION = "3"  # 2: SH carried and rotated; rigid Gaussians about the body COM; 3: alpha, depth stored to 10 mantissa bits


class FrameBuilder:
    """World Gaussians of any frame from lift + simulate + compose (no per-frame storage)."""

    def __init__(
        self, lift: xr.Dataset, sim: xr.Dataset, comp: xr.Dataset, objects: list[str]
    ) -> None:
        self.objects = objects
        self.bg = B.splat_dataset(
            *(comp[k].values for k in ("position", "scale", "rotation", "opacity", "color")),
            sh=comp["sh"].values if "sh" in comp else None,
        )
        self.S = comp["similarity_scale"].values
        self.P = comp["similarity_translation"].values
        self.c0 = comp["similarity_center"].values
        self.solver = sim["solver"].values
        self.com = sim["com"].values
        self.quat = sim["orientation"].values
        k = len(objects)
        self.com_m = sim["body_com_offset"].values if "body_com_offset" in sim else np.zeros((k, 3))
        self.g_pos = lift["position"].values
        self.g = {k: lift[k].values for k in ("scale", "rotation", "opacity", "color")}
        self.g_sh = lift["sh"].values if "sh" in lift else None
        self.g_obj = lift["gaussian_object"].values
        self.has_particles = "position" in sim
        if self.has_particles:
            self.x = sim["position"]  # lazy: one frame at a time
            self.F = sim["F"] if "F" in sim else None
            self.p_obj = sim["particle_object"].values
            self.pg = {
                k: lift[f"particle_{k}"].values for k in ("scale", "rotation", "opacity", "color")
            }
            self.pg_obj = lift["particle_object"].values
            self.pg_sh = lift["particle_sh"].values if "particle_sh" in lift else None
            self.spacing = lift["spacing"].values
            self.color_of = lift["object_color"].values
            self.lift_index = sim["particle_lift_index"].values
            self.q0 = sim["initial_orientation"].values

    def body(self, t: int, j: int) -> xr.Dataset:
        """Rigid body j's Gaussians at frame t, before the similarity: x = com_t + R(q_t)
        (x_m - com_m), SH rotated with the body (transform_splats)."""
        from cp4d_graph.splats import transform_splats

        sel = np.flatnonzero(self.g_obj == j)
        local = B.splat_dataset(self.g_pos[sel] - self.com_m[j], *(self.g[k][sel] for k in ("scale", "rotation",
                                "opacity", "color")), sh=None if self.g_sh is None else self.g_sh[sel])  # fmt: skip
        return transform_splats(local, R=self.quat[t, j], t=self.com[t, j])

    def frame(self, t: int) -> xr.Dataset:
        parts = [self.bg]
        for j in range(len(self.objects)):
            if self.solver[j] != "rigid":
                continue
            parts.append(self._similar(j, self.body(t, j)))
        if self.has_particles:
            parts += self._particles(t)
        return B.concat(parts)

    def _particles(self, t: int) -> list[xr.Dataset]:
        from cp4d_graph.splats import deform_splats
        from cp4d_graph.splats.model import quat_multiply
        from solvers.splats.sh import rotate_sh

        x = self.x.isel(time=t).values.astype(np.float64)
        F = self.F.isel(time=t).values.astype(np.float64) if self.F is not None else None
        out = []
        for j in range(len(self.objects)):
            if self.solver[j] not in ("mpm", "pbd"):
                continue
            sel = np.flatnonzero(self.p_obj == j)
            live = sel[np.isfinite(x[sel]).all(axis=1)]
            if not len(live):
                continue
            # Lift's per-particle Gaussians (placed with the object's initial orientation)
            # for the particles that existed at t = 0; emitted fluid particles get the
            # object's colour and its spacing.
            li = self.lift_index[live]
            from_lift = li[li >= 0]
            n_born = int(np.sum(li < 0))
            spacing = float(self.spacing[j]) if np.isfinite(self.spacing[j]) else 0.02
            scale = np.concatenate(
                [self.pg["scale"][from_lift], np.full((n_born, 3), 0.6 * spacing)]
            )
            rot = np.concatenate([quat_multiply(self.q0[j][None, :], self.pg["rotation"][from_lift]),
                                  np.tile([1.0, 0, 0, 0], (n_born, 1))])  # fmt: skip
            op = np.concatenate([self.pg["opacity"][from_lift], np.full(n_born, 0.9)])
            col = np.concatenate(
                [self.pg["color"][from_lift], np.tile(self.color_of[j], (n_born, 1))]
            )
            # Particles with lift rows come first in `live` order only if sorted so: reorder.
            order = np.concatenate([np.flatnonzero(li >= 0), np.flatnonzero(li < 0)])
            pos = x[live[order]]
            sh = None
            if self.pg_sh is not None:
                # Lift's SH are in the model frame: rotate by q0 to the t = 0 world frame;
                # deform_splats then applies F's polar rotation.
                sh = np.concatenate([rotate_sh(self.pg_sh[from_lift], rotation_matrix(self.q0[j])),
                                     np.zeros((n_born,) + self.pg_sh.shape[1:])]).astype(self.pg_sh.dtype)  # fmt: skip
            ds = B.splat_dataset(pos, scale, rot, op, col, sh=sh)
            if self.solver[j] == "mpm" and F is not None:
                ds = deform_splats(ds, F[live[order]], pos)
            out.append(self._similar(j, ds))
        return out

    def _similar(self, j: int, ds: xr.Dataset) -> xr.Dataset:
        """Object j's similarity x -> S (x - c0) + c0 + P (a uniform scale and a translation
        leave view directions, hence SH, unchanged)."""
        S, P, c0 = self.S[j], self.P[j], self.c0[j]
        return B.splat_dataset(S * (ds["position"].values - c0) + c0 + P, S * ds["scale"].values,
                               ds["rotation"].values, ds["opacity"].values, ds["color"].values,
                               sh=ds["sh"].values if "sh" in ds else None)  # fmt: skip


def cameras_for(cameras: dict, render: dict, comp: xr.Dataset):
    """(reference Camera, list of orbit Cameras or []) at the render preset's resolution."""
    from cp4d_graph.splats import Camera, look_at, trajectory

    ref = cameras["reference"]
    s = float(render["resolution_scale"])
    W, H = max(8, int(round(ref["width"] * s))), max(8, int(round(ref["height"] * s)))
    eye, target = np.asarray(ref["position"], float), np.asarray(ref["look_at"], float)
    cam = Camera.from_fov(ref["fov_deg"], W, H, look_at(eye, target, ref["up"]))
    orbit = cameras.get("orbit")
    views = []
    if orbit is not None:
        tgt = np.asarray(orbit["look_at"], float) if orbit["look_at"] is not None else target
        off = eye - tgt
        radius = orbit["radius"] or float(np.linalg.norm(off))
        az = math.degrees(math.atan2(off[0], off[2]))
        kw = {"elevation_deg": orbit["elevation_deg"]}
        if orbit["kind"] != "dolly":
            kw["degrees"] = orbit["degrees"]
            kw["start_azimuth_deg"] = az
        else:
            kw["azimuth_deg"] = az
        views = trajectory(orbit["kind"], cam, tgt, radius, int(orbit["frames"]), **kw)
    return cam, views


def _render_view(builder, cams, frames, bgcolor, done: int = 0, total: int | None = None):
    """Render (camera, simulated frame) pairs; reports progress as ``done + i`` of
    ``total`` frames (the node's frames over all views)."""
    from cp4d_graph import progress
    from cp4d_graph.splats import render

    rgb, alpha, depth = [], [], []
    cache: dict[int, xr.Dataset] = {}
    total = len(frames) if total is None else total
    for i, (cam, f) in enumerate(zip(cams, frames)):
        progress.report(done + i, total)
        if f not in cache:
            cache.clear()
            cache[f] = builder.frame(f)
        r = render(cache[f], cam, background=bgcolor, allow_empty=True, validate=False)
        rgb.append(np.clip(np.round(r.rgb * 255.0), 0, 255).astype(np.uint8))
        alpha.append(r.alpha.astype(np.float32))
        depth.append(r.depth.astype(np.float32))
    return np.stack(rgb), np.stack(alpha), np.stack(depth)


@node(
    "render",
    version=VERSION,
    params={
        "objects": "objects",
        "cameras": "cameras",
        "outputs": "outputs",
        "render": "settings.render",
        "time": "time",
        "sky": "background.sky",
    },
    inputs={"lift": "lift", "simulate": "simulate", "compose": "compose"},
)
def render_node(ctx, lift, simulate, compose, *, objects, cameras, outputs, render, time, sky):
    """Reference and orbit videos with depth and alpha (see module docstring)."""
    import xarray as xr

    from cp4d_graph.splats import write_video

    builder = FrameBuilder(lift, simulate, compose, objects)
    T = simulate.sizes["time"]
    stride = int(render["frame_stride"])
    ref_frames = list(range(0, T, stride))
    bgcolor = tuple(sky["horizon"]) if sky else (1.0, 1.0, 1.0)
    cam, orbit_cams = cameras_for(cameras, render, compose)
    data = {}
    files = []
    fps = float(time["fps"]) / stride
    n_all = len(ref_frames) + len(orbit_cams)
    rgb, a, d = _render_view(builder, [cam] * len(ref_frames), ref_frames, bgcolor, 0, n_all)
    data.update(_arrays("reference", rgb, a, d, np.asarray(ref_frames)))
    ext = outputs["video"]
    write_video(rgb, ctx.file(f"reference.{ext}"), fps=fps)
    files.append(f"reference.{ext}")
    if orbit_cams:
        n = len(orbit_cams)
        mode = cameras["orbit"]["time"]
        if mode == "play":
            ofr = [int(round(i * (T - 1) / max(n - 1, 1))) for i in range(n)]
        else:
            ofr = [0 if mode == "start" else T - 1] * n
        rgb, a, d = _render_view(builder, orbit_cams, ofr, bgcolor, len(ref_frames), n_all)
        data.update(_arrays("orbit", rgb, a, d, np.asarray(ofr)))
        write_video(rgb, ctx.file(f"orbit.{ext}"), fps=min(float(time["fps"]), 30.0))
        files.append(f"orbit.{ext}")
    if outputs["ply"]:
        from cp4d_graph.splats import write_ply_sequence

        seq = [builder.frame(f) for f in range(0, T, int(outputs["ply_stride"]))]
        folder = ctx.file("ply/.keep").parent
        written = write_ply_sequence(seq, folder)
        files += [f"ply/{Path(p).name}" for p in written]
    ds = xr.Dataset(data, attrs={"reference_camera": _cam_attrs(cam)})
    return Artifact(
        data=ds, meta={"videos": files[: 2 if orbit_cams else 1], "files": files}, files=files
    )


def _cam_attrs(cam) -> str:
    import json

    return json.dumps({"fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "width": cam.width,
                       "height": cam.height, "world_to_camera": np.asarray(cam.world_to_camera).tolist()})  # fmt: skip


def _arrays(view, rgb, alpha, depth, frames):
    f, y, x = f"{view}_frame", f"{view}_y", f"{view}_x"
    return {
        f"{view}_rgb": (
            (f, y, x, "rgb"),
            rgb,
            {"long_name": f"{view} view, 8-bit sRGB as encoded in the video"},
        ),
        # Stored to 10 mantissa bits, a float16's precision (1e-3 relative: finer than the
        # video's 8 bits; 3 mm of depth at 3 m); 2.6x smaller than float32 (docs/engine.md).
        f"{view}_alpha": ((f, y, x), alpha, {KEEPBITS_ATTR: 10}),
        f"{view}_depth": (
            (f, y, x),
            depth,
            {
                "units": "m",
                "long_name": "expected camera-z depth (0 where alpha = 0)",
                KEEPBITS_ATTR: 10,
            },
        ),
        f"{view}_sim_frame": (
            (f,),
            frames.astype(np.int32),
            {"long_name": "simulated frame shown"},
        ),
    }
