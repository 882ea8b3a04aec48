"""The module graph (issue 13): who may import whom, read from the source (AST), lazy imports
inside functions included, so a dependency is caught whether or not a test path runs it.

- `sitl_plant` never reaches `offboard` and `offboard` never reaches `sitl_plant`, directly or
  through any module they import (README: they meet only on the wire and in the mission file);
  neither reaches the top layer (`aerotool/`: the CLI, fly, the in-process loops).
- `mission`, `wire` and `runlog` (the shared leaves) reach none of `sitl_plant`, `offboard`,
  `aerotool`; the wire never reaches the run log (the log records the wire's messages and takes
  the dialect for their schemas, never the other way round).
- No import cycle at all: none between the modules of one package, none across packages.
- aerotool.review: `metrics` and `text` import no matplotlib, `metrics` prints nothing, and no
  module of the review reaches `aerotool.cli`.
"""

from __future__ import annotations

import ast
import tomllib
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mission", "wire", "runlog", "sitl_plant", "offboard", "aerotool")
"""The rooms: folders of the repository, each installed under the one import name `aerotool`
(pyproject's package-dir: aerotool.mission is mission/, ...; aerotool itself is aerotool/)."""
_SETUPTOOLS = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"][
    "setuptools"]


def _module_files() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        prefix = ["aerotool"] if pkg == "aerotool" else ["aerotool", pkg]
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = prefix + list(path.relative_to(ROOT / pkg).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = _module_files()


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    if node.level > 1:
        base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


@lru_cache(maxsize=None)
def _parsed(module: str) -> ast.Module:
    return ast.parse(MODULES[module].read_text(encoding="utf-8"), str(MODULES[module]))


@lru_cache(maxsize=None)
def imports_of(module: str) -> frozenset[str]:
    """The project modules `module` imports anywhere in its source (top level or in a function).
    `from P import N` counts as P.N when that is a module, else as P."""
    is_package = MODULES[module].name == "__init__.py"
    out = set()
    for node in ast.walk(_parsed(module)):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            src = _resolve(module, is_package, node)
            targets = [f"{src}.{a.name}" if f"{src}.{a.name}" in MODULES else src
                       for a in node.names]
        else:
            continue
        for t in targets:
            # the module itself or, for `import a.b.c` of a non-module name, its nearest module
            while t and t not in MODULES:
                t = t.rpartition(".")[0]
            if t and t != module:
                out.add(t)
    return frozenset(out)


def reach(module: str) -> dict[str, list[str]]:
    """Every project module `module` reaches, with one import chain to it."""
    chains = {module: [module]}
    todo = [module]
    while todo:
        m = todo.pop()
        for n in sorted(imports_of(m)):
            if n not in chains:
                chains[n] = chains[m] + [n]
                todo.append(n)
    return chains


def _top(module: str) -> str:
    """The room of a module: aerotool.mission.model -> mission, aerotool.fly -> aerotool."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in PACKAGES else parts[0]


def test_one_import_name_installed():
    """pip installs one top-level name, `aerotool`: every room is mapped under it and every
    folder with an __init__.py is a listed package (else a wheel would silently drop it)."""
    dirs = _SETUPTOOLS["package-dir"]
    assert dirs == {"aerotool": "aerotool", **{f"aerotool.{p}": p for p in PACKAGES
                                              if p != "aerotool"}}
    found = set()
    for name, folder in dirs.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            sub = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join([name, *sub]))
    assert sorted(found) == sorted(_SETUPTOOLS["packages"])
    assert {p.partition(".")[0] for p in _SETUPTOOLS["packages"]} == {"aerotool"}


def _forbidden(pkg: str, banned: tuple[str, ...]) -> list[str]:
    bad = []
    for mod in MODULES:
        if _top(mod) != pkg:
            continue
        for target, chain in reach(mod).items():
            if _top(target) in banned:
                bad.append(" -> ".join(chain))
                break
    return bad


def test_the_graph_is_read():
    """The reader of the graph sees what it must (else the rules below would pass vacuously)."""
    assert "aerotool.sitl_plant.core" in MODULES and "aerotool.runlog.reader" in MODULES
    assert "aerotool.wire.px4" in imports_of("aerotool.sitl_plant.core")
    assert "aerotool.runlog.writer" in imports_of("aerotool.runlog.reader")   # relative import
    assert "aerotool.wire.dialect" in imports_of("aerotool.runlog.schemas")   # lazy, log -> wire
    assert "aerotool.mission.model" in reach("aerotool.cli")
    assert "aerotool.review.metrics" in imports_of("aerotool.review")   # from .metrics import


@pytest.mark.parametrize("pkg, banned", [
    ("sitl_plant", ("offboard", "aerotool")),
    ("offboard", ("sitl_plant", "aerotool")),
    ("mission", ("sitl_plant", "offboard", "aerotool")),
    ("wire", ("sitl_plant", "offboard", "aerotool", "runlog")),
    ("runlog", ("sitl_plant", "offboard", "aerotool")),
])
def test_no_forbidden_imports(pkg, banned):
    bad = _forbidden(pkg, banned)
    assert not bad, f"{pkg} reaches {'/'.join(banned)}:\n  " + "\n  ".join(bad)


def _cycles(pkg: str) -> list[frozenset[str]]:
    """The import cycles inside one package."""
    nodes = [m for m in MODULES if _top(m) == pkg]
    return _sccs({m: sorted(n for n in imports_of(m) if _top(n) == pkg) for m in nodes})


def _sccs(edges: dict[str, list[str]]) -> list[frozenset[str]]:
    """Strongly connected components with more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[frozenset[str]] = []
    counter = [0]

    def visit(v: str) -> None:           # recursive: the graphs are a few dozen nodes deep at most
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(frozenset(comp))

    for v in edges:
        if v not in index:
            visit(v)
    return out


@pytest.mark.parametrize("pkg", PACKAGES)
def test_no_import_cycle_inside_a_package(pkg):
    found = _cycles(pkg)
    assert not found, f"import cycles in {pkg}: {[sorted(c) for c in found]}"


def test_the_whole_module_graph_is_a_dag():
    """No cycle across packages either (e.g. mission -> wire -> mission), lazy imports
    included: every project module, every edge."""
    found = _sccs({m: sorted(imports_of(m)) for m in MODULES})
    assert not found, f"import cycles: {[sorted(c) for c in found]}"


def test_the_cycle_check_finds_cycles():
    """The check is not blind: made-up cycles are found, a chain is not one."""
    assert _sccs({"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"], "e": []}) == [
        frozenset("abc")]
    assert _sccs({"a": ["b"], "b": ["c"], "c": []}) == []


