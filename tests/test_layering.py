"""The rooms point one way: ``shadowgt`` (domain) ← ``service`` (HTTP), ``shadowgt`` ← ``worker`` (RQ).

Every module under ``shadowgt/``, ``service/`` and ``worker/`` is parsed (not
imported), and each import is checked against the allowed directions:

- ``shadowgt`` imports neither ``service`` nor ``worker``, not even inside a
  function: the console script (``shadowgt up``, ``api``, ``worker``) starts them
  as processes (``python -m service``, ``python -m worker``);
- ``service`` and ``worker`` never import each other;
- no module imports itself back through others (no import circles).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ("shadowgt", "service", "worker")
FORBIDDEN = {"shadowgt": {"service", "worker"}, "service": {"worker"}, "worker": {"service"}}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_modules() -> dict[str, Path]:
    return {module_name(p): p for room in ROOMS for p in sorted((ROOT / room).rglob("*.py"))}


def imports_of(path: Path, name: str) -> list[tuple[str, int, bool]]:
    """(imported module, line, at module level) for every import in the file."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    top_level = {id(n) for n in tree.body}
    # imports under `if TYPE_CHECKING:` or try/except at module level still run at import time
    for n in tree.body:
        if isinstance(n, (ast.If, ast.Try)):
            top_level.update(id(m) for m in ast.walk(n))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno, id(node) in top_level) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            out.append((mod, node.lineno, id(node) in top_level))
            # `from shadowgt import settings` imports the submodule shadowgt.settings
            out += [(f"{mod}.{a.name}", node.lineno, id(node) in top_level) for a in node.names]
    return out


def test_every_room_has_modules():
    mods = project_modules()
    for room in ROOMS:
        assert any(m == room or m.startswith(room + ".") for m in mods), room


def test_imports_point_one_way():
    bad = []
    for name, path in project_modules().items():
        room = name.split(".")[0]
        for mod, line, at_top in imports_of(path, name):
            target = mod.split(".")[0]
            if target not in FORBIDDEN[room]:
                continue
            bad.append(f"{path.relative_to(ROOT)}:{line} imports {mod}")
    assert not bad, "imports across the forbidden directions:\n" + "\n".join(bad)


def _graph(*, lazy: bool) -> dict[str, set[str]]:
    mods = project_modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        for mod, _line, at_top in imports_of(path, name):
            if not (at_top or lazy):
                continue
            # the module itself, or the nearest enclosing package that is a project module
            target = mod
            while target and target not in mods:
                target = target.rpartition(".")[0]
            if target and target != name and not name.startswith(target + "."):
                graph[name].add(target)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    found, state, stack = [], {}, []

    def visit(n: str) -> None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                found.append(stack[stack.index(m):] + [m])
            elif m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)
    return found


@pytest.mark.parametrize("lazy", [False, True], ids=["module-level", "with-lazy-imports"])
def test_no_import_circles(lazy):
    cycles = _cycles(_graph(lazy=lazy))
    assert not cycles, "import circles:\n" + "\n".join(" → ".join(c) for c in cycles)


def test_the_checker_sees_a_forbidden_import(tmp_path):
    """The parser resolves relative and aliased imports (so the test above can fail)."""
    (tmp_path / "shadowgt").mkdir()
    src = tmp_path / "shadowgt" / "x.py"
    src.write_text("from ..service import app\nimport worker.jobs as j\nfrom . import plan\n")
    global ROOT
    old, ROOT = ROOT, tmp_path
    try:
        got = {m for m, _l, _t in imports_of(src, "shadowgt.x")}
    finally:
        ROOT = old
    assert {"service.app", "worker.jobs", "shadowgt.plan"} <= got


def test_importing_shadowgt_loads_neither_half():
    import subprocess
    import sys

    code = ("import sys, shadowgt, shadowgt.cli, shadowgt.stack;"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('service', 'worker'));"
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
