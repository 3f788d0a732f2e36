"""ament_python package wip_sim_bridge (console_scripts are its `ros2 run` executables)."""

from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "wip_sim_bridge"
DESCRIPTION = (
    (Path(__file__).resolve().parent / "package.xml").read_text().split("<description>")[1]
).split("</description>")[0]

HERE = Path(__file__).resolve().parent
LAUNCH = HERE / "launch"
SCENARIOS = [
    str(f.relative_to(HERE, walk_up=True))
    for f in sorted((HERE.parent / "config" / "scenarios").glob("*.yaml"))
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", [f"launch/{p.name}" for p in sorted(LAUNCH.glob("*.py"))]),
        # this package's parameter files and scenarios (wip_msgs_py.paths finds them there)
        (
            f"share/{PACKAGE}/config",
            ["../config/sim.yaml", "../config/realtime.yaml", "../config/experiments.yaml"],
        ),
        (f"share/{PACKAGE}/config/scenarios", SCENARIOS),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="WIP whole-body control team",
    maintainer_email="wip-wbc@example.org",
    description=DESCRIPTION,
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [
            "sim_node = wip_sim_bridge.sim.sim_node:main",
            "bringup = wip_sim_bridge.bringup.run:main",
            "goal_publisher_node = wip_sim_bridge.bringup.goal_publisher_node:main",
            "responder_node = wip_sim_bridge.sim.responder_node:main",
        ]
    },
)
