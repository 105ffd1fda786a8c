"""The import graph of ``spatialactor_core`` points down and has no circles.

Every module is parsed (``ast``, nothing is imported) and each of its imports becomes an arrow,
function-local ones included: a module-level graph. A package's ``__init__`` is a node of its own.
The layers, from the ground floor up (a module may import its own layer and the layers below it):

1. **base**: ``errors``, ``atomic``, ``geometry``, ``rotation``, ``workspace``, ``tracking``,
   ``devices``, ``outdirs``, ``interfaces/``, and what several floors share: ``seeds`` (the seed
   layout), ``suites`` (task suite names) and ``sensors`` (camera names, proprioception, raw
   captures and their one conversion to an ``Observation``).
2. **config**: ``config/`` (pydantic configs and ``registry.yaml``'s schema and inheritance).
3. **layers**: ``data/`` (datasets, noise), and the shared network pieces ``neck``,
   ``transformer``, ``pretrained``, ``render``.
4. **registry**: ``build``, ``registry`` (the only kind -> class dispatch), ``hookspecs`` (the plugin
   contract), ``pipeline`` (the policy built from the slots).
5. **api**: ``plugins`` (discovery), ``resolve``, ``catalog`` (the Python API), ``checkpoints/``,
   ``policy_io``, ``offline``, ``testing``, ``contract``, ``cli_args``.
6. **sim**: ``sim/`` (ManiSkill tasks, demos, evaluation).
7. **training**: ``training/``.
8. **experiments**: ``experiments/``, ``quickstart``.
9. **cli**: ``cli`` and the package's own ``__init__`` (the public face).

Plugin packages (``spatialactor_builtins``, ``spatialactor_clip``, ...) stand above the whole core:
they import it, and it reaches them only through the plugin manager (by entry-point or module
name), so an import of one from ``spatialactor_core`` is an arrow up as well. A new module needs a
line in :data:`LAYERS`.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2] / "src"
PACKAGE = "spatialactor_core"

LAYERS: tuple[tuple[str, frozenset[str]], ...] = (
    ("base", frozenset({"errors", "atomic", "geometry", "rotation", "workspace", "tracking", "devices", "outdirs",
                        "interfaces", "seeds", "suites", "sensors"})),
    ("config", frozenset({"config"})),
    ("layers", frozenset({"data", "neck", "transformer", "pretrained", "render"})),
    ("registry", frozenset({"build", "registry", "hookspecs", "pipeline"})),
    ("api", frozenset({"plugins", "resolve", "catalog", "checkpoints", "policy_io", "offline", "testing", "contract",
                       "cli_args"})),
    ("sim", frozenset({"sim"})),
    ("training", frozenset({"training"})),
    ("experiments", frozenset({"experiments", "quickstart"})),
    ("cli", frozenset({"cli", ""})),  # "": spatialactor_core/__init__.py
)  # fmt: skip


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted((ROOT / PACKAGE).rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Every module ``name`` imports, at any depth of its body: a module of the package, or the
    top-level name of another package."""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            module = ".".join([*base, *([node.module] if node.module else [])])
            targets = [f"{module}.{a.name}" if f"{module}.{a.name}" in MODULES else module for a in node.names]
        else:
            continue
        for target in targets:
            if target.split(".")[0] != PACKAGE:
                found.add(target.split(".")[0])
                continue
            while target not in MODULES:
                target = target.rsplit(".", 1)[0]
            if target != name:
                found.add(target)
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def layer_of(module: str) -> int:
    """The index in :data:`LAYERS` of a module of the package (by its first component)."""
    head = module.removeprefix(PACKAGE).removeprefix(".").split(".")[0]
    for i, (_, names) in enumerate(LAYERS):
        if head in names:
            return i
    raise AssertionError(f"{module} is in no layer: add {head!r} to LAYERS in {__file__} (docstring included)")


def test_every_module_has_a_layer():
    for module in MODULES:
        layer_of(module)


def test_every_import_points_down_or_sideways():
    up = []
    for module, targets in sorted(GRAPH.items()):
        for target in sorted(targets):
            if target.startswith("spatialactor_") and target.split(".")[0] != PACKAGE:
                up.append(f"{module} -> {target} (a plugin package, above the core)")
            elif target.startswith(PACKAGE) and layer_of(target) > layer_of(module):
                up.append(f"{module} ({LAYERS[layer_of(module)][0]}) -> {target} ({LAYERS[layer_of(target)][0]})")
    assert not up, "imports that point up a layer:\n" + "\n".join(up)


def test_there_are_no_import_cycles():
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []
    cycles: list[str] = []

    def visit(module: str) -> None:
        state[module] = 1
        path.append(module)
        for target in sorted(t for t in GRAPH[module] if t in GRAPH):
            if state.get(target) == 1:
                cycles.append(" -> ".join([*path[path.index(target):], target]))
            elif target not in state:
                visit(target)
        path.pop()
        state[module] = 2

    for module in sorted(GRAPH):
        if module not in state:
            visit(module)
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


@pytest.mark.parametrize(
    ("module", "target"),
    [("spatialactor_core.data.dataset", "spatialactor_core.sensors"), ("spatialactor_core.cli", "spatialactor_core.sim.cli")],
)
def test_the_walker_sees_relative_and_function_local_imports(module, target):
    assert target in GRAPH[module]
