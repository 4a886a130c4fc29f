"""The package's layers as docs/architecture.md states them, read from the code's imports.

errors, logs < kernels < io < ops < demo, report < commands, cli: a module imports only
from its own layer or lower ones; no two modules import each other, directly or round a
loop; no module takes another module's private (``_name``) names (but the known ones
listed in :data:`KNOWN_PRIVATE`). Every import counts, also one inside a function.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "hydrorisk_gis"

#: layer of each top-level part of the package (docs/architecture.md, "Who may import whom")
LAYERS = {"errors": 0, "logs": 0, "kernels": 1, "io": 2, "ops": 3, "demo": 4, "report": 4, "commands": 5, "cli": 5}


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = ("hydrorisk_gis", *path.relative_to(PACKAGE).with_suffix("").parts)
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The package module an import of *name* loads (its longest existing prefix)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


@functools.cache
def _imports(module: str) -> list[tuple[str, str, int]]:
    """(imported module, name taken or '', line) of every hydrorisk_gis import of *module*."""
    return _read_imports(MODULES[module], module)


def _read_imports(path: Path, module: str) -> list[tuple[str, str, int]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(_resolve(a.name), "", node.lineno) for a in node.names if a.name.startswith("hydrorisk_gis")]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("hydrorisk_gis"):
            for alias in node.names:
                sub = f"{node.module}.{alias.name}"
                target = sub if sub in MODULES else _resolve(node.module)
                out.append((target, "" if sub in MODULES else alias.name, node.lineno))
    return [(t, n, line) for t, n, line in out if t is not None and t != module]


def _layer(module: str) -> int | None:
    parts = module.split(".")
    return LAYERS.get(parts[1]) if len(parts) > 1 else None


def test_the_package_has_modules_in_every_layer():
    assert {p for m in MODULES for p in m.split(".")[1:2]} >= set(LAYERS)


def test_no_import_from_a_lower_layer_to_a_higher_one():
    upward = [f"{m}:{line} imports {t} (layer {_layer(m)} -> {_layer(t)})"
              for m in MODULES if _layer(m) is not None
              for t, _, line in _imports(m) if _layer(t) is not None and _layer(t) > _layer(m)]
    assert not upward, "\n".join(upward)


#: private names taken across modules that are known and still to be made public (17 Dec 2026):
#: (importing module, module, name). A new one fails the test; remove a row when it is fixed.
KNOWN_PRIVATE: set[tuple[str, str, str]] = set()


def test_no_module_takes_another_modules_private_names():
    private = [f"{m}:{line} takes {t}.{name}" for m in MODULES for t, name, line in _imports(m)
               if name.startswith("_") and not name.startswith("__") and (m, t, name) not in KNOWN_PRIVATE]
    assert not private, "\n".join(private)


def test_no_import_circle():
    # package faces (__init__.py that hand names on) are left out: a package importing its own
    # modules and a module importing a sibling through the package is not a loop of the code
    faces = {m for m, p in MODULES.items() if p.name == "__init__.py"}
    graph = {m: {t for t, _, _ in _imports(m) if t not in faces} for m in MODULES if m not in faces}
    circles, seen = [], set()
    for start in graph:
        # every module reachable from start that can reach start back is on a circle with it
        reach = _reachable(graph, start)
        if start in reach and start not in seen:
            loop = sorted(m for m in reach if start in _reachable(graph, m))
            seen.update(loop)
            circles.append(" <-> ".join(loop))
    assert not circles, "\n".join(circles)


def _reachable(graph, start) -> set:
    """Every module an import path leads to from *start* (itself only if on a circle)."""
    stack, reach = [start], set()
    while stack:
        for t in graph.get(stack.pop(), ()):
            if t not in reach:
                reach.add(t)
                stack.append(t)
    return reach


@pytest.mark.parametrize("source,expected", [
    ("from hydrorisk_gis.ops.risk import risk_raster\n", ("hydrorisk_gis.ops.risk", "risk_raster")),
    ("from hydrorisk_gis.kernels import margin\n", ("hydrorisk_gis.kernels.margin", "")),
    ("def f():\n    from hydrorisk_gis.io.crs import _private\n", ("hydrorisk_gis.io.crs", "_private")),
])
def test_the_reader_sees_imports_at_top_and_inside_functions(tmp_path, source, expected):
    path = tmp_path / "probe.py"
    path.write_text(source)
    assert [(t, n) for t, n, _ in _read_imports(path, "hydrorisk_gis.kernels.probe")] == [expected]
