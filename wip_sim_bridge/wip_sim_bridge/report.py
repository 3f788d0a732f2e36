"""Report of the experiments: figures (PNG, matplotlib Agg) and ``report.md`` with the table.

Reads what ``wip_sim_bridge.experiments`` wrote under the output directory
(``<experiment>/<high>-<low>/{metrics.json, log.npz, log_meta.json}``) and writes, next to them:

* ``fig4_planar_<low>.png``: the paper's Fig. 4, simplified-model x, theta, x_dot, theta_dot,
  theta_ddot of ``planar_move``: plan reference (red), TVLQR (green), MPC (blue), one figure per
  low level;
* ``ee_error_<experiment>.png``: end-effector position and orientation error over time, every run;
* ``cup_<experiment>.png``: cup displacement on the tray (tray runs);
* ``snapshots_<experiment>_<high>-<low>.png``: the robot at several instants (Figs. 3 and 5),
  drawn from the kinematics of the logged configurations (Pinocchio forward kinematics of the
  same URDF), COM blue, tray red, cup brown;
* ``report.md``: the summary table of every run, the one-parameter-set check, the comparison with
  the paper, and the figures.

Nothing here changes a number: every value shown comes from the run's own files.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from wip_sim_bridge.metrics import PSI_DOT_EXIT, THETA_DOT_EXIT, X_DOT_EXIT, settle_time
from wip_sim_bridge.runner import RunLog

HIGH_COLORS = {"tvlqr": "tab:green", "mpc": "tab:blue"}
LOW_STYLES = {"res_clf_qp": "-", "weighted_qp": "--"}
NAMES = {
    "tvlqr": "TVLQR",
    "mpc": "MPC [8]",
    "res_clf_qp": "RES-CLF-QP",
    "weighted_qp": "weighted QP [8]",
}
PAPER_PLANAR_ARRIVAL_S = 6.0


def load_runs(output: Path) -> dict[str, dict[str, dict[str, Any]]]:
    """``{experiment: {label: {"metrics": dict | None, "log": RunLog | None, "error": str}}}``."""
    runs: dict[str, dict[str, dict[str, Any]]] = {}
    for d in sorted(p for p in output.glob("*/*") if p.is_dir()):
        entry: dict[str, Any] = {"metrics": None, "log": None, "error": ""}
        if (d / "metrics.json").is_file():
            entry["metrics"] = json.loads((d / "metrics.json").read_text())
        if (d / "log.npz").is_file():
            entry["log"] = RunLog.load(d)
        if (d / "error.txt").is_file():
            entry["error"] = (d / "error.txt").read_text()
        if entry["metrics"] or entry["log"] or entry["error"]:
            runs.setdefault(d.parent.name, {})[d.name] = entry
    return runs


def _label(label: str) -> str:
    high, low = label.split("-", 1)
    return f"{NAMES.get(high, high)} + {NAMES.get(low, low)}"


def _split(label: str) -> tuple[str, str]:
    high, low = label.split("-", 1)
    return high, low


# --------------------------------------------------------------------------- Fig. 4
def figure4(runs: dict[str, dict[str, Any]], low: str, path: Path) -> bool:
    """Fig. 4 of the paper for one low level; False when no planar_move run with it exists."""
    logs = {
        _split(lab)[0]: r["log"]
        for lab, r in runs.items()
        if r["log"] is not None and _split(lab)[1] == low
    }
    if not logs:
        return False
    fig, axes = plt.subplots(1, 5, figsize=(20, 3.8))
    keys = [
        ("x", "ref_x", "x [m]"),
        ("theta", "ref_theta", "θ [rad]"),
        ("x_dot", "ref_x_dot", "ẋ [m/s]"),
        ("theta_dot", "ref_theta_dot", "θ̇ [rad/s]"),
        ("theta_ddot", "ref_theta_ddot", "θ̈ [rad/s²]"),
    ]
    ref_drawn = False
    for high in ("mpc", "tvlqr"):
        log = logs.get(high)
        if log is None:
            continue
        a = log.arrays
        t = a["t"]
        for ax, (k, rk, title) in zip(axes, keys, strict=True):
            if k == "theta_ddot":
                y = np.gradient(a["theta_dot"], t) if t.size > 1 else a["theta_dot"] * 0
            else:
                y = a[k]
            ax.plot(t, y, color=HIGH_COLORS[high], lw=1.2, label=NAMES[high], zorder=2)
            if not ref_drawn:
                ax.plot(
                    t, a[rk], color="tab:red", lw=1.4, ls="--", label="reference (DDP)", zorder=3
                )
            ax.set_title(f"({'abcde'[keys.index((k, rk, title))]}) {title}")
            ax.set_xlabel("t [s]")
            ax.grid(alpha=0.3)
        ref_drawn = True
        if log.meta.get("fell"):
            for ax in axes:
                ax.axvline(log.meta["fell_at_s"], color=HIGH_COLORS[high], ls=":", lw=1)
    axes[4].set_ylim(*_robust_limits([logs[h] for h in logs]))
    axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle(
        f"planar_move, simplified model: reference vs state, low level {NAMES[low]} "
        "(θ̈ of the state: finite difference of θ̇; dotted line: fall)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _robust_limits(logs: list[RunLog]) -> tuple[float, float]:
    vals = []
    for log in logs:
        a = log.arrays
        if a["t"].size > 1:
            vals.append(np.gradient(a["theta_dot"], a["t"]))
        vals.append(a["ref_theta_ddot"])
    v = np.concatenate(vals) if vals else np.zeros(1)
    lo, hi = np.percentile(v, [0.5, 99.5])
    pad = 0.2 * max(hi - lo, 1e-3)
    return float(lo - pad), float(hi + pad)


# --------------------------------------------------------------------------- EE errors
def figure_ee_errors(exp: str, runs: dict[str, dict[str, Any]], path: Path) -> bool:
    """Position (top) and orientation (bottom) error of each end effector over time."""
    logs = {lab: r["log"] for lab, r in runs.items() if r["log"] is not None}
    if not logs:
        return False
    ees = next(iter(logs.values())).meta["end_effectors"]
    reaching = next(iter(logs.values())).meta.get("reaching_end_effectors", [])
    fig, axes = plt.subplots(2, len(ees), figsize=(6.5 * len(ees), 6), squeeze=False)
    for lab, log in sorted(logs.items()):
        high, low = _split(lab)
        a = log.arrays
        for j, ee in enumerate(ees):
            kw = {
                "color": HIGH_COLORS[high],
                "ls": LOW_STYLES[low],
                "lw": 1.2,
                "label": _label(lab),
            }
            axes[0, j].plot(a["t"], np.maximum(a[f"ee_pos_err_{ee}"] * 100.0, 1e-4), **kw)
            axes[1, j].plot(a["t"], np.maximum(a[f"ee_rot_err_{ee}"], 1e-6), **kw)
    for j, ee in enumerate(ees):
        role = "reaching (target step at t = 0)" if ee in reaching else "held"
        axes[0, j].set_title(f"{ee}: position error [cm] ({role})")
        axes[1, j].set_title(f"{ee}: orientation error [rad] (held)")
        for i in range(2):
            axes[i, j].grid(alpha=0.3)
            axes[i, j].set_xlabel("t [s]")
            axes[i, j].set_yscale("log")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(
        f"{exp}: end-effector errors in frame 0 (ground truth; log scale, floored at 1 µm and "
        "1 µrad)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def figure_cup(exp: str, runs: dict[str, dict[str, Any]], path: Path, limit_m: float) -> bool:
    """Cup displacement in the tray plane and its lift, every run."""
    logs = {lab: r["log"] for lab, r in runs.items() if r["log"] is not None}
    logs = {k: v for k, v in logs.items() if "cup_rel" in v.arrays}
    if not logs:
        return False
    fig, axes = plt.subplots(1, 2, figsize=(13, 3.8))
    for lab, log in sorted(logs.items()):
        high, low = _split(lab)
        rel = log.arrays["cup_rel"]
        t = log.arrays["t"]
        kw = {"color": HIGH_COLORS[high], "ls": LOW_STYLES[low], "lw": 1.2, "label": _label(lab)}
        axes[0].plot(t, np.hypot(rel[:, 0], rel[:, 1]) * 100, **kw)
        axes[1].plot(t, rel[:, 2] * 1000, **kw)
    axes[0].axhline(limit_m * 100, color="k", ls=":", lw=1, label="success limit")
    axes[0].set_title("cup slip on the tray [cm]")
    axes[1].set_title("cup lift above its resting height [mm]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_xlabel("t [s]")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


# --------------------------------------------------------------------------- snapshots
def _skeleton(model: Any, data: Any, q: np.ndarray) -> tuple[list, dict, np.ndarray]:
    """Segments (frame 0), end-effector positions and COM of configuration ``q``."""
    import pinocchio as pin
    from wip_msgs_py.state import FullState

    nb = 1 if model.planar else 2
    state = FullState(0.0, 0.0, 0.0, 0.0, q, np.zeros(len(q) + nb), model.planar)
    terms = model.compute(data, state)
    pm, pd = model.pin_model, data.pin_data
    pts = [pd.oMi[j].translation.copy() for j in range(pm.njoints)]
    segs = [(pts[pm.parents[j]], pts[j]) for j in range(2, pm.njoints)]
    ees = {}
    for ee in model.end_effectors:
        fid = pm.getFrameId(ee)
        parent = pm.frames[fid].parentJoint if hasattr(pm.frames[fid], "parentJoint") else None
        p = pd.oMf[fid].translation.copy()
        if parent is not None:
            segs.append((pts[parent], p))
        ees[ee] = p
    _ = pin  # forward kinematics ran inside model.compute
    return segs, ees, np.asarray(terms.com_in_frame0, dtype=float).copy()


def _to_world(p: np.ndarray, psi: float, base: np.ndarray) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]]) + base


def snapshot_indices(log: RunLog, n: int) -> np.ndarray:
    """``n`` tick indices spread over the motion: from 0 to 1 s after the arrival (or the fall,
    or the end of the run)."""
    t = log.arrays["t"]
    end = t[-1]
    mpath = log.meta.get("_arrival_s")
    if mpath is not None and math.isfinite(mpath):
        end = min(end, mpath + 1.0)
    k_end = int(np.searchsorted(t, end, side="right") - 1)
    return np.unique(np.linspace(0, max(k_end, 0), n).round().astype(int))


def figure_snapshots(log: RunLog, path: Path, n: int = 6) -> bool:
    """The robot at ``n`` instants (side view for the planar robot, 3-D for Krang)."""
    from wip_wbc.model import FullBodyModel

    a, meta = log.arrays, log.meta
    t = a["t"]
    if t.size == 0:
        return False
    model = FullBodyModel.load(meta["robot"])
    data = model.create_data()
    idx = snapshot_indices(log, n)
    planar = bool(meta["planar"])
    fig = plt.figure(figsize=(3.3 * len(idx), 4.2 if planar else 4.6))
    R = model.wheel_radius
    for i, k in enumerate(idx):
        base = a["base_pos"][k]
        psi = float(a["psi"][k])
        segs, ees, com = _skeleton(model, data, a["q"][k])
        W = [(_to_world(p0, psi, base), _to_world(p1, psi, base)) for p0, p1 in segs]
        comw = _to_world(com, psi, base)
        if planar:
            ax = fig.add_subplot(1, len(idx), i + 1)
            for p0, p1 in W:
                ax.plot([p0[0], p1[0]], [p0[2], p1[2]], color="0.25", lw=2.5)
            ax.add_patch(plt.Circle((base[0], base[2]), R, fill=False, color="0.2", lw=1.5))
            ax.plot(comw[0], comw[2], "o", color="tab:blue", ms=8, label="COM")
            ax.plot([base[0], comw[0]], [base[2], comw[2]], color="tab:blue", lw=0.8, ls=":")
            for p in ees.values():
                pw = _to_world(p, psi, base)
                ax.plot(pw[0], pw[2], "s", color="tab:orange", ms=5)
            ax.axhline(0.0, color="k", lw=1)
            ax.set_xlim(base[0] - 0.8, base[0] + 0.8)
            ax.set_ylim(-0.05, 1.65)
            ax.set_aspect("equal")
            ax.set_xlabel("x [m]")
        else:
            ax = fig.add_subplot(1, len(idx), i + 1, projection="3d")
            for p0, p1 in W:
                ax.plot(*zip(p0, p1, strict=True), color="0.25", lw=2)
            ax.scatter(*comw, color="tab:blue", s=40, depthshade=False)
            ax.plot(
                [base[0], comw[0]],
                [base[1], comw[1]],
                [base[2], comw[2]],
                color="tab:blue",
                lw=0.8,
                ls=":",
            )
            ax.scatter(comw[0], comw[1], 0.0, color="tab:blue", s=10, marker="x")
            if "tray_pos" in a:
                c, xa = a["tray_pos"][k], a["tray_xaxis"][k]
                e0, e1 = c - 0.15 * xa, c + 0.15 * xa
                ax.plot(*zip(e0, e1, strict=True), color="tab:red", lw=3)
            if "cup_pos" in a:
                ax.scatter(*a["cup_pos"][k], color="saddlebrown", s=60, marker="s")
            for wheel_y in (-0.3575, 0.3575):
                ang = np.linspace(0, 2 * np.pi, 40)
                pts = np.array([[R * np.cos(u), wheel_y, R * np.sin(u)] for u in ang])
                pw = np.array([_to_world(p, psi, base) for p in pts])
                ax.plot(pw[:, 0], pw[:, 1], pw[:, 2], color="0.2", lw=1)
            ax.set_xlim(base[0] - 0.7, base[0] + 0.7)
            ax.set_ylim(base[1] - 0.7, base[1] + 0.7)
            ax.set_zlim(0.0, 1.4)
            ax.set_box_aspect((1, 1, 1))
            ax.view_init(elev=14, azim=-62)
            ax.set_xlabel("x")
            ax.set_ylabel("y")
        ax.set_title(f"t = {t[k]:.2f} s, x0 = {a['x0'][k]:.2f} m", fontsize=9)
    fig.suptitle(
        f"{meta['experiment']} with {_label(meta['high'] + '-' + meta['low'])}: "
        "blue dot COM, red line tray, brown square cup (drawn from the kinematics)"
        + (f"; FELL at {meta['fell_at_s']:.2f} s" if meta.get("fell") else ""),
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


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
    cmd = [sys.executable, "-m", "wip_sim_bridge.report", "--render", str(run_dir), str(path)]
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

        from wip_sim_bridge.scene import build_model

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
            comw = _to_world(a["com"][k], psi, base)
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
        f"{meta['experiment']} with {_label(meta['high'] + '-' + meta['low'])}: MuJoCo offscreen "
        "render, blue sphere = whole-body COM (dot below: its ground projection)"
        + (f"; FELL at {meta['fell_at_s']:.2f} s" if meta.get("fell") else ""),
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return ""


# --------------------------------------------------------------------------- the report
def plan_arrival_s(meta: dict[str, Any], tolerance_m: float) -> float:
    """Arrival time of the DDP plan itself ([8]'s exit thresholds), nan without a goal."""
    if not meta.get("goal_xy"):
        return math.nan
    X = np.asarray(meta["plan_X"], dtype=float)
    names = meta["plan_state_names"]
    t = np.asarray(meta["plan_times_s"], dtype=float)
    gx, gy = meta["goal_xy"]
    if meta["planar"]:
        dist = np.abs(X[:, names.index("x")] - gx)
    else:
        dist = np.hypot(X[:, names.index("x0")] - gx, X[:, names.index("y0")] - gy)
    ok = (
        (dist < tolerance_m)
        & (np.abs(X[:, names.index("x_dot")]) < X_DOT_EXIT)
        & (np.abs(X[:, names.index("theta_dot")]) < THETA_DOT_EXIT)
    )
    if "psi_dot" in names:
        ok &= np.abs(X[:, names.index("psi_dot")]) < PSI_DOT_EXIT
    return settle_time(t, ok)


COLUMNS = [
    ("success", "pass", "{}"),
    ("arrival_time_s", "arrival [s]", "{:.2f}"),
    ("final_position_error_m", "goal err [cm]", "{:.2f}", 100.0),
    ("reach_final_error_m", "reach err [cm]", "{:.2f}", 100.0),
    ("x_rms_m", "x rms [cm]", "{:.2f}", 100.0),
    ("theta_rms_rad", "θ rms [mrad]", "{:.1f}", 1000.0),
    ("ee_pos_max_dev_m", "EE pos dev [cm]", "{:.2f}", 100.0),
    ("ee_rot_max_dev_rad", "EE rot dev [mrad]", "{:.1f}", 1000.0),
    ("cup_max_slip_m", "cup slip [cm]", "{:.2f}", 100.0),
    ("torque_peak_ratio", "τ peak / limit", "{:.2f}"),
    ("clamp_count", "clamps", "{}"),
    ("clf_satisfied_ratio", "CLF ok", "{:.3f}"),
    ("qp_relaxed_ticks", "relaxed", "{}"),
    ("qp_error_ticks", "error", "{}"),
    ("x_ddot_model_gain", "ẍ / model ẍ", "{:.2f}"),
    ("wbc_tick_us_median", "wbc tick [µs]", "{:.0f}"),
]


def _cell(m: dict[str, Any], col: tuple) -> str:
    key, fmt = col[0], col[2]
    if key not in m or m[key] is None:
        return "–"
    v = m[key]
    if key == "success":
        return "**PASS**" if v else "FAIL"
    if isinstance(v, float) and math.isnan(v):
        return "never"
    if len(col) > 3:
        v = v * col[3]
    return fmt.format(v)


def summary_table(runs: dict[str, dict[str, dict[str, Any]]]) -> str:
    """Markdown table of every run."""
    head = ["experiment", "high", "low"] + [c[1] for c in COLUMNS] + ["failed checks"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for exp in sorted(runs):
        for lab in sorted(runs[exp]):
            r = runs[exp][lab]
            high, low = _split(lab)
            m = r["metrics"]
            if m is None:
                cells = ["CRASHED"] + ["–"] * (len(COLUMNS) - 1) + ["see error.txt"]
            else:
                failed = [k for k, v in m["checks"].items() if not v]
                if m["fell"]:
                    failed = [f"fell at {m['fell_at_s']:.2f} s"] + [
                        f for f in failed if f != "no_fall"
                    ]
                cells = [_cell(m, c) for c in COLUMNS] + [", ".join(failed) or "–"]
            lines.append(f"| {exp} | {NAMES[high]} | {NAMES[low]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _experiments_section(runs: dict[str, dict[str, dict[str, Any]]]) -> str:
    """What each experiment is, from its runs' own metadata."""
    lines = ["## The experiments", ""]
    for exp in sorted(runs):
        meta = next((r["log"].meta for r in runs[exp].values() if r["log"] is not None), None)
        if meta is None:
            continue
        q0 = ", ".join(
            f"{v:.3f}"
            for v in next(
                r["log"].arrays["q"][0] for r in runs[exp].values() if r["log"] is not None
            )
        )
        lines.append(
            f"- **{exp}**: scenario `{Path(meta['scenario_file']).name}` ({meta['robot']}), "
            f"{meta['duration_s']:.1f} s simulated, DDP t_f = {meta['plan_final_time_s']:.1f} s, "
            f"QP every {meta['control_period_s']:.3f} s, TVLQR every "
            f"{meta['high_level_parameters']['tvlqr_period_s']:.2f} s, MPC every "
            f"{meta['high_level_parameters']['mpc_period_s']:.2f} s, state from the "
            f"{meta['state_source']}, payload in the controllers' model: "
            f"{', '.join(meta.get('payload_bodies') or []) or 'none'} "
            f"({meta.get('payload_kg', 0.0):.2f} kg); success: "
            + ", ".join(f"{k} {v:g}" for k, v in meta["success_thresholds"].items())
            + f"; initial q = [{q0}] rad."
        )
    return "\n".join(lines)


def _tuning_section(output: Path) -> str:
    """The weighted-QP tuning on its experiment (``weighted_qp_tuning.json``), if it ran."""
    path = output / "weighted_qp_tuning.json"
    if not path.is_file():
        return "## Weighted-QP tuning\n\nNot run: the weighted QP used `wbc.yaml`'s weights."
    tun = json.loads(path.read_text())
    lines = [
        "## Weighted-QP tuning",
        "",
        f"The weighted QP's weights per task kind were tuned on **{tun['experiment']}** "
        f"({NAMES.get(tun['high'], tun['high'])}) over the grid below; score = the largest "
        "fraction of a success tolerance used (reach error / 2 cm, held-hand deviation / 2 cm, "
        "orientation deviation / 50 mrad), smallest wins among the candidates that pass. Chosen: "
        f"**{tun['chosen']}**, then used unchanged in every weighted-QP run above.",
        "",
        "| weights | pass | reach err [cm] | held-hand dev [cm] | rot dev [mrad] | score |",
        "|---|---|---|---|---|---|",
    ]
    for r in tun["rows"]:
        w = ", ".join(f"{k} {v:g}" for k, v in r["weights"].items())
        if r.get("score") is None:
            lines.append(f"| {w} | CRASHED | – | – | – | – |")
            continue
        lines.append(
            f"| {w} | {'PASS' if r['success'] else 'FAIL'} | "
            f"{(r.get('reach_final_error_m') or 0.0) * 100:.2f} | "
            f"{r['ee_pos_max_dev_m'] * 100:.2f} | {r['ee_rot_max_dev_rad'] * 1000:.1f} | "
            f"{r['score']:.3f} |"
        )
    return "\n".join(lines)


def _parameter_section(runs: dict[str, dict[str, dict[str, Any]]]) -> str:
    hashes: dict[str, set[str]] = {}
    for exp in runs:
        for _lab, r in runs[exp].items():
            if r["log"] is not None:
                hashes.setdefault(r["log"].meta["low"], set()).add(
                    r["log"].meta["wbc_parameters_sha1"]
                )
    all_hashes = set().union(*hashes.values()) if hashes else set()
    lines = [
        "## One low-level parameter set for every task (the paper's claim)",
        "",
        "Every run loads `config/wbc.yaml`; the RES-CLF-QP runs it as it is, the weighted QP with "
        "its weights tuned on `krang_reach` (section below), the same set on `krang_tray` and "
        "`planar_move`. SHA-1 of the low-level parameter set (gains, CLF Q, ε, relaxation, "
        "weights, limits) per low level, over all experiments (one value per low level: "
        "nothing changed between tasks):",
        "",
    ]
    for low, hs in sorted(hashes.items()):
        lines.append(f"- {NAMES[low]}: {', '.join(sorted(h[:12] for h in hs))}")
    lines.append(
        "- distinct parameter sets per low level: "
        + ", ".join(f"{NAMES[low]} **{len(hs)}**" for low, hs in sorted(hashes.items()))
        + f" ({len(all_hashes)} over both)"
    )
    lines.append("")
    krang = [e for e in ("krang_reach", "krang_tray", "krang_tray_payload_unmodelled") if e in runs]
    lines.append("| low level | high level | " + " | ".join(krang) + " |")
    lines.append("|---|---|" + "---|" * len(krang))
    for low in ("res_clf_qp", "weighted_qp"):
        for high in ("tvlqr", "mpc"):
            cells = []
            for exp in krang:
                m = (runs.get(exp, {}).get(f"{high}-{low}") or {}).get("metrics")
                if m is None:
                    cells.append("not run")
                    continue
                failed = [k for k, v in m["checks"].items() if not v]
                detail = (
                    f"reach err {m.get('reach_final_error_m', math.nan) * 100:.2f} cm, "
                    if exp == "krang_reach"
                    else f"cup slip {m.get('cup_max_slip_m', math.nan) * 100:.2f} cm (after "
                    f"0.2 s: {m.get('cup_slip_after_settle_m', math.nan) * 100:.2f} cm), goal err "
                    f"{m.get('final_position_error_m', math.nan) * 100:.2f} cm, "
                )
                detail += f"held EE {m['ee_pos_max_dev_m'] * 100:.2f} cm"
                verdict = "PASS" if m["success"] else "FAIL (" + ", ".join(failed) + ")"
                cells.append(f"{verdict}: {detail}")
            lines.append(f"| {NAMES[low]} | {NAMES[high]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_report(output: Path, cfg: Any = None, render: bool = True) -> Path:
    """Figures and ``report.md`` under ``output`` (``render``: also the MuJoCo offscreen
    snapshots); returns the report's path."""
    output = Path(output)
    runs = load_runs(output)
    figs: list[tuple[str, str]] = []
    render_notes: list[str] = []
    snapshots_n = getattr(cfg, "snapshots", 6) if cfg is not None else 6
    if "planar_move" in runs:
        for low in ("res_clf_qp", "weighted_qp"):
            name = f"fig4_planar_{low}.png"
            if figure4(runs["planar_move"], low, output / name):
                figs.append((name, f"Fig. 4 reproduced, planar_move, low level {NAMES[low]}"))
    for exp in sorted(runs):
        name = f"ee_error_{exp}.png"
        if figure_ee_errors(exp, runs[exp], output / name):
            figs.append((name, f"{exp}: end-effector errors, every run"))
        limit = 0.05
        for r in runs[exp].values():
            if r["log"] is not None:
                limit = r["log"].meta["success_thresholds"].get("cup_max_slip_m", limit)
        name = f"cup_{exp}.png"
        if figure_cup(exp, runs[exp], output / name, limit):
            figs.append((name, f"{exp}: cup on the tray, every run"))
        for lab in ("tvlqr-res_clf_qp", "tvlqr-weighted_qp", "mpc-res_clf_qp", "mpc-weighted_qp"):
            r = runs[exp].get(lab)
            if r and r["log"] is not None:
                if r["metrics"] is not None:
                    r["log"].meta["_arrival_s"] = r["metrics"]["arrival_time_s"]
                name = f"snapshots_{exp}_{lab}.png"
                if figure_snapshots(r["log"], output / name, snapshots_n):
                    figs.append((name, f"{exp}: snapshots, {_label(lab)} (kinematics)"))
                name = f"render_{exp}_{lab}.png"
                if not render:
                    continue
                why = render_in_subprocess(output / exp / lab, output / name, snapshots_n)
                if not why:
                    figs.append((name, f"{exp}: snapshots, {_label(lab)} (MuJoCo render)"))
                else:
                    render_notes.append(f"{exp}/{lab}: MuJoCo render unavailable ({why})")
    lines = [
        "# Experiments of section IV, with the baselines of [8]",
        "",
        "Generated by `make experiments` (`python -m wip_sim_bridge.experiments`): every number "
        "below is read from the runs' `metrics.json` in this directory. Runs are in-process "
        "lockstep (MuJoCo + wbc + high level, `wip_sim_bridge.runner`), deterministic.",
        "",
        _provenance_line(output),
        "",
        "## Summary of all runs",
        "",
        summary_table(runs),
        "",
        "Columns: see `wip_sim_bridge/metrics.py`. *arrival*: driving tasks, time after which the "
        "axle stays within the goal tolerance with [8]'s exit speeds (ẋ < 0.01 m/s, θ̇ < 0.03 "
        "rad/s, ψ̇ < 0.03 rad/s); reaching task, time after which the reaching hand stays within "
        "its tolerance. *EE pos dev*: largest deviation of a *held* hand. *CLF ok*: fraction of "
        "ticks whose predicted CLF decay (eq. 27) holds for every task (for the weighted QP, "
        "evaluated on its solution: it does not impose it).",
        "",
    ]
    pm = runs.get("planar_move", {})
    if pm:
        lines += ["## planar_move against the paper", ""]
        first = next((r["log"] for r in pm.values() if r["log"] is not None), None)
        if first is not None:
            q0 = ", ".join(f"{math.degrees(v):.1f}" for v in first.arrays["q"][0])
            lines += [
                f"Initial state used: q(0) = [{q0}] deg, x = ẋ = q̇ = 0, so θ(0) = "
                f"{math.degrees(first.arrays['theta'][0]):.2f} deg: the paper's body joints "
                "q2..q6 with the base pitch q1 that balances them, matching the paper's "
                "simplified initial state [x, θ, ẋ, θ̇] = 0 (the paper's own q1 = -24.3 deg "
                "gives θ(0) = +5.0 deg on this model; see config/robots/README.md).",
                "",
            ]
        for lab in sorted(pm):
            r = pm[lab]
            if r["metrics"] is None or r["log"] is None:
                continue
            m, meta = r["metrics"], r["log"].meta
            tol = meta["success_thresholds"].get("goal_tolerance_m", 0.02)
            lines.append(
                f"- {_label(lab)}: arrival {_fmt_s(m['arrival_time_s'])} (the DDP plan itself: "
                f"{_fmt_s(plan_arrival_s(meta, tol))}; paper: ~{PAPER_PLANAR_ARRIVAL_S:.0f} s), "
                f"final |x − 5| = {m['final_position_error_m'] * 100:.2f} cm, held-hand deviation "
                f"{m['ee_pos_max_dev_m'] * 100:.2f} cm"
                + (f", FELL at {m['fell_at_s']:.2f} s" if m["fell"] else "")
            )
        lines.append("")
    lines += [_experiments_section(runs), ""]
    lines += [_parameter_section(runs), ""]
    lines += [_tuning_section(output), ""]
    crashed = [(e, lab, r["error"]) for e in runs for lab, r in runs[e].items() if r["error"]]
    if crashed:
        lines += ["## Runs that crashed", ""]
        for e, lab, err in crashed:
            lines += [f"### {e}/{lab}", "", "```", err.strip()[-2000:], "```", ""]
    lines += ["## Figures", ""]
    if render_notes:
        lines += ["MuJoCo offscreen rendering failed, kinematic drawings only:", ""]
        lines += [f"- {note}" for note in render_notes] + [""]
    for name, caption in figs:
        lines += [f"### {caption}", "", f"![{caption}]({name})", ""]
    path = output / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _provenance_line(output: Path) -> str:
    path = output / "provenance.json"
    if not path.is_file():
        return "Provenance: not recorded."
    p = json.loads(path.read_text())
    warn = (
        " **WARNING: sources changed while the runs ran; rerun.**"
        if p.get("sources_changed_during_runs")
        else ""
    )
    return (
        f"Provenance: sources + config SHA-1 `{p['sources_sha1'][:12]}` ({p['files']} files, "
        f"newest {p['newest_file']}), runs finished {p['runs_finished']}.{warn}"
    )


def _fmt_s(v: float) -> str:
    return "never" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f} s"


def main() -> None:
    """``python -m wip_sim_bridge.report [OUTPUT_DIR]``: rewrite the report of existing runs;
    ``--render RUN_DIR PNG N``: the MuJoCo snapshots of one run (used in a child process)."""
    import sys

    if len(sys.argv) > 1 and sys.argv[1] == "--render":
        run_dir, png, n = Path(sys.argv[2]), Path(sys.argv[3]), int(sys.argv[4])
        log = RunLog.load(run_dir)
        metrics = run_dir / "metrics.json"
        if metrics.is_file():
            log.meta["_arrival_s"] = json.loads(metrics.read_text())["arrival_time_s"]
        why = render_mujoco_snapshots(log, png, n)
        if why:
            print(why, file=sys.stderr)
        sys.exit(1 if why else 0)
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/experiments")
    print(write_report(out))


if __name__ == "__main__":
    main()
