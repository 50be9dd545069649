"""Scene files: YAML schema, validation with file lines, presets and typed scenes."""

from cp4d_graph.scene.load import SceneError, SceneIssue, load_scene, loads_scene
from cp4d_graph.scene.presets import PRESET_NAMES, PRESETS
from cp4d_graph.scene.schema import Scene, SceneObject

__all__ = [
    "PRESETS",
    "PRESET_NAMES",
    "Scene",
    "SceneError",
    "SceneIssue",
    "SceneObject",
    "load_scene",
    "loads_scene",
]
