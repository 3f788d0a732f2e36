"""The report's figures from the runs' logs (matplotlib, Agg): Fig. 4, end-effector errors,
cup slip, and the kinematic snapshots (Figs. 3 and 5)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from wip_sim_bridge.experiments.report.runs import (
    HIGH_COLORS,
    LOW_STYLES,
    NAMES,
    run_label,
    split_label,
)
from wip_sim_bridge.experiments.runner import RunLog


def figure4(runs: dict[str, dict[str, Any]], low: str, path: Path) -> bool:
    """Fig. 4 of the paper for one low level; False when no planar_move run with it exists."""
    logs = {
        split_label(lab)[0]: r["log"]
        for lab, r in runs.items()
        if r["log"] is not None and split_label(lab)[1] == low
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
        high, low = split_label(lab)
        a = log.arrays
        for j, ee in enumerate(ees):
            kw = {
                "color": HIGH_COLORS[high],
                "ls": LOW_STYLES[low],
                "lw": 1.2,
                "label": run_label(lab),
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
        high, low = split_label(lab)
        rel = log.arrays["cup_rel"]
        t = log.arrays["t"]
        kw = {"color": HIGH_COLORS[high], "ls": LOW_STYLES[low], "lw": 1.2, "label": run_label(lab)}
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


def to_world(p: np.ndarray, psi: float, base: np.ndarray) -> np.ndarray:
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
        W = [(to_world(p0, psi, base), to_world(p1, psi, base)) for p0, p1 in segs]
        comw = to_world(com, psi, base)
        if planar:
            ax = fig.add_subplot(1, len(idx), i + 1)
            for p0, p1 in W:
                ax.plot([p0[0], p1[0]], [p0[2], p1[2]], color="0.25", lw=2.5)
            ax.add_patch(plt.Circle((base[0], base[2]), R, fill=False, color="0.2", lw=1.5))
            ax.plot(comw[0], comw[2], "o", color="tab:blue", ms=8, label="COM")
            ax.plot([base[0], comw[0]], [base[2], comw[2]], color="tab:blue", lw=0.8, ls=":")
            for p in ees.values():
                pw = to_world(p, psi, base)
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
                pw = np.array([to_world(p, psi, base) for p in pts])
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
        f"{meta['experiment']} with {run_label(meta['high'] + '-' + meta['low'])}: "
        "blue dot COM, red line tray, brown square cup (drawn from the kinematics)"
        + (f"; FELL at {meta['fell_at_s']:.2f} s" if meta.get("fell") else ""),
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True
