"""MLS-MPM solver (Numba): elastic, plastic, granular and snow objects on one grid.

numpy arrays in and out, no graph imports. See docs/mpm.md for the API, the data
contracts and the measured accuracy / speed tables.
"""

from .constitutive import svd3
from .gaussians import GaussianFollower, deform_covariances, polar_rotation
from .materials import (
    ElasticMaterial,
    GranularMaterial,
    JFluidMaterial,
    PlasticMaterial,
    SnowMaterial,
)
from .presets import PRESETS, Preset, get_preset
from .shapes import Box, Cylinder, GaussianShape, MeshShape, ParticleShape, Sphere
from .simulator import Domain, FrameOutput, MPMObject, MPMSimulator, Plan, plan_domain

__all__ = [
    "PRESETS",
    "Box",
    "Cylinder",
    "Domain",
    "ElasticMaterial",
    "FrameOutput",
    "GaussianFollower",
    "GaussianShape",
    "GranularMaterial",
    "JFluidMaterial",
    "MPMObject",
    "MPMSimulator",
    "MeshShape",
    "ParticleShape",
    "Plan",
    "PlasticMaterial",
    "Preset",
    "SnowMaterial",
    "Sphere",
    "deform_covariances",
    "get_preset",
    "plan_domain",
    "polar_rotation",
    "svd3",
]
