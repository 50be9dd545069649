"""Gaussian splats in the graph: the xarray data model, PLY I/O, meshes, cameras, rendering, video.

Names are resolved lazily so that importing this package (and ``cp4d --help``) stays cheap:
torch is only imported by ``solvers.splats.raster_torch``, trimesh only by the mesh functions.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "make_splats": "model",
    "validate_splats": "model",
    "transform_splats": "model",
    "deform_splats": "model",
    "concat_splats": "model",
    "splat_arrays": "model",
    "quat_multiply": "model",
    "rotmat_to_quat": "model",
    "read_splats": "ply",
    "write_splats": "ply",
    "read_point_cloud": "ply",
    "write_ply_sequence": "ply",
    "load_mesh": "mesh",
    "splats_from_mesh": "mesh",
    "sample_surface": "mesh",
    "sample_volume": "mesh",
    "primitive_splats": "mesh",
    "primitive_mesh": "mesh",
    "Camera": "cameras",
    "look_at": "cameras",
    "orbit": "cameras",
    "off_axis_orbit": "cameras",
    "arc": "cameras",
    "dolly": "cameras",
    "trajectory": "cameras",
    "render": "render",
    "render_sequence": "render",
    "RenderResult": "render",
    "write_video": "video",
    "grid_frames": "video",
    "to_uint8": "video",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'cp4d_graph.splats' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"cp4d_graph.splats.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
