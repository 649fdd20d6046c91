"""The package's layers, from the code's own imports: imports point down the layers only, no module
imports itself back through others (no circles), and nothing below the ROS shell needs rclpy.

Every import counts, function-local ones included: a circle of lazy imports is still a circle.
"""

from __future__ import annotations

import ast
import pkgutil
import subprocess
import sys
from collections.abc import Collection, Mapping
from pathlib import Path

import pytest

import boiler_ctrl

# Each subpackage, and the subpackages it may import (besides itself and the top-level package).
MAY_IMPORT: Mapping[str, frozenset[str]] = {
    "core": frozenset(),
    "io": frozenset({"core"}),
    "twin": frozenset({"core"}),
    "audit": frozenset({"core", "io"}),
    "nodes": frozenset({"core", "io", "twin"}),
    "bench": frozenset({"core", "io", "twin", "audit", "nodes"}),
    "commands": frozenset({"core", "io", "twin", "audit", "nodes", "bench"}),
}
ROS_PACKAGES = (
    "rclpy",
    "rcl_interfaces",
    "boiler_ctrl_msgs",
    "std_msgs",
    "diagnostic_msgs",
    "rosgraph_msgs",
    "builtin_interfaces",
)
SHELL = "nodes"
ROS_LAYERS = (SHELL, "bench", "commands")  # the shell, and what runs it


def package_sources(root: Path) -> tuple[dict[str, str], set[str]]:
    """``({module name: source}, package names)`` of every module under ``root`` (a package folder)."""
    sources, packages = {}, set()
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
            packages.add(".".join(parts))
        sources[".".join(parts)] = path.read_text(encoding="utf-8")
    return sources, packages


def imports_of(module: str, source: str, modules: Collection[str], packages: Collection[str]) -> set[str]:
    """Every module ``module`` imports, anywhere in its body (``from pkg import sub`` is ``pkg.sub``
    when that is a module; relative imports resolved)."""
    found: set[str] = set()
    package = module if module in packages else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            for alias in node.names:
                candidate = f"{base}.{alias.name}"
                found.add(candidate if candidate in modules else base)
    return found


