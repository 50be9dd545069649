"""Gaussian-splat kernels: projection, rasterizers, SH colour and mesh sampling (arrays in/out).

Only ``solvers.splats.raster_torch`` imports torch; import it explicitly.
"""
