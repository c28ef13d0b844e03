"""The one YAML reader of servostack: ``safe_load`` semantics, YAML 1.2 scalars, bounded documents.

PyYAML implements YAML 1.1, where ``1e-3`` is a string, ``yes`` is true and ``017`` is octal.
Configs are read with the YAML 1.2 core schema instead (YAML 1.2.2, section 10.3.2): ``1e-3`` and
``1.0e308`` are floats, ``0o17`` and ``0x1f`` integers, only ``true``/``false`` are booleans and
only ``null``/``~``/empty is null; timestamps and the other 1.1 types (``!!binary``, ``!!set``,
``!!omap``) are not constructed.  Duplicate keys are refused (YAML 1.2 requires unique keys; PyYAML
keeps the last one).

Every document is bounded while it is composed, before a Python object exists (``stack.limits``):
nesting depth, number of nodes, digits of an integer, length of a string, NUL bytes; and, after
composing, the size and depth the document would have with every alias expanded (a
"billion laughs" alias bomb is ~250 bytes and expands to 10⁹ nodes).  Every error is a
:class:`~stack.errors.ConfigError` naming the key path inside the document.
"""
from __future__ import annotations

import re
from typing import Any

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from stack import limits
from stack.errors import ConfigError

_INT, _FLOAT, _BOOL = "tag:yaml.org,2002:int", "tag:yaml.org,2002:float", "tag:yaml.org,2002:bool"
_STR, _MERGE = "tag:yaml.org,2002:str", "tag:yaml.org,2002:merge"
_INT_RE = re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$")
_FLOAT_RE = re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
                       r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$")
_BOOL_RE = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$")
_DROPPED = {_INT, _FLOAT, _BOOL, "tag:yaml.org,2002:timestamp", "tag:yaml.org,2002:value"}


class _LimitError(Exception):
    """A bound was exceeded at ``path`` (a key path inside the document)."""

    def __init__(self, message: str, path: str) -> None:
        super().__init__(message)
        self.path = path


def _join(path: str, part: str) -> str:
    if part.startswith("["):
        return path + part
    return f"{path}.{part}" if path else part


