"""ament_python package wip_msgs_py (console_scripts are its `ros2 run` executables)."""

from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "wip_msgs_py"
DESCRIPTION = (
    (Path(__file__).resolve().parent / "package.xml").read_text().split("<description>")[1]
).split("</description>")[0]
HERE = Path(__file__).resolve().parent
ROBOTS = [
    str(f.relative_to(HERE, walk_up=True))
    for f in sorted((HERE.parent / "config" / "robots").iterdir())
    if f.is_file()
]
"""../config/robots, the robot descriptions every model is built from, installed to
share/wip_msgs_py/config/robots (wip_msgs_py.paths finds them there)."""


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config/robots", ROBOTS),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="WIP whole-body control team",
    maintainer_email="wip-wbc@example.org",
    description=DESCRIPTION,
    license="BSD-3-Clause",
    entry_points={"console_scripts": ["bag = wip_msgs_py.bag.cli:main"]},
)