def _calls(module: str, name: str) -> list[int]:
    return [n.lineno for n in ast.walk(_parsed(module))
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == name]


def _imports_top(module: str, top: str) -> bool:
    for n in ast.walk(_parsed(module)):
        if isinstance(n, ast.Import) and any(a.name.partition(".")[0] == top for a in n.names):
            return True
        if isinstance(n, ast.ImportFrom) and n.level == 0 and (n.module or "").partition(".")[0] \
                == top:
            return True
    return False


def _room(module: str) -> str:
    """A module's room for the private-name rule: a package folder of the top layer
    (aerotool.inprocess, aerotool.review, aerotool.sweep) is a room of its own."""
    parts = module.split(".")
    if _top(module) == "aerotool" and len(parts) > 1 and (ROOT / "aerotool" / parts[1]).is_dir():
        return ".".join(parts[:2])
    return _top(module)


def _private_imports(module: str) -> list[str]:
    """`from M import _name` of a project module M of another room than `module`'s."""
    is_package = MODULES[module].name == "__init__.py"
    bad = []
    for n in ast.walk(_parsed(module)):
        if isinstance(n, ast.ImportFrom):
            src = _resolve(module, is_package, n)
            while src and src not in MODULES:
                src = src.rpartition(".")[0]
            if src and _room(src) != _room(module):
                bad += [f"{module}:{n.lineno}: from {src} import {a.name}" for a in n.names
                        if a.name.startswith("_") and not a.name.startswith("__")]
    return bad


