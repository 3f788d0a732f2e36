"""ament_python package wip_msgs_py (console_scripts are its `ros2 run` executables)."""

from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "wip_msgs_py"
DESCRIPTION = (
    (Path(__file__).resolve().parent / "package.xml").read_text().split("<description>")[1]
).split("</description>")[0]
HERE = Path(__file__).resolve().parent
CONFIG = HERE.parent / "config"


def _config_data_files() -> list[tuple[str, list[str]]]:
    """Mirror ../config into share/wip_msgs_py/config so installed nodes find robots and YAML."""
    groups: dict[str, list[str]] = {}
    for f in sorted(CONFIG.rglob("*")):
        if f.is_file():
            dest = f"share/{PACKAGE}/config/{f.parent.relative_to(CONFIG).as_posix()}".rstrip("/.")
            groups.setdefault(dest, []).append(str(f.relative_to(HERE, walk_up=True)))
    return sorted(groups.items())


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        *_config_data_files(),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="WIP whole-body control team",
    maintainer_email="wip-wbc@example.org",
    description=DESCRIPTION,
    license="BSD-3-Clause",
    entry_points={"console_scripts": ["bag = wip_msgs_py.bag.cli:main"]},
)
