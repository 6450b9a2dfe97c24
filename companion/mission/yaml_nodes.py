"""YAML node walking with line numbers for the mission loader.

`YamlContext` (the file being read) and `NodeMap` (one mapping node, its dotted path and the
keys it allows) turn composed YAML nodes into checked values, and every error into a
`MissionError` naming `file:line: field`. Pure: no I/O (the loader reads the file).
"""

from __future__ import annotations

import math
import re
from typing import Any, Literal, overload

import yaml
from yaml.constructor import SafeConstructor

from companion.mission.schema import MissionError
from companion.model.state import Vec3

NULL_TAG = "tag:yaml.org,2002:null"
NUM_RE = re.compile(r"^[-+]?(\d[\d_]*)?\.?\d*([eE][-+]?\d+)?$")


class YamlContext:
    def __init__(self, file: str) -> None:
        self.file = file
        self.constructor = SafeConstructor()

    def error(self, node: yaml.Node | None, field: str, message: str) -> MissionError:
        line = node.start_mark.line + 1 if node is not None else None
        return MissionError(self.file, line, field, message)

    def value(self, node: yaml.Node, field: str = "<yaml>") -> Any:
        try:
            return self.constructor.construct_object(node, deep=True)
        except yaml.YAMLError as exc:  # e.g. an unknown !!tag
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            raise self.error(node, field, f"cannot read this value: {problem}") from None


