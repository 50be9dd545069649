"""Pipelines, scenes and dataset files.

A *pipeline* is an ordered set of declared nodes (each node's name is its stage name)
plus a *scene loader* that turns a scene file into a :class:`Scene`. The CLI uses the
pipeline named by ``--pipeline module:attr``, else ``$CP4D_PIPELINE``, else
:data:`cp4d_graph.defaults.DEFAULT_PIPELINE`.
"""

from __future__ import annotations

import importlib
import json
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from solvers.errors import ConfigError

from .contract import _MISSING, Node

PIPELINE_ENV = "CP4D_PIPELINE"


@dataclass(frozen=True)
class Scene:
    """One scene: its name, its parameter mapping and where relative paths resolve."""

    name: str
    params: Mapping[str, Any]
    root: Path
    source: Path | None = None

    def describe(self) -> str:
        return f"scene {self.name!r}" + (f" ({self.source})" if self.source else "")


@dataclass(frozen=True)
class SceneFailure:
    """A scene that could not be loaded; the build records it and goes on."""

    name: str
    source: Path
    error: BaseException


# (path, defaults, overrides) -> Scene; overrides win over the file, the file over defaults.
SceneLoader = Callable[[Path, Mapping[str, Any], Mapping[str, Any]], Scene]


def read_mapping(path: Path) -> dict[str, Any]:
    """Read a YAML or JSON file whose top level is a mapping (clear error otherwise)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            import yaml

            data = yaml.safe_load(text)
    except Exception as exc:  # noqa: BLE001 - parser errors vary; report them with the file
        raise ConfigError(f"{path}: not valid {path.suffix[1:] or 'YAML'}: {exc}") from exc
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping, got {type(data).__name__}")
    return data


def deep_merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` on top of ``base``; nested mappings merge, everything else replaces."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def load_scene_file(
    path: Path,
    defaults: Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> Scene:
    """The default scene loader: ``defaults`` < the YAML/JSON file < ``overrides``.

    The scene's name is its ``name`` field (an override may rename it), else the
    file's stem. Pipelines with a validated schema supply a loader with this signature.
    """
    path = Path(path).resolve()
    params = deep_merge(deep_merge(defaults or {}, read_mapping(path)), overrides or {})
    name = params.pop("name", path.stem)
    if not isinstance(name, str) or not name or "/" in name or name.startswith("."):
        raise ConfigError(f"{path}: field 'name' must be a non-empty string without '/'")
    return Scene(name=name, params=params, root=path.parent, source=path)


def lookup(params: Mapping[str, Any], dotted: str) -> Any:
    """The value at ``dotted`` (``"a.b.c"``) or the sentinel ``_MISSING``."""
    cur: Any = params
    for part in dotted.split("."):
        if isinstance(cur, Mapping) and part in cur:
            cur = cur[part]
        elif isinstance(cur, list) and part.isdigit() and int(part) < len(cur):
            cur = cur[int(part)]
        else:
            return _MISSING
    return cur


@dataclass(frozen=True)
class Pipeline:
    """An ordered set of nodes whose inputs come earlier, plus the scene loader."""

    name: str
    nodes: Sequence[Node]
    load_scene: SceneLoader = load_scene_file
    doc: str = ""
    # (scene params, Numba threads, measured rates or None) -> (line, seconds) or None:
    # what `cp4d run` prints before a stage that takes long (see nodes/estimate.py).
    estimate: Callable[..., tuple[str, float] | None] | None = None
    # store -> {solver: rate}: rates measured by the artifacts already in a store.
    calibrate: Callable[[Any], dict[str, float]] | None = None
    # {stages about to run} -> None: a local build calls it before running anything
    # (the spine compiles its renderer in a second process meanwhile: nodes/warmup.py).
    warmup: Callable[[set[str]], Any] | None = None
    _by_name: dict[str, Node] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        seen: dict[str, Node] = {}
        for n in self.nodes:
            if n.name in seen:
                raise ValueError(f"pipeline {self.name!r}: two nodes named {n.name!r}")
            for arg, up in n.inputs.items():
                if up not in seen:
                    raise ValueError(
                        f"pipeline {self.name!r}: node {n.name!r} input {arg!r} names "
                        f"{up!r}, which is not an earlier node of the pipeline"
                    )
            seen[n.name] = n
        object.__setattr__(self, "nodes", tuple(self.nodes))
        self._by_name.update(seen)

    @property
    def stages(self) -> tuple[str, ...]:
        return tuple(n.name for n in self.nodes)

    def node(self, stage: str) -> Node:
        try:
            return self._by_name[stage]
        except KeyError:
            raise ConfigError(
                f"unknown stage {stage!r}; pipeline {self.name!r} has: {', '.join(self.stages)}"
            ) from None

    def upto(self, stages: Iterable[str] | None) -> tuple[Node, ...]:
        """The named stages and everything they depend on, in pipeline order."""
        if stages is None:
            return self.nodes
        want: set[str] = set()
        todo = [self.node(s).name for s in stages]
        while todo:
            s = todo.pop()
            if s not in want:
                want.add(s)
                todo.extend(self._by_name[s].inputs.values())
        return tuple(n for n in self.nodes if n.name in want)


def load_pipeline(spec: str | None = None) -> Pipeline:
    """Import ``module:attr`` (or ``$CP4D_PIPELINE``, or the project default)."""
    from .defaults import DEFAULT_PIPELINE

    spec = spec or os.environ.get(PIPELINE_ENV) or DEFAULT_PIPELINE
    module, _, attr = spec.partition(":")
    if not module or not attr:
        raise ConfigError(f"pipeline {spec!r}: expected 'module:attribute'")
    try:
        obj = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"pipeline {spec!r}: cannot import ({exc})") from exc
    if callable(obj) and not isinstance(obj, Pipeline):
        obj = obj()
    if not isinstance(obj, Pipeline):
        raise ConfigError(f"pipeline {spec!r} is a {type(obj).__name__}, not a Pipeline")
    return obj


_DATASET_KEYS = {"name", "defaults", "scenes"}


def load_dataset(
    path: Path, pipeline: Pipeline, extra: Mapping[str, Any] | None = None
) -> tuple[list[Scene | SceneFailure], str]:
    """Read a dataset file: ``scenes`` (paths, or ``{file, overrides}``) and ``defaults``;
    ``extra`` overrides (the command line's, e.g. ``--preset``) win over every entry's.

    Scene paths are relative to the dataset file. A scene that fails to load becomes a
    :class:`SceneFailure` (the build records it and goes on); a malformed dataset file
    itself raises ``ConfigError``. Returns the scenes and the dataset's name.
    """
    path = Path(path).resolve()
    data = read_mapping(path)
    unknown = set(data) - _DATASET_KEYS
    if unknown:
        raise ConfigError(
            f"{path}: unknown field(s) {sorted(unknown)}; a dataset has {sorted(_DATASET_KEYS)}"
        )
    defaults = data.get("defaults") or {}
    if not isinstance(defaults, dict):
        raise ConfigError(f"{path}: 'defaults' must be a mapping")
    entries = data.get("scenes")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{path}: 'scenes' must be a non-empty list of scene files")
    out: list[Scene | SceneFailure] = []
    names: dict[str, Path] = {}
    for i, entry in enumerate(entries):
        overrides: Mapping[str, Any] = {}
        if isinstance(entry, dict):
            if set(entry) - {"file", "overrides"} or "file" not in entry:
                raise ConfigError(f"{path}: scenes[{i}] must be a path or {{file, overrides}}")
            overrides = entry.get("overrides") or {}
            entry = entry["file"]
        if not isinstance(entry, str):
            raise ConfigError(f"{path}: scenes[{i}] must be a path string, got {entry!r}")
        scene_path = (path.parent / entry).resolve()
        try:
            over = deep_merge(overrides, extra) if extra else overrides
            scene: Scene | SceneFailure = pipeline.load_scene(scene_path, defaults, over)
        except Exception as exc:  # noqa: BLE001 - recorded per scene, the build goes on
            name = overrides.get("name") if isinstance(overrides.get("name"), str) else None
            scene = SceneFailure(name or scene_path.stem, scene_path, exc)
        if scene.name in names:
            raise ConfigError(
                f"{path}: scene name {scene.name!r} is used by both {names[scene.name]} and "
                f"{scene_path}; give one of them another 'name'"
            )
        names[scene.name] = scene_path
        out.append(scene)
    return out, str(data.get("name", path.stem))
