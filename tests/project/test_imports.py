"""The package's import graph: no circle, and no function-local import of the project's own modules.

A local import hides a dependency from the reader and from this check; the only ones allowed are the
deploy package's deferred imports of the simulator (MuJoCo binds its OpenGL backend when first
imported, so the rollout picks MUJOCO_GL first) and `if __name__ == "__main__":` blocks. Imports
under `if TYPE_CHECKING:` only name types and are left out of the graph.
"""

from __future__ import annotations

import ast
from pathlib import Path

from tests.helpers import ROOT

PACKAGE = ROOT / "kuka_mjx"
# (file, imported module) -> why it is imported inside a function
DEFERRED = {
    ("deploy/render.py", "kuka_mjx.envs"): "MuJoCo is imported only after the GL backend is chosen",
    ("deploy/rollout.py", "kuka_mjx.envs.reach"): "the same: envs.reach imports MuJoCo",
}


def _modules() -> dict[str, Path]:
    out = {}
    for f in PACKAGE.rglob("*.py"):
        parts = ("kuka_mjx", *f.relative_to(PACKAGE).with_suffix("").parts)
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def _imports(tree: ast.Module) -> tuple[set[str], list[tuple[int, str]]]:
    """(modules imported at module level, [(line, module) imported anywhere else])."""
    top: set[str] = set()
    local: list[tuple[int, str]] = []

    def names(node: ast.Import | ast.ImportFrom) -> list[str]:
        if isinstance(node, ast.Import):
            return [a.name for a in node.names]
        if node.level or not node.module:
            return []
        return [node.module, *(f"{node.module}.{a.name}" for a in node.names)]

    def visit(node: ast.AST, where: str) -> None:
        for child in ast.iter_child_nodes(node):
            here = where
            if isinstance(child, ast.If):
                test = ast.unparse(child.test)
                here = "typing" if "TYPE_CHECKING" in test else "main" if "__name__" in test else where
            elif isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef | ast.Lambda):
                here = "local" if where == "top" else where
            if isinstance(child, ast.Import | ast.ImportFrom):
                for n in names(child):
                    if n.split(".")[0] == "kuka_mjx":
                        if here == "top":
                            top.add(n)
                        elif here == "local":
                            local.append((child.lineno, n))
            visit(child, here)

    visit(tree, "top")
    return top, local


def test_no_function_local_import_of_the_project():
    found = []
    for f in _modules().values():
        rel = str(f.relative_to(PACKAGE))
        for line, mod in _imports(ast.parse(f.read_text()))[1]:
            if (rel, mod) not in DEFERRED and not any(mod.startswith(m + ".") for (r, m) in DEFERRED if r == rel):
                found.append(f"{rel}:{line} imports {mod}")
    assert found == []


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A circle of `graph` (module -> modules it imports), as a path back to its start; None if there is none."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        state[node] = 2
        path.pop()
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_no_import_circle():
    modules = _modules()
    graph = {}
    for name, f in modules.items():
        top, _ = _imports(ast.parse(f.read_text()))
        # a package imported for its submodule is not a dependency on the package's own code
        graph[name] = {m for m in top if m in modules and m != name and not name.startswith(m + ".")}
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle or [])


def test_the_checks_see_a_planted_local_import_and_circle():
    tree = ast.parse("import os\n\ndef f():\n    from kuka_mjx import cli\n")
    assert _imports(tree) == (set(), [(4, "kuka_mjx"), (4, "kuka_mjx.cli")])
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_every_console_script_installs_the_handler_then_reaches_a_main(monkeypatch):
    import importlib
    import tomllib

    from kuka_mjx import commands

    scripts = tomllib.loads((PACKAGE.parent / "pyproject.toml").read_text())["project"]["scripts"]
    seen: list[str] = []

    class Stub:
        @staticmethod
        def main() -> int:
            return 0

    monkeypatch.setattr(commands.STOP, "early", lambda: seen.append("handler"))
    monkeypatch.setattr(commands, "import_module", lambda m: seen.append(m) or Stub)
    for target in scripts.values():
        module, _, fn = target.partition(":")
        assert module == "kuka_mjx.commands", target
        seen.clear()
        assert getattr(commands, fn)() == 0
        assert seen[0] == "handler" and callable(importlib.import_module(seen[1]).main), (target, seen)


def test_tests_mirror_the_package_and_share_helpers_only_through_one_module():
    """Every test file sits in a folder named after a part of the package (or project/, for the
    whole), and imports no other test module: what tests share lives in tests/helpers.py,
    tests/synthetic.py and tests/conftest.py."""
    parts = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()} | {"project"}
    tests = sorted((ROOT / "tests").rglob("test_*.py"))
    assert tests and {t.parent.name for t in tests} <= parts, sorted({t.parent.name for t in tests} - parts)
    shared = {"tests.helpers", "tests.synthetic", "tests.conftest"}
    for path in tests:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("tests"):
                assert node.module in shared, f"{path.relative_to(ROOT)} imports {node.module}"
            if isinstance(node, ast.Import):
                bad = [a.name for a in node.names if a.name.startswith("tests") and a.name not in shared]
                assert not bad, f"{path.relative_to(ROOT)} imports {bad}"