class Loader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 core-schema scalars, unique keys and bounded composition."""

    yaml_implicit_resolvers = {first: [(tag, rx) for tag, rx in resolvers if tag not in _DROPPED]
                               for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
    yaml_constructors = {tag: fn for tag, fn in yaml.SafeLoader.yaml_constructors.items()
                         if tag not in ("tag:yaml.org,2002:timestamp", "tag:yaml.org,2002:binary",
                                        "tag:yaml.org,2002:set", "tag:yaml.org,2002:omap",
                                        "tag:yaml.org,2002:pairs")}

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._path: list[str] = []
        self._nodes = 0

    # -- composition, bounded ------------------------------------------------------------------

    def _where(self) -> str:
        out = ""
        for part in self._path[:8]:
            out = _join(out, part)
        return out + ("..." if len(self._path) > 8 else "")

    def compose_node(self, parent: Node | None, index: Any) -> Node:  # type: ignore[override]
        if isinstance(index, int):
            part = f"[{index}]"
        elif isinstance(index, ScalarNode):
            part = limits.clip(index.value, 40)
        else:
            part = None
        if part is not None:
            self._path.append(part)
        try:
            if len(self._path) >= limits.MAX_DEPTH:
                raise _LimitError(f"nested deeper than {limits.MAX_DEPTH} levels", self._where())
            self._nodes += 1
            if self._nodes > limits.MAX_NODES:
                raise _LimitError(f"the document has more than {limits.MAX_NODES} nodes", self._where())
            node = super().compose_node(parent, index)
            if isinstance(node, ScalarNode):
                self._check_scalar(node, index is None and parent is not None)
            elif isinstance(node, MappingNode):
                self._check_unique(node)
            return node
        finally:
            if part is not None:
                self._path.pop()

    def _check_scalar(self, node: ScalarNode, is_key: bool) -> None:
        value = node.value
        where = self._where()
        if is_key:
            where = _join(where, limits.clip(value, 40))
        if "\x00" in value:
            raise _LimitError("a string must not contain a NUL byte", where)
        if len(value) > limits.MAX_STRING_CHARS:
            raise _LimitError(f"a string of {len(value)} characters, over the limit of "
                              f"{limits.MAX_STRING_CHARS}", where)
        if node.tag == _INT:
            digits = value.lstrip("+-")
            if len(digits) > limits.MAX_INT_DIGITS:
                raise _LimitError(f"an integer of {len(digits)} digits, over the limit of "
                                  f"{limits.MAX_INT_DIGITS}", where)

    def _check_unique(self, node: MappingNode) -> None:
        seen: set[tuple[str, str]] = set()
        for key, _ in node.value:
            if key.tag == _MERGE or not isinstance(key, ScalarNode):
                continue
            ident = (key.tag, key.value)
            if ident in seen:
                mark = key.start_mark
                raise _LimitError(f"duplicate key (again at line {mark.line + 1}, column {mark.column + 1})",
                                  _join(self._where(), limits.clip(key.value, 40)))
            seen.add(ident)

    # -- scalars: YAML 1.2 core schema ----------------------------------------------------------

    def construct_yaml_int(self, node: ScalarNode) -> int:  # type: ignore[override]
        value = node.value
        if value.startswith("0o"):
            return int(value[2:], 8)
        if value.startswith("0x"):
            return int(value[2:], 16)
        return int(value)

    def construct_yaml_float(self, node: ScalarNode) -> float:  # type: ignore[override]
        value = node.value.lower()
        if value.endswith(".inf"):
            return float("-inf") if value.startswith("-") else float("inf")
        if value == ".nan":
            return float("nan")
        return float(value)

    def construct_yaml_bool(self, node: ScalarNode) -> bool:  # type: ignore[override]
        return node.value.lower() == "true"


Loader.add_implicit_resolver(_BOOL, _BOOL_RE, list("tTfF"))
Loader.add_implicit_resolver(_INT, _INT_RE, list("-+0123456789"))
Loader.add_implicit_resolver(_FLOAT, _FLOAT_RE, list("-+.0123456789"))
Loader.add_constructor(_INT, Loader.construct_yaml_int)
Loader.add_constructor(_FLOAT, Loader.construct_yaml_float)
Loader.add_constructor(_BOOL, Loader.construct_yaml_bool)


def _expanded(root: Node) -> None:
    """Refuse a document whose alias-expanded size or depth exceeds the limits (memoised walk:
    the work is proportional to the composed nodes, never to the expansion)."""
    size: dict[int, int] = {}
    height: dict[int, int] = {}
    cap = limits.MAX_NODES + 1

    def children(node: Node) -> list[tuple[str, Node]]:
        if isinstance(node, SequenceNode):
            return [(f"[{i}]", c) for i, c in enumerate(node.value)]
        if isinstance(node, MappingNode):
            out = []
            for k, v in node.value:
                name = limits.clip(k.value, 40) if isinstance(k, ScalarNode) else "<key>"
                out += [(name, k), (name, v)]
            return out
        return []

    def walk(node: Node, level: int) -> None:
        key = id(node)
        if key in size:
            if size[key] < 0:            # on the current path: a recursive alias
                raise _LimitError("a recursive alias (a node that contains itself)", "")
            if level + height[key] > limits.MAX_DEPTH:
                raise _LimitError(f"nested deeper than {limits.MAX_DEPTH} levels once its aliases are "
                                  "expanded", "")
            return
        if level > limits.MAX_DEPTH:
            raise _LimitError(f"nested deeper than {limits.MAX_DEPTH} levels once its aliases are expanded", "")
        size[key] = -1
        total, h = 1, 0
        for _, child in children(node):
            walk(child, level + 1)
            total = min(cap, total + size[id(child)])
            h = max(h, 1 + height[id(child)])
        size[key], height[key] = total, h

    try:
        walk(root, 0)
    except _LimitError as exc:
        raise _LimitError(str(exc), _blame(root, size, height)) from None
    if size[id(root)] > limits.MAX_NODES:
        raise _LimitError(f"expands to more than {limits.MAX_NODES} nodes (YAML aliases)",
                          _blame(root, size, height))


def _blame(root: Node, size: dict[int, int], height: dict[int, int]) -> str:
    """The key path of the value that is too big (or too deep): down through the mapping keys while
    one value alone exceeds the limit, and at most one sequence index further."""
    path, node = "", root
    for _ in range(limits.MAX_DEPTH):
        if isinstance(node, SequenceNode):
            kids = [(f"[{i}]", c) for i, c in enumerate(node.value)]
        elif isinstance(node, MappingNode):
            kids = [(limits.clip(k.value, 40) if isinstance(k, ScalarNode) else "<key>", v) for k, v in node.value]
        else:
            break
        known = [(n, c) for n, c in kids if id(c) in size]
        if not known:
            break
        name, child = max(known, key=lambda nc: (abs(size[id(nc[1])]), height.get(id(nc[1]), 0)))
        too_big = abs(size[id(child)]) > limits.MAX_NODES or size[id(child)] < 0
        too_deep = height.get(id(child), 0) + len(path.split(".")) > limits.MAX_DEPTH
        if not (too_big or too_deep) and path:
            break
        path = _join(path, name)
        if isinstance(node, SequenceNode):
            break
        node = child
    return path


def load_yaml(text: str | bytes, *, key: str, source: str, prefix: str = "") -> Any:
    """Parse one YAML document (bounded, YAML 1.2 scalars, unique keys); ``None`` if it is empty.

    Errors are ConfigError: a bound names the key path inside the document (prefixed by ``prefix``),
    a syntax error names ``key`` and gives the line and column in ``source``.
    """
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise ConfigError(f"{source}: not UTF-8 text (byte {exc.start})", key) from None
    loader = None
    try:
        loader = Loader(text)            # the reader refuses non-printable characters here
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded(node)
        return loader.construct_document(node)
    except _LimitError as exc:
        path = _join(prefix, exc.path) if prefix and exc.path else (exc.path or prefix or key)
        raise ConfigError(f"{exc} (in {source})", path) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or getattr(exc, "reason", None) or "invalid YAML"
        raise ConfigError(f"{source}: {limits.clip(str(problem), 120)}{where}", prefix or key) from None
    except (ValueError, OverflowError, RecursionError) as exc:   # defensive: never a traceback
        raise ConfigError(f"{source}: cannot read the YAML: {type(exc).__name__}", prefix or key) from None
    finally:
        if loader is not None:
            loader.dispose()


class Dumper(yaml.SafeDumper):
    """SafeDumper that quotes exactly what :class:`Loader` would not read back as a string
    (a string ``1e-3`` is quoted; YAML 1.1's ``yes`` need not be)."""

    yaml_implicit_resolvers = Loader.yaml_implicit_resolvers


def dump_yaml(doc: Any) -> str:
    """``doc`` as YAML that :func:`load_yaml` reads back to an equal value."""
    return yaml.dump(doc, Dumper=Dumper, sort_keys=False, allow_unicode=True)
