"""MuJoCo offscreen renders of a run's snapshots (the simulated scene replayed from the logged
``qpos``), in a child process so that a machine without a headless GL context cannot abort
the report."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from wip_sim_bridge.experiments.report.figures import snapshot_indices, to_world
from wip_sim_bridge.experiments.report.runs import run_label
from wip_sim_bridge.experiments.runner import RunLog


def _style_for_render(m: Any) -> None:
    """Colours for the snapshots: robot light grey and translucent (the COM shows through),
    tray red, cup brown, floor grey; brighter headlight."""
    import mujoco

    for g in range(m.ngeom):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        if m.geom_bodyid[g] == 0:
            m.geom_rgba[g] = (0.55, 0.57, 0.6, 1.0)
        elif name == "tray":
            m.geom_rgba[g] = (0.85, 0.1, 0.1, 1.0)
        elif name == "cup":
            m.geom_rgba[g] = (0.55, 0.3, 0.1, 1.0)
        else:
            m.geom_rgba[g] = (0.8, 0.8, 0.82, 0.45)
    m.vis.headlight.ambient[:] = (0.45, 0.45, 0.45)
    m.vis.headlight.diffuse[:] = (0.7, 0.7, 0.7)


def render_in_subprocess(run_dir: Path, path: Path, n: int, timeout_s: float = 180.0) -> str:
    """:func:`render_mujoco_snapshots` of the run in ``run_dir`` in a child process with
    ``MUJOCO_GL=egl`` (unless MUJOCO_GL is already egl or osmesa): a machine without a headless GL
    context can abort the process that tries one, so the report's own process never does.
    Returns "" on success, else why not."""
    import subprocess
    import sys

    env = dict(os.environ)
    if env.get("MUJOCO_GL", "").lower() not in ("egl", "osmesa"):
        env["MUJOCO_GL"] = "egl"
    cmd = [
        sys.executable,
        "-m",
        "wip_sim_bridge.experiments.report",
        "--render",
        str(run_dir),
        str(path),
    ]
    try:
        proc = subprocess.run(
            [*cmd, str(n)], env=env, capture_output=True, text=True, timeout=timeout_s
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"{type(exc).__name__}: {exc}"
    if proc.returncode == 0 and path.is_file():
        return ""
    tail = (proc.stdout + proc.stderr).strip().splitlines()[-1:] or [""]
    return f"MUJOCO_GL={env['MUJOCO_GL']}: exit {proc.returncode}: {tail[0][:200]}"


def render_mujoco_snapshots(log: RunLog, path: Path, n: int = 6) -> str:
    """The robot at ``n`` instants rendered offscreen by MuJoCo (the simulated scene itself,
    replayed from the logged ``qpos``), whole-body COM as a blue sphere (and its ground
    projection).  Returns "" on success, else why it could not render (no GL context, ...)."""
    try:
        import mujoco

        from wip_sim_bridge.sim.scene import build_model

        a, meta = log.arrays, log.meta
        if "mj_qpos" not in a or a["t"].size == 0:
            return "no qpos in the log"
        m = build_model(
            meta["robot"],
            tray=meta.get("tray", False),
            cup=meta.get("cup", False),
            physics_dt=meta.get("physics_dt_s", 0.001),
        )
        d = mujoco.MjData(m)
        _style_for_render(m)
        width, height = 480, 560
        m.vis.global_.offwidth = max(m.vis.global_.offwidth, width)
        m.vis.global_.offheight = max(m.vis.global_.offheight, height)
        renderer = mujoco.Renderer(m, height, width)
    except Exception as exc:  # no GL / EGL / OSMesa on this machine
        return f"{type(exc).__name__}: {exc}"
    idx = snapshot_indices(log, n)
    planar = bool(meta["planar"])
    option = mujoco.MjvOption()
    contact = [g for g in range(m.ngeom) if m.geom_group[g] == 3 and m.geom_type[g] == 2]
    wheel_bodies = sorted({int(m.geom_bodyid[g]) for g in contact})
    wheel_r = float(m.geom_size[contact[0], 0]) if contact else 0.275
    images = []
    try:
        for k in idx:
            d.qpos[:] = a["mj_qpos"][k]
            mujoco.mj_forward(m, d)
            base = a["base_pos"][k]
            psi = float(a["psi"][k])
            comw = to_world(a["com"][k], psi, base)
            cam = mujoco.MjvCamera()
            cam.lookat[:] = [base[0], base[1], 0.62 if planar else 0.8]
            cam.distance = 2.8 if planar else 3.0
            cam.azimuth = 90.0 if planar else 90.0 + math.degrees(psi) - 50.0
            cam.elevation = -8.0 if planar else -20.0
            renderer.update_scene(d, camera=cam, scene_option=option)
            scn = renderer.scene
            rx = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # z -> y
            for b in wheel_bodies:
                if scn.ngeom < scn.maxgeom:  # the wheel (the sim's contact is a sphere of R)
                    mujoco.mjv_initGeom(
                        scn.geoms[scn.ngeom],
                        mujoco.mjtGeom.mjGEOM_CYLINDER,
                        np.array([wheel_r, 0.04, 0.0]),
                        d.xpos[b].copy(),
                        (d.xmat[b].reshape(3, 3) @ rx).flatten(),
                        np.array([0.25, 0.25, 0.28, 0.9], dtype=np.float32),
                    )
                    scn.ngeom += 1
            for pos, size, rgba in (
                (comw, 0.07, (0.05, 0.2, 1.0, 1.0)),
                (np.array([comw[0], comw[1], 0.005]), 0.025, (0.1, 0.3, 1.0, 0.8)),
            ):
                if scn.ngeom < scn.maxgeom:
                    mujoco.mjv_initGeom(
                        scn.geoms[scn.ngeom],
                        mujoco.mjtGeom.mjGEOM_SPHERE,
                        np.array([size, 0.0, 0.0]),
                        np.asarray(pos, dtype=float),
                        np.eye(3).flatten(),
                        np.asarray(rgba, dtype=np.float32),
                    )
                    scn.ngeom += 1
            images.append(renderer.render().copy())
    except Exception as exc:
        return f"{type(exc).__name__}: {exc}"
    finally:
        renderer.close()
    fig, axes = plt.subplots(1, len(images), figsize=(2.9 * len(images), 3.9), squeeze=False)
    for ax, img, k in zip(axes[0], images, idx, strict=True):
        ax.imshow(img)
        ax.set_axis_off()
        ax.set_title(f"t = {a['t'][k]:.2f} s, x0 = {a['x0'][k]:.2f} m", fontsize=9)
    fig.suptitle(
        f"{meta['experiment']} with {run_label(meta['high'] + '-' + meta['low'])}: MuJoCo "
        "offscreen render, blue sphere = whole-body COM (dot below: its ground projection)"
        + (f"; FELL at {meta['fell_at_s']:.2f} s" if meta.get("fell") else ""),
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return ""
