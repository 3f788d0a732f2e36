"""Stand-in low level for transport tests and benchmarks: answers every ``/joint_states``.

Each state stamped ``t`` is answered with one ``/wbc/effort_command`` stamped ``t``: a PD law
holding every actuated body joint at its first measured position (``kp``, ``kd``; the wheels get
zero), so the sim's lockstep loop closes without the whole-body controller.  ``work_us`` spins
the CPU that long per answer (a stand-in for controller work).  It does not balance the robot;
it exercises the sim's stepping, watchdogs and determinism over DDS.  A state stamp that was
already answered is not answered again (the sim re-publishes its initial state while waiting).
Like ``wbc_node`` it takes ``/joint_states`` and publishes the command serialized
(:mod:`wip_msgs_py.cdr`), so the transport it measures is the stack's.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from wip_msgs_py.cdr import JointStateEncoder, decode_joint_state
from wip_msgs_py.node_cli import node_arg_parser, parameters_epilog, user_args
from wip_msgs_py.qos import qos_for, stream_overriding_options
from wip_msgs_py.sync_ros import run_node
from wip_msgs_py.validation import InvalidInputError

from wip_msgs_py import names

WHEELS = ("JLWheel", "JRWheel")

PARAMETERS: dict[str, tuple[object, str]] = {
    "kp": (200.0, "PD stiffness on the body joints [N m / rad]"),
    "kd": (20.0, "PD damping on the body joints [N m s / rad]"),
    "work_us": (0, "busy CPU time per answer [us] (controller stand-in)"),
    "joints": (
        ["*"],
        "joints to command: ['*'] = every joint of /joint_states that is not a wheel "
        "and the two wheels (zero)",
    ),
}


class ResponderNode(Node):
    """See the module docstring."""

    def __init__(self, **node_kwargs: object) -> None:
        """``node_kwargs`` go to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``)."""
        super().__init__(names.RESPONDER_NODE, **node_kwargs)
        p = {k: self.declare_parameter(k, d).value for k, (d, _) in PARAMETERS.items()}
        self._kp, self._kd = float(p["kp"]), float(p["kd"])
        self._work_s = int(p["work_us"]) * 1e-6
        self._joints = list(p["joints"])
        self._hold = np.zeros(0)  # first measured positions, set with the encoder
        self._encoder: JointStateEncoder | None = None
        self._last_stamp: int | None = None
        self.answered = 0
        self._pub = self.create_publisher(
            JointState, names.EFFORT_COMMAND, qos_for(names.EFFORT_COMMAND)
        )
        self.create_subscription(
            JointState,
            names.JOINT_STATES,
            self._on_state,
            qos_for(names.JOINT_STATES),
            raw=True,
            qos_overriding_options=stream_overriding_options(names.JOINT_STATES),
        )

    def _on_state(self, data: bytes) -> None:
        try:
            state = decode_joint_state(data)
        except InvalidInputError as exc:
            self.get_logger().warning(f"rejected joint state: {exc}")
            return
        stamp = state.stamp_ns
        if self._last_stamp is not None and stamp <= self._last_stamp:
            return
        self._last_stamp = stamp
        if self._encoder is None:
            joints = list(state.names) if self._joints == ["*"] else self._joints
            index = {n: i for i, n in enumerate(state.names)}
            self._idx = np.array([index[n] for n in joints])
            self._body = np.array([n not in WHEELS for n in joints], dtype=float)
            self._hold = state.position[self._idx]
            self._encoder = JointStateEncoder(joints, "", ("effort",))
        q = state.position[self._idx]
        v = state.velocity[self._idx]
        effort = self._body * (self._kp * (self._hold - q) - self._kd * v)
        if self._work_s > 0:
            end = time.perf_counter() + self._work_s
            while time.perf_counter() < end:
                pass
        self._pub.publish(self._encoder.encode(stamp, effort))
        self.answered += 1


def _parse_cli(argv: list[str]) -> argparse.Namespace:
    parser = node_arg_parser("responder_node", __doc__, parameters_epilog(PARAMETERS))
    return parser.parse_args(argv[1:])


def main(args: list[str] | None = None) -> None:
    """Run the responder until SIGINT / SIGTERM."""
    _parse_cli(user_args(args))
    run_node(ResponderNode, args)


if __name__ == "__main__":
    main()
