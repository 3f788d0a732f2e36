"""The runs of an experiments directory, and how the report names them."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from wip_sim_bridge.experiments.runner import RunLog

HIGH_COLORS = {"tvlqr": "tab:green", "mpc": "tab:blue"}
LOW_STYLES = {"res_clf_qp": "-", "weighted_qp": "--"}
NAMES = {
    "tvlqr": "TVLQR",
    "mpc": "MPC [8]",
    "res_clf_qp": "RES-CLF-QP",
    "weighted_qp": "weighted QP [8]",
}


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


def run_label(label: str) -> str:
    high, low = split_label(label)
    rate = label_rate_hz(label)
    at = f" at {rate} Hz" if rate is not None else ""
    return f"{NAMES.get(high, high)} + {NAMES.get(low, low)}{at}"


def split_label(label: str) -> tuple[str, str]:
    """(high, low) of a run label ``<high>-<low>[@<rate>hz]``."""
    high, low = label.split("@", 1)[0].split("-", 1)
    return high, low


def label_rate_hz(label: str) -> int | None:
    """The control rate of a label's ``@<rate>hz`` suffix; None: the scenario's own rate."""
    if "@" not in label:
        return None
    return int(label.split("@", 1)[1].removesuffix("hz"))


def at_own_rate(runs: dict[str, dict[str, dict[str, Any]]]) -> dict[str, dict[str, dict[str, Any]]]:
    """The runs at their scenario's own control rate (the figures and the paper's sections)."""
    return {
        exp: {lab: r for lab, r in labs.items() if "@" not in lab} for exp, labs in runs.items()
    }
