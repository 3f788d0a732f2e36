"""The report's Markdown: the summary table of every run, the comparison with the paper's
experiments, the one-parameter-set check, the tuning section and the provenance line."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from wip_sim_bridge.experiments.metrics import PSI_DOT_EXIT, THETA_DOT_EXIT, X_DOT_EXIT, settle_time
from wip_sim_bridge.experiments.report.runs import NAMES, label_rate_hz, split_label


def _read_json(path: Path) -> Any:
    """The JSON document in ``path``; None when the file is not there (the step did not run)."""
    return json.loads(path.read_text()) if path.is_file() else None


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


def _rate(m: dict[str, Any] | None, label: str) -> str:
    period = (m or {}).get("control_period_s")
    if period:
        return f"{round(1.0 / period)} Hz"
    rate = label_rate_hz(label)
    return f"{rate} Hz" if rate is not None else "–"


def summary_table(runs: dict[str, dict[str, dict[str, Any]]]) -> str:
    """Markdown table of every run."""
    head = ["experiment", "high", "low", "rate"] + [str(c[1]) for c in COLUMNS] + ["failed checks"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for exp in sorted(runs):
        for lab in sorted(runs[exp]):
            r = runs[exp][lab]
            high, low = split_label(lab)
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
            rate = _rate(m, lab)
            lines.append(
                f"| {exp} | {NAMES[high]} | {NAMES[low]} | {rate} | " + " | ".join(cells) + " |"
            )
    return "\n".join(lines)


RATE_COLUMNS = [
    ("success", "pass", "{}"),
    ("final_position_error_m", "goal err [cm]", "{:.2f}", 100.0),
    ("reach_final_error_m", "reach err [cm]", "{:.2f}", 100.0),
    ("ee_pos_max_dev_m", "EE pos dev [cm]", "{:.2f}", 100.0),
    ("ee_rot_max_dev_rad", "EE rot dev [mrad]", "{:.1f}", 1000.0),
    ("theta_rms_rad", "θ rms [mrad]", "{:.1f}", 1000.0),
    ("clf_satisfied_ratio", "CLF ok", "{:.3f}"),
    ("wbc_tick_us_median", "wbc tick [µs]", "{:.0f}"),
]


def rates_section(runs: dict[str, dict[str, dict[str, Any]]]) -> str:
    """Each run beside the same run at the other control rates (``a / b`` cells, in the order
    of the header's rates); empty when every run has one rate."""
    pairs = []
    for exp in sorted(runs):
        for lab in sorted(runs[exp]):
            if "@" in lab:
                continue
            others = sorted(
                (o for o in runs[exp] if o.startswith(lab + "@")),
                key=lambda o: label_rate_hz(o) or 0,
            )
            if others:
                pairs.append((exp, lab, [lab, *others]))
    if not pairs:
        return ""
    rates = [_rate(runs[pairs[0][0]][o]["metrics"], o) for o in pairs[0][2]]
    head = ["experiment", "high", "low"] + [f"{c[1]} ({' / '.join(rates)})" for c in RATE_COLUMNS]
    lines = [
        "## The same runs at each control rate",
        "",
        "The whole-body controller (and the simulator's control period) at each rate, the high "
        "levels at their own periods; each cell reads " + " / ".join(rates) + ".",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for exp, lab, labels in pairs:
        high, low = split_label(lab)
        cells = []
        for col in RATE_COLUMNS:
            vals = []
            for o in labels:
                m = runs[exp][o]["metrics"]
                vals.append("CRASHED" if m is None else _cell(m, col))
            cells.append(" / ".join(vals))
        lines.append(f"| {exp} | {NAMES[high]} | {NAMES[low]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def push_section(output: Path) -> str:
    """The push-recovery bisections (``push_recovery.json``), if they ran."""
    data = _read_json(output / "push_recovery.json")
    if data is None:
        return ""
    rows = data["rows"]
    rates = sorted({r["rate_hz"] for r in rows})
    lines = [
        "## Largest push recovered",
        "",
        f"A {data['force_duration_s']:g} s forward push on the torso of the robot standing with "
        "its hands held, the low level alone (no high level: balance reference θ = 0); "
        f"recovered: no fall and both hands back within 1 cm {data['seconds']:g} s after the "
        "push starts. "
        f"Largest force by bisection ({data['iterations']} steps between 0 and 2000 N), at each "
        "control rate.",
        "",
        "| robot | low level | " + " | ".join(f"{r} Hz [N]" for r in rates) + " |",
        "|" + "---|" * (2 + len(rates)),
    ]
    for robot, low in sorted({(r["robot"], r["low"]) for r in rows}):
        cells = []
        for rate in rates:
            row = next(
                (r for r in rows if (r["robot"], r["low"], r["rate_hz"]) == (robot, low, rate)),
                None,
            )
            if row is None:
                cells.append("–")
            elif row["error"]:
                cells.append("CRASHED")
            elif row["max_push_n"] is None or math.isnan(row["max_push_n"]):
                cells.append("none (falls unpushed)")
            else:
                cells.append(f"{row['max_push_n']:.0f}")
        lines.append(f"| {robot} | {NAMES.get(low, low)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def experiments_section(runs: dict[str, dict[str, dict[str, Any]]]) -> str:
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


def tuning_section(output: Path) -> str:
    """The weighted-QP tuning on its experiment (``weighted_qp_tuning.json``), if it ran."""
    tun = _read_json(output / "weighted_qp_tuning.json")
    if tun is None:
        return "## Weighted-QP tuning\n\nNot run: the weighted QP used `wbc.yaml`'s weights."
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


def parameter_section(runs: dict[str, dict[str, dict[str, Any]]]) -> str:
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


def provenance_line(output: Path) -> str:
    p = _read_json(output / "provenance.json")
    if p is None:
        return "Provenance: not recorded."
    warn = (
        " **WARNING: sources changed while the runs ran; rerun.**"
        if p.get("sources_changed_during_runs")
        else ""
    )
    return (
        f"Provenance: sources + config SHA-1 `{p['sources_sha1'][:12]}` ({p['files']} files, "
        f"newest {p['newest_file']}), runs finished {p['runs_finished']}.{warn}"
    )


def fmt_s(v: float) -> str:
    return "never" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f} s"