def layer_of(module: str) -> str | None:
    """The subpackage (or stray top-level module) a module lives in; None for the top package itself."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def violations(sources: Mapping[str, str], packages: Collection[str] = (), top: str = "boiler_ctrl") -> list[str]:
    """Every import that points up or sideways, every ROS import below the shell, every circle."""
    graph: dict[str, set[str]] = {}
    problems = []
    for module, source in sources.items():
        own = layer_of(module)
        graph[module] = set()
        for target in sorted(imports_of(module, source, sources, packages)):
            root = target.split(".")[0]
            if root in ROS_PACKAGES and own not in ROS_LAYERS:
                problems.append(f"{module} imports {target}: only the ROS shell ({top}.{SHELL}) imports ROS")
            if root != top:
                continue
            if target in sources:
                graph[module].add(target)
            theirs = layer_of(target)
            if own is not None and theirs is not None and theirs != own and theirs not in MAY_IMPORT.get(own, ()):
                problems.append(f"{module} imports {target}: {own} may import only {sorted(MAY_IMPORT.get(own, ()))}")
    problems += [f"import circle: {' -> '.join(cycle)}" for cycle in circles(graph)]
    return problems


def circles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """One path around each circle of the import graph (a depth-first search's back edges)."""
    found, state = [], dict.fromkeys(graph, 0)  # 0 unseen, 1 on the current path, 2 done
    path: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                found.append([*path[path.index(nxt) :], nxt])
            elif state.get(nxt) == 0:
                visit(nxt)
        path.pop()
        state[node] = 2

    for node in sorted(graph):
        if state[node] == 0:
            visit(node)
    return found


def test_the_package_keeps_its_layers_and_has_no_circles():
    sources, packages = package_sources(Path(boiler_ctrl.__file__).parent)
    assert {layer_of(m) for m in sources} == {None, *MAY_IMPORT}, sorted(sources)  # nothing outside the layers
    assert violations(sources, packages) == []


def test_the_core_imports_with_every_ros_package_made_unimportable():
    """Also what the core pulls in indirectly: nothing on the way may need rclpy."""
    below_shell = sorted(
        m.name
        for m in pkgutil.walk_packages(boiler_ctrl.__path__, prefix="boiler_ctrl.")
        if layer_of(m.name) in ("core", "io", "twin", "audit")
    )
    assert "boiler_ctrl.core.catalog" in below_shell and "boiler_ctrl.audit" in below_shell
    script = (
        "import sys\n"
        f"for blocked in {(*ROS_PACKAGES, 'sklearn')!r}:\n"
        "    sys.modules[blocked] = None\n"
        f"for name in {below_shell!r}:\n"
        "    __import__(name)\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr


@pytest.mark.parametrize(
    ("sources", "expected"),
    [
        ({"p.core.a": "import rclpy\n"}, "p.core.a imports rclpy: only the ROS shell"),
        ({"p.core.a": "from p.nodes import b\n", "p.nodes.b": ""}, "p.core.a imports p.nodes.b: core may import"),
        ({"p.core.a": "def f():\n    from p.commands.c import x\n", "p.commands.c": ""}, "core may import only []"),
        ({"p.io.a": "from p.twin import b\n", "p.twin.b": ""}, "p.io.a imports p.twin.b: io may import only"),
        (
            {
                "p.commands.a": "from p.commands import b\n",
                "p.commands.b": "def f():\n    from p.commands.a import g\n",
            },
            "import circle: p.commands.a -> p.commands.b -> p.commands.a",
        ),
        ({"p.core.a": "from . import b\n", "p.core.b": "from .a import x\n"}, "import circle: p.core.a -> p.core.b"),
    ],
)
def test_the_checker_catches_what_it_is_for(sources, expected):
    found = violations(sources, top="p")
    assert any(expected in v for v in found), found


# The shell is transport: message to record, stage, record to message. Numerical work is the
# core's. Only the message conversions (and the DCS-side simulator, which stands in for the
# plant's side of the wire, not the controller's) use numpy for anything but type annotations.
NUMPY_ALLOWED_IN_SHELL = ("convert", "dcs_sim")


def numpy_uses(source: str) -> list[int]:
    """Lines where the numpy module is used outside a type annotation."""
    tree = ast.parse(source)
    aliases = {
        alias.asname or alias.name
        for node in ast.walk(tree)
        if isinstance(node, ast.Import)
        for alias in node.names
        if alias.name == "numpy"
    }
    in_annotation: set[int] = set()
    for node in ast.walk(tree):
        annotations: list[ast.expr | None] = []
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            annotations = [a.annotation for a in (*node.args.args, *node.args.kwonlyargs, *node.args.posonlyargs)]
            annotations += [node.returns]
        elif isinstance(node, ast.AnnAssign):
            annotations = [node.annotation]
        for annotation in annotations:
            if annotation is not None:
                in_annotation.update(id(n) for n in ast.walk(annotation))
    return sorted(
        node.lineno
        for node in ast.walk(tree)
        if isinstance(node, ast.Name) and node.id in aliases and id(node) not in in_annotation
    )


def test_the_ros_shell_holds_no_numerical_logic_of_its_own():
    sources, _ = package_sources(Path(boiler_ctrl.__file__).parent)
    found = {
        module: lines
        for module, source in sources.items()
        if layer_of(module) == SHELL and module.rsplit(".", 1)[-1] not in NUMPY_ALLOWED_IN_SHELL
        for lines in [numpy_uses(source)]
        if lines
    }
    assert found == {}, f"numpy used in the shell (move the computation into the core): {found}"


def test_the_numpy_checker_tells_annotations_from_computation():
    source = (
        "import numpy as np\ndef f(x: np.ndarray) -> np.ndarray | None:\n    y: np.ndarray = x\n    return np.abs(y)\n"
    )
    assert numpy_uses(source) == [4]
