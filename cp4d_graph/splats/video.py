"""Writing rendered frames: mp4 (H.264 via imageio-ffmpeg), GIF, PNG frames, and view grids."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from solvers.errors import ConfigError


def to_uint8(frames) -> np.ndarray:
    """Float frames in [0, 1] (or uint8) -> uint8, clipped. Shape kept."""
    a = np.asarray(frames)
    if a.dtype == np.uint8:
        return a
    if not np.isfinite(a).all():
        raise ConfigError("video: frames contain NaN or inf; the renderer output is corrupt")
    return (np.clip(a, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def _check_frames(frames) -> np.ndarray:
    a = to_uint8(frames)
    if a.ndim == 3:
        a = np.repeat(a[..., None], 3, axis=-1)
    if a.ndim != 4 or a.shape[-1] not in (3, 4) or len(a) == 0:
        raise ConfigError(
            f"video: frames must be (T, H, W, 3) or (T, H, W), got shape {np.shape(frames)}"
        )
    return a


def write_video(frames, path, fps: float = 24.0, *, quality: int = 8) -> Path:
    """Write frames (T, H, W, 3) in [0, 1] or uint8 to ``path``.

    ``.mp4``: H.264 (yuv420p, so odd sizes are padded to even by one black pixel). ``.gif``:
    looping GIF. A path with no suffix: a folder of ``frame_00000.png`` files. Returns the path.
    The file is written next to its final name and moved into place, so an existing file is
    only replaced by a complete one.
    """
    import imageio.v2 as imageio

    a = _check_frames(frames)
    path = Path(path)
    if not fps > 0:
        raise ConfigError(f"write_video: fps must be > 0, got {fps}")
    suffix = path.suffix.lower()
    if suffix == "":
        path.mkdir(parents=True, exist_ok=True)
        for i, f in enumerate(a):
            imageio.imwrite(path / f"frame_{i:05d}.png", f)
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.partial{path.suffix}")
    if suffix == ".mp4":
        T, H, W = a.shape[:3]
        pad = np.zeros((T, H + H % 2, W + W % 2, a.shape[3]), np.uint8)
        pad[:, :H, :W] = a
        with imageio.get_writer(
            tmp, fps=fps, codec="libx264", quality=quality, pixelformat="yuv420p",
            macro_block_size=1, ffmpeg_log_level="error",
        ) as w:  # fmt: skip
            for f in pad[..., :3]:
                w.append_data(f)
    elif suffix == ".gif":
        imageio.mimsave(tmp, list(a[..., :3]), duration=1000.0 / fps, loop=0)
    elif suffix == ".png" and len(a) == 1:
        imageio.imwrite(tmp, a[0])
    else:
        raise ConfigError(
            f"write_video: unsupported target {path.name!r}; use .mp4, .gif, .png (one frame) "
            "or a folder path without suffix for PNG frames"
        )
    tmp.replace(path)
    return path


def grid_frames(videos: Sequence, ncols: int | None = None, pad: int = 0, pad_value: float = 1.0):
    """Lay several views out side by side: videos (V, T, H, W, 3) -> (T, rows*H, cols*W, 3).

    One row by default. Views must share T, H and W; empty cells are filled with ``pad_value``.
    """
    v = [np.asarray(x) for x in videos]
    if not v:
        raise ConfigError("grid_frames: no videos given")
    shape = v[0].shape
    for i, x in enumerate(v):
        if x.shape != shape:
            raise ConfigError(f"grid_frames: view {i} has shape {x.shape}, view 0 has {shape}")
    if len(shape) == 3:  # single frames -> one-frame videos
        v = [x[None] for x in v]
        shape = v[0].shape
    T, H, W, C = shape
    ncols = len(v) if ncols is None else int(ncols)
    nrows = -(-len(v) // ncols)
    fill = np.uint8(pad_value * 255) if v[0].dtype == np.uint8 else pad_value
    out = np.full(
        (T, nrows * H + (nrows - 1) * pad, ncols * W + (ncols - 1) * pad, C), fill, v[0].dtype
    )
    for i, x in enumerate(v):
        r, c = divmod(i, ncols)
        out[:, r * (H + pad) : r * (H + pad) + H, c * (W + pad) : c * (W + pad) + W] = x
    return out
