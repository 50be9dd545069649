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


# Limits on what a scene document may expand to. Aliases are resolved once per path
# (every value gets its own line entry), so a few nested aliases can name billions of
# values in a 500-byte file (the "billion laughs"): the count stops that quickly. The
# depth keeps every recursive walker (merge, hashing) far from Python's recursion limit.
MAX_BYTES = 4 << 20
MAX_VALUES = 100_000
MAX_DEPTH = 64


def _expanded_size(node: yaml.Node, memo: dict[int, int]) -> int:
    """How many values ``node`` stands for once every alias is expanded, counted over the
    composed graph (each distinct node once, memoised): the refusal costs microseconds,
    not the expansion it refuses."""
    if id(node) in memo:
        return memo[id(node)]
    if isinstance(node, yaml.MappingNode):
        children = [c for pair in node.value for c in pair]
    elif isinstance(node, yaml.SequenceNode):
        children = node.value
    else:
        children = []
    memo[id(node)] = n = 1 + sum(_expanded_size(c, memo) for c in children)
    return n


def _check_expansion(node: yaml.Node, file: str) -> None:
    memo: dict[int, int] = {}
    total = _expanded_size(node, memo)
    if total <= MAX_VALUES:
        return
    # Name the largest entry (of the top-level mapping or list) as the culprit.
    where = node
    if isinstance(node, yaml.MappingNode) and node.value:
        where = max(node.value, key=lambda kv: memo[id(kv[1])])[0]
    elif isinstance(node, yaml.SequenceNode) and node.value:
        where = max(node.value, key=lambda c: memo[id(c)])
    raise YamlSyntaxError(
        file,
        where.start_mark.line + 1,
        f"the document expands to {total:,} values, more than {MAX_VALUES:,} (aliases "
        "repeated inside aliases?); a scene is much smaller: write the values out, or use "
        "fewer aliases",
    )


def _construct(
    node: yaml.Node, path: Path_, out: Marked, ctor: yaml.SafeLoader, budget: list[int]
) -> Any:
    line = node.start_mark.line + 1
    out.lines[path] = line
    budget[0] -= 1
    if budget[0] < 0:
        raise YamlSyntaxError(
            out.file,
            line,
            f"the document expands to more than {MAX_VALUES:,} values (aliases repeated inside "
            "aliases?); a scene is much smaller: write the values out, or use fewer aliases",
        )
    if len(path) > MAX_DEPTH:
        raise YamlSyntaxError(
            out.file, line, f"nested deeper than {MAX_DEPTH} levels; a scene needs a few"
        )
    if isinstance(node, yaml.MappingNode):
        result: dict[str, Any] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise YamlSyntaxError(
                    out.file,
                    key_node.start_mark.line + 1,
                    "a mapping key must be a plain value (a name), not a list or a mapping",
                )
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
            result[key] = _construct(value_node, path + (key,), out, ctor, budget)
        return result
    if isinstance(node, yaml.SequenceNode):
        return [_construct(v, path + (i,), out, ctor, budget) for i, v in enumerate(node.value)]
    try:
        return ctor.construct_object(node, deep=True)
    except (ValueError, OverflowError) as exc:  # a 5000-digit int, a timestamp out of range
        what = "a number too large to read" if node.tag.endswith(":int") else f"unreadable ({exc})"
        raise YamlSyntaxError(out.file, line, f"value {node.value[:40]!r}...: {what}") from None


def _line_of(text: str, index: int) -> int:
    return text.count("\n", 0, max(index, 0)) + 1


def load_marked(text: str, file: str = "<string>") -> Marked:
    """Parse one YAML document into values and a line map.

    Every failure is a :class:`YamlSyntaxError` naming the file (and the line where
    known): syntax, non-printable characters, aliases expanding past ``MAX_VALUES``,
    nesting deeper than ``MAX_DEPTH``, more than ``MAX_BYTES`` of text."""
    out = Marked(value=None, file=file)
    if len(text) > MAX_BYTES:
        raise YamlSyntaxError(
            file, None, f"{len(text):,} characters; a scene file is at most {MAX_BYTES:,}"
        )
    loader = None
    try:
        loader = _Loader(text)  # the reader checks the characters here: inside the try
        node = loader.get_single_node()
        if node is None:
            out.value = None
            return out
        _check_expansion(node, file)
        out.value = _construct(node, (), out, loader, [MAX_VALUES])
    except yaml.reader.ReaderError as exc:
        ch = exc.character
        where = f"character U+{ord(ch) if isinstance(ch, str) else ch:04X}"
        raise YamlSyntaxError(
            file,
            _line_of(text, exc.position),
            f"{where} that YAML does not allow (a control character?); a scene file is "
            "printable UTF-8 text",
        ) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        raise YamlSyntaxError(file, line, f"invalid YAML: {exc.problem or exc}") from None
    except yaml.YAMLError as exc:
        raise YamlSyntaxError(file, None, f"invalid YAML: {exc}") from None
    except RecursionError:
        raise YamlSyntaxError(
            file,
            None,
            f"nested too deeply to parse; a scene needs a few levels (at most {MAX_DEPTH})",
        ) from None
    finally:
        if loader is not None:
            loader.dispose()
    return out


def read_text_file(path: str | Path, what: str = "scene file") -> str:
    """A file's UTF-8 text, or YamlSyntaxError naming the file (and line) and the fix:
    missing, a directory, unreadable, too large, or not UTF-8 text."""
    p = Path(path)
    try:
        if p.is_dir():
            raise YamlSyntaxError(str(p), None, f"is a directory; give a {what} (.yaml)")
        if p.stat().st_size > MAX_BYTES:
            raise YamlSyntaxError(
                str(p), None, f"{p.stat().st_size:,} bytes; a {what} is at most {MAX_BYTES:,}"
            )
        data = p.read_bytes()
    except FileNotFoundError:
        hint = (
            "; this looks like a text prompt, but the text pipeline is not built yet: give "
            "a scene file (see examples/)"
            if " " in p.name and not p.suffix
            else " (check the path)"
        )
        raise YamlSyntaxError(str(p), None, f"{what} not found{hint}") from None
    except OSError as exc:
        raise YamlSyntaxError(str(p), None, f"cannot read: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise YamlSyntaxError(
            str(p), line, f"not UTF-8 text (byte {exc.start}); a {what} is YAML text"
        ) from None


def load_marked_file(path: str | Path) -> Marked:
    """Read and parse a YAML file (errors name the file)."""
    return load_marked(read_text_file(path), str(path))
