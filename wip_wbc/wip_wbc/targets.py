"""Limits on the hand targets the whole-body controller is given: how far and how fast a target
may pull the hand (ROS-free).

The RES-CLF-QP (eqs. 20, 28) tracks any target it is given with the task dynamics of eq. (16):
a target 5 m away asks for ``kp e`` = 500 m/s^2 of hand acceleration.  No torque within the
limits gives that; the strict QP is infeasible, the relaxed QP of section V (balance hard) runs
out of iterations on such a demand, and the safe output saturates the joints: the robot falls.
And a hand stretched to the edge of its reach brings the arm's Jacobian to a singularity, where
the pseudo-inverse of ``J_aug`` (eq. 17) asks for unbounded joint accelerations.  So a target
passes through :class:`HandTargetFilter` before it becomes the controller's reference:

1. **how far** - its position may be at most ``max_offset_m`` (frame 0) from the hand's nominal
   position, the pose the controller latches on its first tick; a target beyond is moved onto
   that ball, along the line from the nominal position (its orientation is kept);
2. **how fast** - a target more than ``max_step_m`` from the current reference is approached at
   ``max_speed_m_s``: the reference's position moves along the straight line to it, its
   orientation is the target's at once.  A nearer target is handed over at once, unchanged.

A target inside both limits reaches the controller as the very array it came as, in the tick it
came in: reachable targets change nothing.  Every limited target is reported once
(:class:`TargetLimitation`).  The limits are stated in ``config/wbc.yaml`` (``target_*``,
:class:`wip_wbc.config.WbcConfig`); the measurements behind their values are in
``docs/time_and_stamps.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wip_wbc.config import WbcConfig

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TargetLimits:
    """How far and how fast a hand target may pull the hand (module docstring).

    Attributes:
        max_offset_m: largest distance of a target position from the hand's nominal position,
            frame 0 [m].
        max_step_m: largest jump of the reference's position to a new target [m].
        max_speed_m_s: speed at which the reference approaches a farther target [m/s].
    """

    max_offset_m: float
    max_step_m: float
    max_speed_m_s: float

    def __post_init__(self) -> None:
        """Reject non-positive limits."""
        for name in ("max_offset_m", "max_step_m", "max_speed_m_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"target_{name} must be finite and > 0, got {value}")

    @classmethod
    def from_config(cls, config: WbcConfig) -> TargetLimits:
        """The ``target_*`` fields of a controller configuration."""
        return cls(
            config.target_max_offset_m, config.target_max_step_m, config.target_max_speed_m_s
        )


@dataclass(frozen=True)
class TargetLimitation:
    """How one requested target was limited.

    Attributes:
        ee: end effector.
        requested_offset_m: distance of the requested position from the nominal one [m].
        admitted_offset_m: distance of the admitted position from the nominal one [m].
        step_m: distance of the admitted position from the reference when it came [m].
        moved: the position was moved onto the ``max_offset_m`` ball.
        ramped: the reference approaches it at ``max_speed_m_s``.
        limits: the limits applied.
    """

    ee: str
    requested_offset_m: float
    admitted_offset_m: float
    step_m: float
    moved: bool
    ramped: bool
    limits: TargetLimits

    @property
    def message(self) -> str:
        """The one log line of this target."""
        parts = []
        if self.moved:
            parts.append(
                f"{self.requested_offset_m:.3f} m from the hand's nominal position, beyond "
                f"target_max_offset_m {self.limits.max_offset_m} m: moved to "
                f"{self.admitted_offset_m:.3f} m from it"
            )
        if self.ramped:
            parts.append(
                f"{self.step_m:.3f} m from the current reference, beyond target_max_step_m "
                f"{self.limits.max_step_m} m: approached at target_max_speed_m_s "
                f"{self.limits.max_speed_m_s} m/s"
            )
        return f"{self.ee} target limited: " + "; ".join(parts)


@dataclass
class _Ramp:
    """The reference moving from ``start`` to the position of ``goal`` from time ``t0_s``."""

    start: FloatArray
    goal: FloatArray
    t0_s: float


class HandTargetFilter:
    """Turns requested hand targets into the references the controller gets (module docstring).

    Use: :meth:`latch` the nominal poses before the first tick (the poses the controller
    latches: ``FullBodyModel.end_effector_poses`` at the first state), :meth:`request` each new
    target, and give the controller :meth:`references` every tick (in its observation's
    ``hand_targets``; an empty dict while nothing changes).
    """

    def __init__(self, limits: TargetLimits) -> None:
        """A filter applying ``limits``."""
        self.limits = limits
        self._nominal: dict[str, FloatArray] = {}
        self._reference: dict[str, FloatArray] = {}
        self._handover: dict[str, FloatArray] = {}
        self._ramps: dict[str, _Ramp] = {}
        self.current: dict[str, TargetLimitation | None] = {}
        """Per end effector, the limitation of its current target (None: not limited)."""
        self.limited_count = 0
        """Targets limited since the start."""

    @property
    def latched(self) -> bool:
        """The nominal poses are known."""
        return bool(self._nominal)

    def latch(self, poses: Mapping[str, FloatArray]) -> None:
        """Set every end effector's nominal pose (4x4 in frame 0), also its reference."""
        self._nominal = {ee: np.array(T, dtype=float) for ee, T in poses.items()}
        self._reference = {ee: T.copy() for ee, T in self._nominal.items()}
        self.current = dict.fromkeys(self._nominal)

    def nominal(self, ee: str) -> FloatArray:
        """Nominal 4x4 pose of ``ee`` in frame 0 (KeyError before :meth:`latch`)."""
        return self._nominal[ee]

    def request(self, ee: str, target: FloatArray, t_s: float) -> TargetLimitation | None:
        """Take a new target of ``ee`` (4x4 in frame 0) at time ``t_s`` [s]; return how it was
        limited, or None when it is handed over unchanged.

        Raises:
            KeyError: ``ee`` is not an end effector, or nothing was latched yet.
            ValueError: the target is not a finite 4x4 pose.
        """
        T = np.asarray(target, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"target of {ee} must be a finite 4x4 pose, got {T.shape}")
        center = self._nominal[ee][:3, 3]
        reference = self._current_position(ee, t_s)
        offset = T[:3, 3] - center
        requested = float(np.linalg.norm(offset))
        moved = requested > self.limits.max_offset_m
        if moved:
            T = T.copy()
            T[:3, 3] = center + offset * (self.limits.max_offset_m / requested)
        step = float(np.linalg.norm(T[:3, 3] - reference))
        ramped = step > self.limits.max_step_m
        self._ramps.pop(ee, None)
        self._handover.pop(ee, None)
        if ramped:
            self._ramps[ee] = _Ramp(reference, T, t_s)
        else:
            self._handover[ee] = T
        limitation = None
        if moved or ramped:
            admitted = min(requested, self.limits.max_offset_m)
            limitation = TargetLimitation(ee, requested, admitted, step, moved, ramped, self.limits)
            self.limited_count += 1
        self.current[ee] = limitation
        return limitation

    def _current_position(self, ee: str, t_s: float) -> FloatArray:
        """Position of the reference of ``ee`` at ``t_s`` (mid-ramp, or the last handed over)."""
        ramp = self._ramps.get(ee)
        if ramp is None:
            pending = self._handover.get(ee)
            return (pending if pending is not None else self._reference[ee])[:3, 3].copy()
        return self._ramp_position(ramp, t_s)[0]

    def _ramp_position(self, ramp: _Ramp, t_s: float) -> tuple[FloatArray, bool]:
        """(position of the ramp's reference at ``t_s``, whether it has arrived)."""
        delta = ramp.goal[:3, 3] - ramp.start
        distance = float(np.linalg.norm(delta))
        travelled = self.limits.max_speed_m_s * max(0.0, t_s - ramp.t0_s)
        if travelled >= distance:
            return ramp.goal[:3, 3].copy(), True
        return ramp.start + delta * (travelled / distance), False

    def references(self, t_s: float) -> dict[str, FloatArray]:
        """The references that change at time ``t_s`` [s]: each new target handed over at once
        (the array it was requested as when not limited), and each moving reference."""
        out = self._handover
        self._handover = {}
        for ee, ramp in list(self._ramps.items()):
            position, arrived = self._ramp_position(ramp, t_s)
            if arrived:
                out[ee] = ramp.goal
                del self._ramps[ee]
            else:
                T = ramp.goal.copy()
                T[:3, 3] = position
                out[ee] = T
        self._reference.update(out)
        return out
