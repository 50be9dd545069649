"""YAML parsed with its node marks, so every validation error can name the file line.

PyYAML's ``compose`` gives a node tree whose nodes carry ``start_mark``; we turn it into
plain Python values (scalars resolved by the safe constructor) plus a map from the path
of every value to its 1-based line.  Duplicate keys, which PyYAML silently lets the last
one win, are reported here because a duplicated ``E:`` is exactly the kind of edit that
would otherwise be silently ignored.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

Path_ = tuple[str | int, ...]


@dataclass
class Marked:
    """A parsed YAML document: plain values plus the line of every path in it."""

    value: Any
    file: str
    lines: dict[Path_, int] = field(default_factory=dict)
    key_lines: dict[Path_, int] = field(default_factory=dict)

    def line(self, path: Path_) -> int | None:
        """Line of the value at ``path``, or of its nearest ancestor that has one."""
        p = tuple(path)
        while True:
            if p in self.lines:
                return self.lines[p]
            if not p:
                return None
            p = p[:-1]


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads YAML 1.2 floats such as ``1e5`` (PyYAML's 1.1 rules make
    that a string, which would turn ``E: 1e5`` into a type error)."""


_FLOAT = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)
_Loader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag != "tag:yaml.org,2002:float"]
    for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))


class YamlSyntaxError(ValueError):
    """The file is not valid YAML (names file and line)."""

    def __init__(self, file: str, line: int | None, message: str) -> None:
        super().__init__(f"{file}:{line}: {message}" if line else f"{file}: {message}")
        self.file, self.line, self.message = file, line, message


def _construct(node: yaml.Node, path: Path_, out: Marked, ctor: yaml.SafeLoader) -> Any:
    out.lines[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        result: dict[str, Any] = {}
        for key_node, value_node in node.value:
            key = ctor.construct_object(key_node, deep=True)
            if not isinstance(key, str):
                key = str(key)
            if key in result:
                raise YamlSyntaxError(
                    out.file,
                    key_node.start_mark.line + 1,
                    f"duplicate key {key!r} (first at line {out.key_lines[path + (key,)]}); "
                    "remove one of them",
                )
            out.key_lines[path + (key,)] = key_node.start_mark.line + 1
            result[key] = _construct(value_node, path + (key,), out, ctor)
        return result
    if isinstance(node, yaml.SequenceNode):
        return [_construct(v, path + (i,), out, ctor) for i, v in enumerate(node.value)]
    return ctor.construct_object(node, deep=True)


def load_marked(text: str, file: str = "<string>") -> Marked:
    """Parse one YAML document into values and a line map."""
    out = Marked(value=None, file=file)
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            out.value = None
            return out
        out.value = _construct(node, (), out, loader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        raise YamlSyntaxError(file, line, f"invalid YAML: {exc.problem or exc}") from None
    except yaml.YAMLError as exc:
        raise YamlSyntaxError(file, None, f"invalid YAML: {exc}") from None
    finally:
        loader.dispose()
    return out


def load_marked_file(path: str | Path) -> Marked:
    """Read and parse a YAML file (errors name the file)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileNotFoundError(f"scene file not found: {p}") from None
    return load_marked(text, str(p))
