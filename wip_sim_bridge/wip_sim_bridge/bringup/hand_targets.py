"""Hand targets and their errors from the sensor messages (ROS-free apart from the message
factory): what bringup sends the wbc and what its monitor measures."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from wip_sim_bridge.bringup.scenario import (
    Scenario,
    end_effector_of,
    hand_target_pose,
    initial_hand_poses,
)

FRAME0_ID = "frame0"
"""Frame id of hand targets given in the controller's frame 0 (wbc_node ``frame0_id``)."""


class HandErrorMeter:
    """End-effector position errors |p - p_target| in frame 0 from the sensor messages.

    Targets: every hand's initial pose (what the wbc latches), moved by the scenario's hand
    events once their time has come.  The pose comes from the joint encoders and the IMU
    (:class:`wip_wbc.estimator.StateEstimator`, whose frame-0 kinematics need no history) and
    the full-body model.  ROS-free; builds the model and the simulator's initial state once.
    """

    def __init__(self, sc: Scenario) -> None:
        """Prepare the model and the initial hand poses of scenario ``sc``."""
        from wip_wbc.estimator import StateEstimator
        from wip_wbc.model import FullBodyModel

        self.sc = sc
        self.model = FullBodyModel.load(sc.robot)
        self._data = self.model.create_data()
        self._est = StateEstimator.for_model(self.model)
        self.targets = initial_hand_poses(sc)
        self._events = [
            (round(ev.time_s * 1e9), end_effector_of(sc.robot, ev.hand), ev)
            for ev in sc.hand_targets
        ]
        self._initial = {k: v.copy() for k, v in self.targets.items()}

    @property
    def initial_poses(self) -> dict[str, Any]:
        """4x4 frame-0 pose of every end effector at the initial state."""
        return self._initial

    def measure(
        self,
        stamp_ns: int,
        joint_names: Sequence[str],
        positions: Sequence[float],
        velocities: Sequence[float],
        imu_wxyz: Sequence[float],
        imu_angular_velocity: Sequence[float],
    ) -> dict[str, float]:
        """Errors [m] per end effector at the state stamped ``stamp_ns``."""
        while self._events and self._events[0][0] <= stamp_ns:
            _, ee, ev = self._events.pop(0)
            self.targets[ee] = hand_target_pose(self.sc, ev, self._initial)
        state = self._est.update(
            stamp_ns * 1e-9,
            list(joint_names),
            list(positions),
            list(velocities),
            list(imu_wxyz),
            list(imu_angular_velocity),
        ).state
        terms = self.model.compute(self._data, state)
        return {
            ee: float(math.dist(terms.frames[ee].pose_in_frame0[:3, 3], self.targets[ee][:3, 3]))
            for ee in self.model.end_effectors
        }


def hand_target_message_factory(sc: Scenario, initial: dict[str, Any] | None = None) -> Any:
    """``(target, stamp_ns) -> PoseStamped`` in the wbc's frame 0 (``FRAME0_ID``); ``initial``:
    the initial hand poses (computed when not given)."""
    from wip_msgs_py.geometry import se3_to_position_quat
    from wip_msgs_py.values import PoseValue

    from wip_msgs_py import conversions as cv

    initial = initial if initial is not None else initial_hand_poses(sc)

    def make(target: Any, stamp_ns: int) -> Any:
        position, wxyz = se3_to_position_quat(hand_target_pose(sc, target, initial))
        return cv.pose_to_msg(PoseValue(stamp_ns, FRAME0_ID, position, wxyz))

    return make
