"""Locate the project's configuration files (robot descriptions and YAML parameters).

In the source tree they all live in ``config/``; installed, each package carries its own in
``<prefix>/share/<package>/config`` (its ``setup.py`` installs them): ``wip_msgs_py`` the robot
descriptions (``robots/``, shared by the Pinocchio and the MuJoCo models), ``wip_planner``
``planner.yaml`` and ``wip_model.yaml``, ``wip_tvlqr`` ``tvlqr.yaml`` and ``mpc.yaml``,
``wip_wbc`` ``wbc.yaml``, ``wip_sim_bridge`` ``sim.yaml``, ``realtime.yaml``,
``experiments.yaml`` and ``scenarios/``.

Resolution order (:func:`config_dirs`):

1. ``$WIP_CONFIG_DIR`` if set (one directory laid out as ``config/``);
2. ``<prefix>/share/<package>/config`` of every installed package of :data:`PACKAGES`, for
   every prefix of ``$AMENT_PREFIX_PATH`` and ``sys.prefix`` (colcon or pip install);
3. the ``config/`` directory of the source checkout this module lives in (editable installs).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

PACKAGES = ("wip_msgs_py", "wip_planner", "wip_tvlqr", "wip_wbc", "wip_sim_bridge")
"""The packages that install configuration files, the shared descriptions' owner first."""


class ConfigNotFoundError(FileNotFoundError):
    """Raised when no config directory, or no file inside it, can be found."""


def _candidates() -> list[Path]:
    found: list[Path] = []
    env = os.environ.get("WIP_CONFIG_DIR")
    if env:
        found.append(Path(env))
    for prefix in (*os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep), sys.prefix):
        if prefix:
            found += [Path(prefix) / "share" / pkg / "config" for pkg in PACKAGES]
    found.append(Path(__file__).resolve().parents[2] / "config")
    return found


def config_dirs() -> list[Path]:
    """The existing config directories, in resolution order (module docstring)."""
    dirs = []
    for candidate in _candidates():
        if candidate.is_dir() and candidate not in dirs:
            dirs.append(candidate)
    return dirs


def config_dir() -> Path:
    """The directory of the robot descriptions (``robots/``): the first config directory that
    has them."""
    for candidate in config_dirs():
        if (candidate / "robots").is_dir():
            return candidate
    raise ConfigNotFoundError(
        "no config directory found; set WIP_CONFIG_DIR or install wip_msgs_py "
        f"(looked in: {', '.join(str(c) for c in _candidates())})"
    )


def config_path(*parts: str) -> Path:
    """Return ``parts`` (e.g. ``"sim.yaml"``, ``"robots", "krang.urdf"``) in the first config
    directory that has it, raising :class:`ConfigNotFoundError` if none does."""
    dirs = config_dirs()
    for directory in dirs:
        path = directory.joinpath(*parts)
        if path.exists():
            return path
    raise ConfigNotFoundError(
        f"config file not found: {Path(*parts)} (looked in: {', '.join(map(str, dirs)) or '-'})"
    )
