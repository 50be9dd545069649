"""Stage III, automated 4D scene composition: each foreground object's scale S and position P
(arrays in, arrays out; see ``solvers.compose.placement``)."""

from solvers.compose.placement import (
    MODES,
    RASTERIZER,
    Result,
    Settings,
    View,
    camera_extents,
    frustum_scale,
    init_P,
    init_placement,
    optimise_placement,
    placed_splats,
    render_composite,
    snap_to_support,
)

__all__ = [
    "MODES", "RASTERIZER", "Result", "Settings", "View", "camera_extents", "frustum_scale",
    "init_P", "init_placement", "optimise_placement", "placed_splats", "render_composite",
    "snap_to_support",
]  # fmt: skip
