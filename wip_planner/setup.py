"""ament_python package wip_planner; console_scripts are the `ros2 run wip_planner <exe>` executables."""

from setuptools import find_packages, setup

PACKAGE = "wip_planner"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="WIP whole-body control team",
    maintainer_email="wip-wbc@example.org",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="BSD-3-Clause",
    entry_points={"console_scripts": []},
)
