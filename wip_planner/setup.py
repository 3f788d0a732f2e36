"""ament_python package wip_planner (console_scripts are its `ros2 run` executables)."""

from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "wip_planner"
DESCRIPTION = (
    (Path(__file__).resolve().parent / "package.xml").read_text().split("<description>")[1]
).split("</description>")[0]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        # this package's parameter files (wip_msgs_py.paths finds them in share/<pkg>/config)
        (f"share/{PACKAGE}/config", ["../config/planner.yaml", "../config/wip_model.yaml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="WIP whole-body control team",
    maintainer_email="wip-wbc@example.org",
    description=DESCRIPTION,
    license="BSD-3-Clause",
    entry_points={"console_scripts": ["planner_node = wip_planner.planner_node:main"]},
)
