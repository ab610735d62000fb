"""The package map has no folder cycle: no module imports from a folder that imports it back; the library never
imports cli. Folders are the packages of oe_data/oe_bench/oe_train; a top-level module of a package is its own node.
Imports inside functions count too: a late import is still a dependency."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ("oe_data", "oe_bench", "oe_train")


def node(module: str) -> str:
    """The folder a module belongs to: a package is its own node, so is a package's top-level module."""
    parts = module.split(".")
    if ROOT.joinpath(*parts).is_dir() or len(parts) <= 2:
        return module
    return ".".join(parts[:-1]) if ROOT.joinpath(*parts[:-1]).is_dir() else module


def imported(tree: ast.AST) -> set[str]:
    """Absolute module names imported; `from pkg import mod` names pkg.mod when mod is a module of pkg."""
    names = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            names |= {a.name for a in n.names}
        elif isinstance(n, ast.ImportFrom) and n.module and n.level == 0:
            subs = {f"{n.module}.{a.name}" for a in n.names
                    if ROOT.joinpath(*n.module.split("."), a.name).is_dir()
                    or ROOT.joinpath(*n.module.split("."), a.name + ".py").is_file()}
            names |= subs or {n.module}
    return names


@functools.cache
def edges() -> dict[str, dict[str, str]]:
    """node -> {imported node: the first module (path) that imports it}; parsed once for both tests (not to mutate)."""
    out: dict[str, dict[str, str]] = {}
    for package in LIBRARY:
        for path in sorted((ROOT / package).rglob("*.py")):
            module = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
            for name in imported(ast.parse(path.read_text())):
                if name.split(".")[0] in (*LIBRARY, "cli") and node(name) != node(module):
                    out.setdefault(node(module), {}).setdefault(node(name), str(path.relative_to(ROOT)))
    return out


def test_no_module_imports_from_a_folder_that_imports_it_back():
    graph = edges()

    def reaches(a: str, b: str) -> bool:
        seen, todo = set(), [a]
        while todo:
            cur = todo.pop()
            if cur == b:
                return True
            if cur not in seen:
                seen.add(cur)
                todo += list(graph.get(cur, {}))
        return False

    cycles = sorted(f"{graph[a][b]} imports {b}, which leads back to {a}" for a in graph for b in graph[a] if reaches(b, a))
    assert not cycles, "\n".join(cycles)


def test_the_library_never_imports_cli():
    graph = edges()
    bad = sorted(f"{where} imports {dst}" for src in graph for dst, where in graph[src].items() if dst.split(".")[0] == "cli")
    assert not bad, bad