def join_field(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


class NodeMap:
    """A mapping node: checks keys against `allowed`, reads typed values with their lines."""

    def __init__(
        self, ctx: YamlContext, node: yaml.Node, path: str, allowed: tuple[str, ...] | frozenset[str]
    ):
        self.ctx, self.node, self.path = ctx, node, path
        if not isinstance(node, yaml.MappingNode):
            raise ctx.error(node, path or "<top>", f"expected a mapping, got {node_kind(ctx, node)}")
        self.items: dict[str, tuple[yaml.Node, yaml.Node]] = {}
        for k, v in node.value:
            if not isinstance(k, yaml.ScalarNode):
                raise ctx.error(k, path or "<top>", "keys must be plain names")
            key = str(k.value)
            if key in self.items:
                first = self.items[key][0].start_mark.line + 1
                raise ctx.error(k, join_field(path, key), f"duplicate key (first given on line {first})")
            if key not in allowed:
                raise ctx.error(
                    k, join_field(path, key), f"unknown key (allowed here: {', '.join(sorted(allowed))})"
                )
            self.items[key] = (k, v)

    def __contains__(self, key: str) -> bool:
        return key in self.items

    def key_node(self, key: str) -> yaml.Node:
        return self.items[key][0] if key in self.items else self.node

    def raw(self, key: str) -> yaml.Node | None:
        return self.items[key][1] if key in self.items else None

    def given(self, key: str, nullable: bool) -> tuple[bool, yaml.Node | None]:
        """(given, node): an absent key is (False, None), an explicit null where null is
        allowed (True, None), anything else (True, its node) for the caller to check."""
        n = self.raw(key)
        if n is None:
            return False, None
        if nullable and n.tag == NULL_TAG:
            return True, None
        return True, n

    def f(self, key: str) -> str:
        return join_field(self.path, key)

    @overload
    def num(
        self, key: str, default: float, *, lo: float | None = None, hi: float | None = None,
        lo_open: bool = False, nullable: Literal[False] = False,
    ) -> float: ...
    @overload
    def num(
        self, key: str, default: float | None, *, lo: float | None = None, hi: float | None = None,
        lo_open: bool = False, nullable: bool = False,
    ) -> float | None: ...
    def num(
        self,
        key: str,
        default: float | None,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        nullable: bool = False,
    ) -> float | None:
        given, n = self.given(key, nullable)
        if n is None:
            return None if given else default
        x = as_number(self.ctx, n, self.f(key))
        check_range(self.ctx, n, self.f(key), x, lo, hi, lo_open)
        return x

    def integer(self, key: str, default: int, lo: int, hi: int) -> int:
        n = self.raw(key)
        if n is None:
            return default
        v = self.ctx.value(n, self.f(key))
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.ctx.error(n, self.f(key), f"expected an integer, got {show_node(n)}")
        if not lo <= v <= hi:
            raise self.ctx.error(n, self.f(key), f"{v} is out of range ({lo}..{hi})")
        return v

    @overload
    def vec3(self, key: str, default: Vec3, *, nullable: Literal[False] = False) -> Vec3: ...
    @overload
    def vec3(self, key: str, default: Vec3 | None, *, nullable: bool = False) -> Vec3 | None: ...
    def vec3(self, key: str, default: Vec3 | None, *, nullable: bool = False) -> Vec3 | None:
        given, n = self.given(key, nullable)
        if n is None:
            return None if given else default
        return as_vec3(self.ctx, n, self.f(key))

    def boolean(self, key: str, default: bool) -> bool:
        n = self.raw(key)
        if n is None:
            return default
        v = self.ctx.value(n, self.f(key))
        if not isinstance(v, bool):
            raise self.ctx.error(n, self.f(key), f"expected true or false, got {show_node(n)}")
        return v

    @overload
    def string(
        self, key: str, default: str, *, choices: tuple[str, ...] | None = None,
        nullable: Literal[False] = False,
    ) -> str: ...
    @overload
    def string(
        self, key: str, default: str | None, *, choices: tuple[str, ...] | None = None, nullable: bool = False
    ) -> str | None: ...
    def string(
        self, key: str, default: str | None, *, choices: tuple[str, ...] | None = None, nullable: bool = False
    ) -> str | None:
        given, n = self.given(key, nullable)
        if n is None:
            return None if given else default
        if not isinstance(n, yaml.ScalarNode) or n.tag != "tag:yaml.org,2002:str" or not n.value:
            raise self.ctx.error(n, self.f(key), f"expected a non-empty string, got {show_node(n)}")
        if choices is not None and n.value not in choices:
            raise self.ctx.error(n, self.f(key), f"must be one of {', '.join(choices)}, got {n.value!r}")
        return str(n.value)

    def sub(self, key: str, allowed: tuple[str, ...] | frozenset[str]) -> NodeMap | None:
        n = self.raw(key)
        if n is None or n.tag == NULL_TAG:
            return None
        return NodeMap(self.ctx, n, self.f(key), allowed)


def node_kind(ctx: YamlContext, node: yaml.Node) -> str:
    if isinstance(node, yaml.MappingNode):
        return "a mapping"
    if isinstance(node, yaml.SequenceNode):
        return "a list"
    return show_node(node)


def show_node(node: yaml.Node) -> str:
    if isinstance(node, yaml.ScalarNode):
        if node.tag == NULL_TAG:
            return "null"
        return repr(node.value) if node.tag == "tag:yaml.org,2002:str" else str(node.value)
    return "a mapping" if isinstance(node, yaml.MappingNode) else "a list"


def as_number(ctx: YamlContext, n: yaml.Node, field: str) -> float:
    if not isinstance(n, yaml.ScalarNode) or n.tag not in (
        "tag:yaml.org,2002:int",
        "tag:yaml.org,2002:float",
    ):
        hint = (
            " (quoted?)" if isinstance(n, yaml.ScalarNode) and NUM_RE.match(str(n.value)) and n.value else ""
        )
        raise ctx.error(n, field, f"expected a number, got {show_node(n)}{hint}")
    x = float(ctx.value(n, field))
    if not math.isfinite(x):
        raise ctx.error(n, field, f"must be finite, got {n.value}")
    return x


def check_range(
    ctx: YamlContext, n: yaml.Node, field: str, x: float, lo: float | None, hi: float | None, lo_open: bool
) -> None:
    if lo is not None and (x <= lo if lo_open else x < lo):
        raise ctx.error(n, field, f"{x:g} is out of range (must be {'>' if lo_open else '>='} {lo:g})")
    if hi is not None and x > hi:
        raise ctx.error(n, field, f"{x:g} is out of range (must be <= {hi:g})")


def as_vec3(ctx: YamlContext, n: yaml.Node, field: str) -> Vec3:
    if not isinstance(n, yaml.SequenceNode) or len(n.value) != 3:
        got = f"{len(n.value)} items" if isinstance(n, yaml.SequenceNode) else show_node(n)
        raise ctx.error(n, field, f"expected a list of 3 numbers [x, y, z], got {got}")
    x, y, z = (as_number(ctx, item, f"{field}[{i}]") for i, item in enumerate(n.value))
    return (x, y, z)


def node_at(node: yaml.Node, parts: list[str | int]) -> yaml.Node:
    """The deepest node along `parts` (keys / indices) that exists."""
    cur = node
    for p in parts:
        nxt = None
        if isinstance(cur, yaml.MappingNode) and isinstance(p, str):
            for k, v in cur.value:
                if isinstance(k, yaml.ScalarNode) and k.value == p:
                    nxt = v
                    break
        elif isinstance(cur, yaml.SequenceNode) and isinstance(p, int) and 0 <= p < len(cur.value):
            nxt = cur.value[p]
        if nxt is None:
            return cur
        cur = nxt
    return cur


def split_field(f: str) -> list[str | int]:
    out: list[str | int] = []
    for m in re.finditer(r"([^.\[\]]+)|\[(\d+)\]", f):
        out.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
    return out


@overload
def positive(
    m: NodeMap, key: str, default: float, *, hi: float | None = None, nullable: Literal[False] = False
) -> float: ...
@overload
def positive(
    m: NodeMap, key: str, default: float | None, *, hi: float | None = None, nullable: bool = False
) -> float | None: ...
def positive(
    m: NodeMap, key: str, default: float | None, *, hi: float | None = None, nullable: bool = False
) -> float | None:
    """A number > 0 (at most `hi`)."""
    return m.num(key, default, lo=0.0, lo_open=True, hi=hi, nullable=nullable)


@overload
def nonneg(
    m: NodeMap, key: str, default: float, *, hi: float | None = None, nullable: Literal[False] = False
) -> float: ...
@overload
def nonneg(
    m: NodeMap, key: str, default: float | None, *, hi: float | None = None, nullable: bool = False
) -> float | None: ...
def nonneg(
    m: NodeMap, key: str, default: float | None, *, hi: float | None = None, nullable: bool = False
) -> float | None:
    """A number ≥ 0 (at most `hi`)."""
    return m.num(key, default, lo=0.0, hi=hi, nullable=nullable)
