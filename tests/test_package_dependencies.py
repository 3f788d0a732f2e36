"""Every ``package.xml`` declares what its package's code imports, so that ``rosdep install`` and
a colcon build on a ROS install find every dependency.

Each module of a package (``<pkg>/<pkg>/**/*.py`` and its launch files) is parsed with ``ast``;
the top-level name of every import it makes at run time is mapped to its rosdep key
(:data:`ROSDEP_KEYS`, a ``wip_*`` package to itself) and must be an ``exec_depend`` (or
``depend``) of the package; every declared run dependency must be imported by some module.
Not run time, so not counted: imports under ``if TYPE_CHECKING:`` and optional imports (a ``try``
whose handler catches ``ImportError``).  Message classes looked up by type name
(:func:`wip_msgs_py.bag.rosglue.message_class`) are not imports.  The ``wip_*`` dependencies
form no cycle (colcon orders the packages topologically).
"""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from collections import defaultdict
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = sorted(
    p.name for p in ROOT.iterdir() if (p / "package.xml").is_file() and (p / "setup.py").is_file()
)

ROS_PACKAGES = (
    "rclpy",
    "launch",
    "launch_ros",
    "builtin_interfaces",
    "diagnostic_msgs",
    "geometry_msgs",
    "nav_msgs",
    "rcl_interfaces",
    "rosgraph_msgs",
    "sensor_msgs",
    "std_msgs",
    "trajectory_msgs",
    "visualization_msgs",
)
"""ROS 2 packages imported under their package name (their rosdep key)."""

PIP_ONLY_KEYS = {
    "mujoco": "python3-mujoco-pip",
    "mcap": "python3-mcap-pip",
    "mcap_ros2": "python3-mcap-ros2-support-pip",
    "clarabel": "python3-clarabel-pip",
    "threadpoolctl": "python3-threadpoolctl-pip",
}
"""Import name -> rosdep key of the PyPI-only dependencies: ros/rosdistro's ``rosdep/python.yaml``
has no rule for them; the repository's ``rosdep.yaml`` defines these keys."""

ROSDEP_KEYS = {
    **{name: name for name in ROS_PACKAGES},
    # rules of ros/rosdistro rosdep/python.yaml
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "sympy": "python3-sympy",
    "tqdm": "python3-tqdm",
    # packages of the Jazzy distribution (ros-jazzy-pinocchio, ros-jazzy-proxsuite)
    "pinocchio": "pinocchio",
    "proxsuite": "proxsuite",
    **PIP_ONLY_KEYS,
}
"""Import name -> rosdep key of every third-party import of the packages."""


class _RunTimeImports(ast.NodeVisitor):
    """Top-level names of the absolute imports a module makes at run time, with their lines."""

    def __init__(self) -> None:
        self.found: dict[str, list[int]] = defaultdict(list)

    def visit_If(self, node: ast.If) -> None:
        test = node.test
        name = test.id if isinstance(test, ast.Name) else getattr(test, "attr", None)
        if name == "TYPE_CHECKING":
            for child in node.orelse:
                self.visit(child)
            return
        self.generic_visit(node)

    def visit_Try(self, node: ast.Try) -> None:
        def catches_import_error(handler: ast.ExceptHandler) -> bool:
            types = handler.type.elts if isinstance(handler.type, ast.Tuple) else [handler.type]
            return any(
                isinstance(t, ast.Name) and t.id in ("ImportError", "ModuleNotFoundError")
                for t in types
            )

        if any(catches_import_error(h) for h in node.handlers):
            for child in [*node.handlers, *node.orelse, *node.finalbody]:
                self.visit(child)
            return
        self.generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self.found[alias.name.partition(".")[0]].append(node.lineno)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level == 0 and node.module:
            self.found[node.module.partition(".")[0]].append(node.lineno)


def _modules(pkg: str) -> list[Path]:
    return sorted((ROOT / pkg / pkg).rglob("*.py")) + sorted((ROOT / pkg).glob("launch/*.py"))


def _imports(pkg: str) -> dict[str, list[str]]:
    """Third-party and workspace import name -> ``module:line`` of each import in ``pkg``."""
    where: dict[str, list[str]] = defaultdict(list)
    for path in _modules(pkg):
        visitor = _RunTimeImports()
        visitor.visit(ast.parse(path.read_text(), filename=str(path)))
        for name, lines in visitor.found.items():
            if name == pkg or name in sys.stdlib_module_names:
                continue
            rel = path.relative_to(ROOT)
            where[name] += [f"{rel}:{line}" for line in lines]
    return dict(where)


def _key(name: str) -> str | None:
    return name if name in PACKAGES else ROSDEP_KEYS.get(name)


def _declared(pkg: str) -> set[str]:
    """Run dependencies of ``pkg``'s package.xml (``exec_depend`` and ``depend``)."""
    root = ET.parse(ROOT / pkg / "package.xml").getroot()
    return {(e.text or "").strip() for tag in ("exec_depend", "depend") for e in root.findall(tag)}


@pytest.mark.parametrize("pkg", PACKAGES)
def test_every_import_is_declared_by_its_rosdep_key(pkg):
    imports = _imports(pkg)
    unknown = {name: where[:3] for name, where in imports.items() if _key(name) is None}
    assert not unknown, f"{pkg}: imports without a rosdep key in ROSDEP_KEYS: {unknown}"
    declared = _declared(pkg)
    missing = {
        f"{_key(name)} (import {name}: {', '.join(where[:3])})"
        for name, where in imports.items()
        if _key(name) not in declared
    }
    assert not missing, f"{pkg}/package.xml lacks exec_depend: " + "; ".join(sorted(missing))


@pytest.mark.parametrize("pkg", PACKAGES)
def test_every_declared_run_dependency_is_imported(pkg):
    used = {_key(name) for name in _imports(pkg)}
    unused = _declared(pkg) - used
    assert not unused, f"{pkg}/package.xml declares what none of its modules imports: {unused}"


def test_workspace_dependencies_form_no_cycle():
    graph = {pkg: {d for d in _declared(pkg) if d in PACKAGES} for pkg in PACKAGES}
    try:
        TopologicalSorter(graph).prepare()
    except CycleError as exc:
        pytest.fail(f"package.xml dependencies form a cycle: {exc.args[1]}")


def test_pip_only_keys_are_defined_in_rosdep_yaml_with_locked_distributions():
    rules = yaml.safe_load((ROOT / "rosdep.yaml").read_text())
    locked = {
        line.split("==")[0].strip().lower()
        for line in (ROOT / "requirements.lock").read_text().splitlines()
        if "==" in line and not line.lstrip().startswith("#")
    }
    for name, key in PIP_ONLY_KEYS.items():
        assert key in rules, f"rosdep.yaml does not define {key} (import {name})"
        for os_name in ("ubuntu", "debian"):
            packages = rules[key][os_name]["pip"]["packages"]
            assert packages and set(p.lower() for p in packages) <= locked, (key, packages)
    assert set(rules) == set(PIP_ONLY_KEYS.values()), "rosdep.yaml defines keys nothing imports"