def _private_attributes(tree: ast.AST) -> list[str]:
    """`x._name` read or written on anything but self / cls."""
    return [f"{n.lineno}: {ast.unparse(n)}" for n in ast.walk(tree)
            if isinstance(n, ast.Attribute) and n.attr.startswith("_")
            and not n.attr.startswith("__") and ast.unparse(n.value) not in ("self", "cls")]


def test_no_private_name_imported_across_rooms():
    """A room uses another room's public names only (issue 24: the fused loop imported
    offboard.core._NAN and sitl_plant.core._PHYSICS_EVENT_SEVERITY)."""
    assert _room("aerotool.inprocess.fastloop") == "aerotool.inprocess"
    assert _room("aerotool.inprocess") == "aerotool.inprocess"
    assert _room("aerotool.fly") == "aerotool" and _room("aerotool.offboard.core") == "offboard"
    bad = [b for m in MODULES for b in _private_imports(m)]
    assert not bad, "\n".join(bad)


def test_the_inprocess_loops_read_no_private_attribute():
    """The in-process loops drive the cores through their public entry points (tables(),
    arrays(), steady(), physics_event(), ...), not through another object's private state."""
    assert _private_attributes(ast.parse("ap._entry_pending; self._pack(); x.__class__")) == [
        "1: ap._entry_pending"]
    mods = [m for m in MODULES if _room(m) == "aerotool.inprocess"]
    assert {"aerotool.inprocess.loop", "aerotool.inprocess.fastloop",
            "aerotool.inprocess.linkloop"} <= set(mods)
    bad = [f"{m}:{b}" for m in mods for b in _private_attributes(_parsed(m))]
    assert not bad, "\n".join(bad)


def test_the_inprocess_loops_reach_no_other_top_layer_module():
    """aerotool.inprocess is a library under the CLI (fly, bench, sweep call it), never above it."""
    rooms = {"aerotool.inprocess", *(p for p in PACKAGES if p != "aerotool")}
    for mod in (m for m in MODULES if _room(m) == "aerotool.inprocess"):
        for target, chain in reach(mod).items():
            assert _room(target) in rooms, " -> ".join(chain)


def test_review_rooms():
    assert not _imports_top("aerotool.review.metrics", "matplotlib")
    assert not _imports_top("aerotool.review.text", "matplotlib")
    assert _imports_top("aerotool.review.plots", "matplotlib")
    assert not _calls("aerotool.review.metrics", "print")
    assert [m for m in MODULES if _top(m) == "aerotool" and _imports_top(m, "matplotlib")] == [
        "aerotool.review.plots", "aerotool.sweep.plots"]
    for mod in (m for m in MODULES if m.startswith("aerotool.review")):
        assert "aerotool.cli" not in reach(mod), " -> ".join(reach(mod)["aerotool.cli"])


def test_the_run_log_writes_no_private_mcap_state():
    """The run log uses the mcap library's public API: no name-mangled Writer attributes, no
    assignment into an mcap module (the process-wide patch issue 13 removed)."""
    for mod in (m for m in MODULES if _top(m) == "runlog"):
        tree = _parsed(mod)
        text = MODULES[mod].read_text(encoding="utf-8")
        assert "_Writer__" not in text, mod
        for n in ast.walk(tree):
            if isinstance(n, (ast.Assign, ast.AugAssign)):
                targets = n.targets if isinstance(n, ast.Assign) else [n.target]
                for t in targets:
                    if isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name):
                        assert t.value.id not in ("mw", "mcap", "writer"), (mod, n.lineno)
