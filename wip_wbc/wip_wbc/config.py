"""Parameters of the whole-body controllers, loaded from ``config/wbc.yaml``.

The YAML file is a ROS 2 parameter file (``/**/wip_wbc: ros__parameters: ...``); nested keys become
dotted parameter names in the node, and :meth:`WbcConfig.from_parameters` reads either form.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from wip_msgs_py import names

CONTROLLER_TYPES = ("res_clf_qp", "weighted_qp", "pseudo_inverse")
TICK_BACKENDS = ("compiled", "reference")
"""``WbcConfig.backend``: the compiled tick (``wip_wbc.compiled``) or the Python reference."""


def flatten_parameters(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten_parameters(v, key + "."))
        else:
            out[key] = v
    return out


@dataclass
class WbcConfig:
    """Whole-body controller parameters (SI units).

    Attributes:
        controller: ``res_clf_qp`` | ``weighted_qp`` | ``pseudo_inverse``.
        backend: ``compiled`` (the tick in C++, :mod:`wip_wbc.compiled`) | ``reference`` (the
            Python controllers of :mod:`wip_wbc.controllers`, same numbers to 1e-9).
        control_period_s: control period [s].
        gains: per task kind (``balance``, ``position``, ``orientation``, ``posture``) or task
            name, ``[kp, kd]`` of eq. (16).
        clf_q: per task kind or name, ``[q_e, q_e_dot]``: Q = diag(q_e I, q_e_dot I) of eq. (24).
        epsilon: RES-CLF scaling (eq. 27 rate divided by epsilon).
        relaxation_priority: manipulation tasks that may be relaxed (section V), highest
            priority first; the balance task is never relaxed.
        relaxation_penalty: slack penalty of the highest-priority relaxed task.
        relaxation_penalty_ratio: penalty ratio between consecutive priorities (< 1); the
            null-space posture comes after the last manipulation task.
        torque_limit_scale: multiplies the model's effort limits (1 = the description's).
        weights: weighted-QP cost weights, per task name or kind, plus ``speed`` and
            ``regularization``.
        pinv_damping: damping added to J J^T before inversion (0 = exact pseudo-inverse).
        qp_eps_abs: proxsuite absolute tolerance.
        qp_max_iter, qp_max_iter_in: proxsuite's outer and inner iteration limits; they bound a
            tick's solve time when a QP is infeasible but not detected as such.
        target_max_offset_m, target_max_step_m, target_max_speed_m_s: how far a hand target
            may be from the hand's nominal position [m], how far the reference may jump to a new
            target [m] and how fast it approaches a farther one [m/s]
            (:mod:`wip_wbc.targets`).
    """

    controller: str = "res_clf_qp"
    backend: str = "compiled"
    control_period_s: float = 0.002
    gains: dict[str, list[float]] = field(
        default_factory=lambda: {
            "balance": [100.0, 20.0],
            "position": [100.0, 20.0],
            "orientation": [100.0, 20.0],
            "posture": [25.0, 10.0],
        }
    )
    clf_q: dict[str, list[float]] = field(
        default_factory=lambda: {
            "balance": [1.0, 1.0],
            "position": [1.0, 1.0],
            "orientation": [1.0, 1.0],
        }
    )
    epsilon: float = 0.05
    relaxation_priority: list[str] = field(
        default_factory=lambda: [
            "right_hand_position",
            "left_hand_position",
            "hand_position",
            "right_hand_orientation",
            "left_hand_orientation",
            "hand_orientation",
        ]
    )
    relaxation_penalty: float = 1.0e4
    relaxation_penalty_ratio: float = 1.0e-1
    torque_limit_scale: float = 1.0
    weights: dict[str, float] = field(
        default_factory=lambda: {
            "balance": 1000.0,
            "right_hand_position": 100.0,
            "left_hand_position": 100.0,
            "right_hand_orientation": 10.0,
            "left_hand_orientation": 10.0,
            "position": 100.0,
            "orientation": 10.0,
            "posture": 1.0,
            "speed": 0.1,
            "regularization": 1.0e-3,
        }
    )
    pinv_damping: float = 0.0
    qp_eps_abs: float = 1.0e-9
    qp_max_iter: int = 50
    qp_max_iter_in: int = 50
    target_max_offset_m: float = 0.12
    target_max_step_m: float = 0.11
    target_max_speed_m_s: float = 0.25

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLER_TYPES:
            raise ValueError(f"controller must be one of {CONTROLLER_TYPES}, got {self.controller}")
        if self.backend not in TICK_BACKENDS:
            raise ValueError(f"backend must be one of {TICK_BACKENDS}, got {self.backend!r}")
        if self.control_period_s <= 0.0:
            raise ValueError(f"control_period_s must be > 0, got {self.control_period_s}")
        if not 0.0 < self.epsilon <= 1.0:
            raise ValueError(f"epsilon must be in (0, 1], got {self.epsilon}")
        for name in ("qp_max_iter", "qp_max_iter_in"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")

    def gain(self, name: str, kind: str) -> tuple[float, float]:
        """``(kp, kd)`` for task ``name`` (falls back to its kind)."""
        kp, kd = self.gains.get(name, self.gains[kind])
        return float(kp), float(kd)

    def q_of(self, name: str, kind: str) -> list[float]:
        """CLF weights ``[q_e, q_e_dot]`` for task ``name`` (falls back to its kind)."""
        return [float(v) for v in self.clf_q.get(name, self.clf_q[kind])]

    def weight(self, name: str, kind: str) -> float:
        """Weighted-QP weight of task ``name`` (falls back to its kind)."""
        return float(self.weights.get(name, self.weights[kind]))

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any]) -> WbcConfig:
        """Build from a (nested or dotted) parameter mapping; unknown keys raise ValueError."""
        flat = flatten_parameters(params)
        known = {f.name for f in fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, value in flat.items():
            head, _, tail = key.partition(".")
            if head not in known:
                raise ValueError(f"unknown wbc parameter {key!r}")
            if tail:
                kwargs.setdefault(head, dict(getattr(cls(), head)))[tail] = value
            else:
                kwargs[head] = value
        return cls(**kwargs)

    @classmethod
    def from_yaml(cls, path: str | Path, node: str = names.WBC_NODE) -> WbcConfig:
        """Read the section of ``node`` (:func:`wip_msgs_py.names.params_file_keys`) of a ROS 2
        parameter file.

        Keys that are not fields of this class (node-only parameters such as the robot name or
        the stale-state timeout) are ignored here; the node reads them itself.
        """
        data = yaml.safe_load(Path(path).read_text())
        key = next((k for k in names.params_file_keys(node) if k in data), None)
        if key is None:
            raise KeyError(f"{path}: no '{names.params_file_key(node)}: ros__parameters' section")
        params = flatten_parameters(dict(data[key]["ros__parameters"]))
        known = {f.name for f in fields(cls)}
        return cls.from_parameters({k: v for k, v in params.items() if k.split(".")[0] in known})
