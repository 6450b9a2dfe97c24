"""The import picture keeps the architecture: no circles, a pure core, a simulator of its own.

Built from the source with `ast` (nothing is imported): every module of `companion` and
`sitl_sim`, and every import statement in it — also the ones inside functions, since a lazy
import is still a dependency (it only hides a circle until that function runs). Imports under
``if TYPE_CHECKING:`` are for the type checker only and are left out.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

from helpers import REPO

PACKAGES = ("companion", "sitl_sim")
CORE = (
    "companion.algebra",
    "companion.model",
    "companion.control",
    "companion.flight",
    "companion.mission",
    "sitl_sim.plant",
)
# libraries of the shell: I/O, event loops and the wire protocol
SHELL_LIBRARIES = frozenset({"asyncio", "socket", "pymavlink", "mavsdk", "serial"})


@dataclass(frozen=True, slots=True)
class Import:
    """One imported module name, with where it is written."""

    target: str
    line: int


def _module_files() -> dict[str, Path]:
    found: dict[str, Path] = {}
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


MODULES = _module_files()


def _is_type_checking_guard(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(module: str) -> list[Import]:
    """Every module `module` imports at run time (absolute names; `from a import b` counts as
    `a.b` when that is one of our modules, else as `a`)."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_package = path.name == "__init__.py"
    found: list[Import] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking_guard(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            found.extend(Import(alias.name, node.lineno) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = module.split(".") if is_package else module.split(".")[:-1]
                base_parts = base_parts[: len(base_parts) - (node.level - 1)]
                base = ".".join([*base_parts, *([node.module] if node.module else [])])
            else:
                base = node.module or ""
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                found.append(Import(sub if sub in MODULES else base, node.lineno))
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


IMPORTS = {m: _imports(m) for m in MODULES}


def _graph() -> dict[str, set[str]]:
    """module → our modules it imports (a package's own __init__ is no dependency of its parts)."""
    return {
        m: {i.target for i in imps if i.target in MODULES and not _in(m, (i.target,))}
        for m, imps in IMPORTS.items()
    }


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle as [a, b, ..., a], or None (iterative depth-first search)."""
    white, grey, black = 0, 1, 2
    colour = dict.fromkeys(graph, white)
    for start in sorted(graph):
        if colour[start] != white:
            continue
        stack: list[tuple[str, list[str]]] = [(start, sorted(graph[start]))]
        path = [start]
        colour[start] = grey
        while stack:
            node, todo = stack[-1]
            if not todo:
                colour[node] = black
                stack.pop()
                path.pop()
                continue
            nxt = todo.pop(0)
            if colour[nxt] == grey:
                return [*path[path.index(nxt) :], nxt]
            if colour[nxt] == white:
                colour[nxt] = grey
                stack.append((nxt, sorted(graph[nxt])))
                path.append(nxt)
    return None


def _in(module: str, packages: tuple[str, ...]) -> bool:
    return any(module == p or module.startswith(p + ".") for p in packages)


def _offences(
    packages: tuple[str, ...], banned: frozenset[str] | None, banned_prefix: str | None
) -> list[str]:
    out: list[str] = []
    for m in sorted(MODULES):
        if not _in(m, packages):
            continue
        for imp in IMPORTS[m]:
            top = imp.target.split(".")[0]
            if (banned is not None and top in banned) or (
                banned_prefix is not None and _in(imp.target, (banned_prefix,))
            ):
                line = f"{MODULES[m].relative_to(REPO)}:{imp.line}: {m} imports {imp.target}"
                if line not in out:  # `from a import b, c` is one offence
                    out.append(line)
    return out


# --- the checker checks what it should ---------------------------------------------------------


def test_find_cycle_reports_a_circle_and_accepts_a_tree():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None  # a diamond is no circle
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"x": set(), "a": {"b"}, "b": {"b2"}, "b2": {"b"}}) == ["b", "b2", "b"]


def test_the_graph_sees_every_module_and_a_known_edge():
    assert {"companion.errors", "companion.link.backend", "sitl_sim.server"} <= set(MODULES)
    assert "companion.link.boundary" in _graph()["companion.link.backend"]
    # a lazy import inside a function counts (make_backend imports its implementations there)
    assert "companion.link.pymavlink_backend" in _graph()["companion.link.backend_registry"]


# --- the architecture ----------------------------------------------------------------------------


def test_no_import_circle():
    cycle = find_cycle(_graph())
    assert cycle is None, "import circle: " + " -> ".join(cycle or [])


def test_the_core_imports_no_io_event_loop_or_wire_library():
    offences = _offences(CORE, SHELL_LIBRARIES, None)
    assert not offences, "the core must stay pure:\n" + "\n".join(offences)


def test_the_simulator_plant_imports_nothing_from_companion_but_the_error_root():
    # the plant is derived independently of companion's model, so agreement between the two is
    # evidence; the one shared piece is the exception root (companion.errors, no imports of its own)
    offences = [o for o in _offences(("sitl_sim.plant",), None, "companion")
                if not o.endswith(" imports companion.errors")]
    assert not offences, "sitl_sim.plant must be independent of companion:\n" + "\n".join(offences)
