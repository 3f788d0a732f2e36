"""The workspace builds with colcon into a ROS 2 install layout, and every executable runs.

One ``colcon build`` of all ament_python packages into a temporary directory (never the source
tree; wip_wbc's compiled tick is built there too, by its setup.py's CMake ``build_ext``, its
compiler calls through ccache where the venv's build left the objects of the same sources), then
per package: the ament index marker, ``share/<pkg>/package.xml`` (format 3 with
exec_depends), every console_script of its setup.py installed as ``lib/<pkg>/<exe>`` and
answering ``--help`` with exit code 0 when run from the install; and every file of config/ is
installed by the one package that owns it, in ``share/<pkg>/config``, where
:func:`wip_msgs_py.paths.config_path` finds it.
"""

from __future__ import annotations

import configparser
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = sorted(
    p.name for p in ROOT.iterdir() if (p / "package.xml").is_file() and (p / "setup.py").is_file()
)
PY_DIR = f"python{sys.version_info.major}.{sys.version_info.minor}"
_SCRIPT_RE = re.compile(
    r"""["']\s*([A-Za-z0-9_.-]+)\s*=\s*([A-Za-z0-9_.]+):([A-Za-z0-9_]+)\s*["']"""
)


def _colcon() -> str:
    exe = Path(sys.executable).parent / "colcon"
    if exe.exists():
        return str(exe)
    found = shutil.which("colcon")
    if found is None:
        pytest.skip("colcon not installed")  # the venv has it (colcon-common-extensions)
    return found


@pytest.fixture(scope="module")
def install(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("colcon")
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    cmd = [
        _colcon(),
        "--log-base",
        str(base / "log"),
        "build",
        "--base-paths",
        *(str(ROOT / p) for p in PACKAGES),
        "--build-base",
        str(base / "build"),
        "--install-base",
        str(base / "install"),
        "--executor",
        "sequential",
    ]
    # wip_wbc's build compiles its kernel (wip_wbc/src: 2-4 min on 2 cores, more under load;
    # seconds when ccache holds the venv build's objects of the same sources)
    proc = subprocess.run(cmd, cwd=base, env=env, capture_output=True, text=True, timeout=1500)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    return base / "install"


def _install_env(install: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("WIP_CONFIG_DIR", "PYTHONPATH")}
    prefixes = [install / p for p in PACKAGES]
    env["PYTHONPATH"] = os.pathsep.join(str(p / "lib" / PY_DIR / "site-packages") for p in prefixes)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(str(p) for p in prefixes)
    env["PATH"] = os.pathsep.join([*(str(p / "bin") for p in prefixes), env.get("PATH", "")])
    return env


def _setup_py_scripts(pkg: str) -> set[str]:
    """console_script names written as ``"name = module:function"`` in the package's setup.py."""
    return {m.group(1) for m in _SCRIPT_RE.finditer((ROOT / pkg / "setup.py").read_text())}


def _installed_scripts(install: Path, pkg: str) -> set[str]:
    """console_scripts recorded by setuptools from setup.py in the installed egg-info."""
    site = install / pkg / "lib" / PY_DIR / "site-packages"
    infos = list(site.glob(f"{pkg}-*.egg-info")) + list(site.glob(f"{pkg}-*.dist-info"))
    assert infos, f"no egg-info for {pkg} in {site}"
    ep = infos[0] / "entry_points.txt"
    if not ep.exists():
        return set()
    cfg = configparser.ConfigParser()
    cfg.read(ep)
    return set(cfg["console_scripts"]) if cfg.has_section("console_scripts") else set()


def test_workspace_packages_found():
    assert "wip_msgs_py" in PACKAGES and "wip_sim_bridge" in PACKAGES


@pytest.mark.parametrize("pkg", PACKAGES)
def test_package_xml_format3_with_exec_depends(pkg):
    root = ET.parse(ROOT / pkg / "package.xml").getroot()
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == pkg
    assert root.findtext("version") and root.findtext("description") and root.findtext("license")
    assert root.find("maintainer") is not None
    exec_deps = [e.text for e in root.findall("exec_depend")] + [
        e.text for e in root.findall("depend")
    ]
    assert exec_deps and all(exec_deps), f"{pkg}: no exec_depend"
    assert root.findtext("export/build_type") == "ament_python"


@pytest.mark.slow  # the colcon build compiles wip_wbc's kernel: minutes
def test_install_layout_and_executables(install):
    env = _install_env(install)
    failures: list[str] = []
    n_exe = 0
    for pkg in PACKAGES:
        prefix = install / pkg
        assert (prefix / "share/ament_index/resource_index/packages" / pkg).is_file(), pkg
        assert (prefix / "share" / pkg / "package.xml").is_file(), pkg
        scripts = _installed_scripts(install, pkg)
        assert _setup_py_scripts(pkg) <= scripts, f"{pkg}: setup.py entry points not installed"
        for exe in sorted(scripts):
            path = prefix / "lib" / pkg / exe
            if not (path.is_file() and os.access(path, os.X_OK)):
                failures.append(f"{pkg}/{exe}: {path} missing or not executable")
                continue
            n_exe += 1
            proc = subprocess.run(
                [str(path), "--help"], env=env, capture_output=True, text=True, timeout=60
            )
            if proc.returncode != 0 or "usage" not in proc.stdout.lower():
                failures.append(
                    f"{pkg}/{exe} --help: rc={proc.returncode}\n{proc.stdout[-1500:]}"
                    f"{proc.stderr[-1500:]}"
                )
    assert not failures, "\n".join(failures)
    assert n_exe >= 1  # at least wip_sim_bridge's sim_node


@pytest.mark.slow
def test_installed_packages_import_from_install_and_find_config(install):
    sources = sorted(
        f.relative_to(ROOT / "config")
        for f in (ROOT / "config").rglob("*")
        if f.is_file() and "__pycache__" not in f.parts
    )
    code = (
        "import sys, wip_msgs_py, wip_sim_bridge, wip_msgs_py.paths as p, wip_wbc._kernel as k\n"
        "print(wip_msgs_py.__file__)\nprint(wip_sim_bridge.__file__)\nprint(p.config_dir())\n"
        "print(k.__file__)\n"
        "for rel in sys.argv[1:]:\n    print(p.config_path(*rel.split('/')))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, *(rel.as_posix() for rel in sources)],
        env=_install_env(install),
        capture_output=True,
        text=True,
        timeout=60,
        cwd=install,
    )
    assert proc.returncode == 0, proc.stderr
    msgs_file, bridge_file, config, kernel_file, *found = proc.stdout.split()
    assert Path(msgs_file).is_relative_to(install / "wip_msgs_py")
    assert Path(kernel_file).is_relative_to(
        install / "wip_wbc"
    )  # the compiled tick, built by colcon
    assert Path(bridge_file).is_relative_to(install / "wip_sim_bridge")
    assert Path(config) == install / "wip_msgs_py" / "share" / "wip_msgs_py" / "config"
    # every config file is installed by exactly one package, in its share/<pkg>/config, and
    # found there
    for rel, path in zip(sources, found, strict=True):
        owners = [
            pkg for pkg in PACKAGES if (install / pkg / "share" / pkg / "config" / rel).is_file()
        ]
        assert len(owners) == 1, f"{rel}: installed by {owners or 'no package'}"
        (pkg,) = owners
        assert Path(path) == install / pkg / "share" / pkg / "config" / rel
        assert Path(path).read_bytes() == (ROOT / "config" / rel).read_bytes(), rel
