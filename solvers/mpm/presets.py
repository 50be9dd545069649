"""Speed/accuracy presets: resolution, CFL numbers and the per-frame substep budget.

The error and time each preset buys are measured by benchmarks/mpm_tradeoff.py (table in
docs/mpm.md).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ..errors import ConfigError


@dataclass(frozen=True)
class Preset:
    """cells_across: grid cells across the smallest MPM object's smallest extent (sets dx).
    ppc: particles per cell per axis. cfl: max particle speed * dt / dx. wave_cfl: the
    elastic bound dt <= wave_cfl * dx / c_p. max_substeps: per-frame budget (checked before
    running). max_grid_nodes: cap on the dense grid (checked before allocating)."""

    name: str
    cells_across: int
    ppc: int = 2
    cfl: float = 0.4
    wave_cfl: float = 0.4
    max_substeps: int = 2000
    max_grid_nodes: int = 8_000_000
    bound: int = 3

    def __post_init__(self) -> None:
        if self.cells_across < 2:
            raise ConfigError(
                f"preset {self.name!r}: cells_across={self.cells_across} must be >= 2"
            )
        if self.ppc < 1:
            raise ConfigError(f"preset {self.name!r}: ppc={self.ppc} must be >= 1")
        for f in ("cfl", "wave_cfl"):
            v = getattr(self, f)
            if not 0.0 < v <= 1.0:
                raise ConfigError(f"preset {self.name!r}: {f}={v} must be in (0, 1]")
        if self.max_substeps < 1:
            raise ConfigError(
                f"preset {self.name!r}: max_substeps={self.max_substeps} must be >= 1"
            )

    def with_(self, **changes) -> Preset:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


PRESETS: dict[str, Preset] = {
    "draft": Preset(
        "draft",
        cells_across=8,
        ppc=2,
        cfl=0.5,
        wave_cfl=0.5,
        max_substeps=1000,
        max_grid_nodes=2_000_000,
    ),
    "standard": Preset(
        "standard",
        cells_across=16,
        ppc=2,
        cfl=0.4,
        wave_cfl=0.4,
        max_substeps=4000,
        max_grid_nodes=8_000_000,
    ),
    "high": Preset(
        "high",
        cells_across=32,
        ppc=2,
        cfl=0.3,
        wave_cfl=0.3,
        max_substeps=16000,
        max_grid_nodes=40_000_000,
    ),
}


def get_preset(preset: str | Preset) -> Preset:
    if isinstance(preset, Preset):
        return preset
    if preset not in PRESETS:
        raise ConfigError(f"preset={preset!r} is not one of {sorted(PRESETS)} (or pass a Preset)")
    return PRESETS[preset]
