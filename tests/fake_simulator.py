"""A stand-in for ``wip_sim_bridge.sim.simulator.Simulator``: a double integrator per joint behind
the same API, so the stepping (``test_sim_stepping``) and ``sim_node`` (``test_sim_node``) are
tested independent of MuJoCo."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
from wip_sim_bridge.sim.faults import BalanceModel, Divergence, SimulationDivergedError

JOINTS = ("JLWheel", "JRWheel", "JWaist")
PERIOD_NS = 10_000_000  # control_period 0.01 s
SUBSTEPS = 10  # physics_dt 0.001 s


class FakeSimulator:
    """Double integrator per joint behind the Simulator API."""

    actuated_joint_names = JOINTS
    n_wheels = 2
    effort_limits = np.array([10.0, 10.0, 5.0])
    urdf_text = '<robot name="fake"><link name="base_link"/></robot>'

    def __init__(self, physics_dt: float = 0.001) -> None:
        self.physics_dt = physics_dt
        self._steps = 0
        self.q = np.zeros(3)
        self.v = np.zeros(3)
        self.effort = np.zeros(3)
        self.applied: list[np.ndarray] = []
        self.step_calls: list[int] = []
        self.clamp_count = 0
        self.pitch = 0.0
        self.nan_state = False
        self.nan_odom = False
        self.diverge_at_step: int | None = None  # physics step whose integration diverges
        self.pushes: list[tuple] = []

    @property
    def time_s(self) -> float:
        return self._steps * self.physics_dt

    def apply_effort(self, effort: np.ndarray) -> int:
        effort = np.asarray(effort, dtype=float)
        if effort.shape != (3,) or not np.all(np.isfinite(effort)):
            raise ValueError("bad effort")
        clipped = np.clip(effort, -self.effort_limits, self.effort_limits)
        n = int(np.count_nonzero(clipped != effort))
        self.clamp_count += n
        self.effort = clipped
        self.applied.append(clipped.copy())
        return n

    def step(self, n_steps: int = 1) -> None:
        self.step_calls.append(n_steps)
        if self.diverge_at_step is not None and self._steps + n_steps > self.diverge_at_step:
            t_bad = self.diverge_at_step * self.physics_dt
            raise SimulationDivergedError(
                Divergence(t_bad, self.time_s, "mjWARN_BADQACC", 2, JOINTS[2], "huge QACC")
            )
        for _ in range(n_steps):
            self.v = self.v + self.effort * self.physics_dt
            self.q = self.q + self.v * self.physics_dt
            self._steps += 1

    def read_sensors(self) -> SimpleNamespace:
        q = self.q.copy()
        if self.nan_state:
            q[0] = math.nan
        return SimpleNamespace(
            time_s=self.time_s,
            joint_names=JOINTS,
            joint_positions=q,
            joint_velocities=self.v.copy(),
            joint_efforts=self.effort.copy(),
            imu_orientation_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
            imu_angular_velocity=np.zeros(3),
            imu_linear_acceleration=np.array([0.0, 0.0, 9.81]),
            odom_position=np.array([self.q[0], 0.0, 0.27]),
            odom_orientation_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
            odom_linear_velocity=np.full(3, math.nan if self.nan_odom else 0.0),
            odom_angular_velocity=np.zeros(3),
        )

    def apply_external_force(self, body: str, force_in_world, duration_s: float) -> None:
        self.pushes.append((self._steps, body, list(force_in_world), duration_s))

    def base_pitch(self) -> float:
        return self.pitch

    def bias_torques(self) -> np.ndarray:
        return np.zeros(3)

    def balance_model(self) -> BalanceModel:
        return BalanceModel(150.0, 0.5, 0.0, 90.0, 13.0, 9.0, 0.2, 0.275, 0.7, np.ones(1), 9.81)

    def fallen(self, pitch_limit_rad: float) -> bool:
        return abs(self.pitch) > pitch_limit_rad
