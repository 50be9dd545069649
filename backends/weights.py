"""Local weights for the model backends: checking a weights directory, and the one loader of
raw tensors (safetensors, or ``torch.load(weights_only=True)``; never a pickle of objects).

No hub is reachable: every model backend loads from a local directory given by the scene.
"""

from __future__ import annotations

import os
from pathlib import Path

from solvers.errors import ConfigError


def weights_dir(path, backend: str, required: tuple[str, ...] = ()) -> Path:
    """The weights directory ``path`` of ``backend``, checked: it exists, is readable and
    holds the ``required`` files. The error names the path and the backend."""
    if path is None:
        raise ConfigError(
            f"backend {backend!r} needs a local weights directory; set its 'path' "
            "(backends.<role>.path in the scene)"
        )
    p = Path(path).expanduser()
    if not p.is_dir():
        raise ConfigError(
            f"backend {backend!r}: weights directory {str(p)!r} does not exist or is not a "
            "directory; point backends.<role>.path at a save_pretrained folder"
        )
    if not os.access(p, os.R_OK | os.X_OK):
        raise ConfigError(f"backend {backend!r}: weights directory {str(p)!r} is not readable")
    for name in required:
        f = p / name
        if not f.is_file() or not os.access(f, os.R_OK):
            raise ConfigError(
                f"backend {backend!r}: weights directory {str(p)!r} has no readable {name}; "
                "is it a save_pretrained folder of this model?"
            )
    return p


def load_tensors(path) -> dict:
    """Tensors of one weights file: ``.safetensors`` through safetensors, anything else
    through ``torch.load(weights_only=True)`` (plain tensors only, no code runs)."""
    p = Path(path)
    if p.suffix == ".safetensors":
        from safetensors.torch import load_file

        return load_file(str(p))
    import torch

    return torch.load(str(p), map_location="cpu", weights_only=True)
