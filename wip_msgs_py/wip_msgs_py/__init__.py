"""wip_msgs_py: the shared vocabulary of the WIP stack.

ROS-free (import from cores, tools and tests without rclpy):

- :mod:`~wip_msgs_py.names`: topic, frame, virtual-joint, node and diagnostic names;
- :mod:`~wip_msgs_py.validation`: typed input errors and :class:`NamedArrays`;
- :mod:`~wip_msgs_py.values`: typed values (IMU, odometry, pose, balance command, com state,
  plan);
- :mod:`~wip_msgs_py.geometry`: quaternions (w, x, y, z) and SE(3);
- :mod:`~wip_msgs_py.simtime`: sim time in integer nanoseconds;
- :mod:`~wip_msgs_py.sync`: the stamp-keyed input buffer for lockstep;
- :mod:`~wip_msgs_py.cdr`: the serialized (CDR) form of JointState and Imu, encoded and decoded
  without message objects (the control-rate topics);
- :mod:`~wip_msgs_py.paths`, :mod:`~wip_msgs_py.state`: config lookup, paper-coordinate state.

Message side (import rclpy / message packages):

- :mod:`~wip_msgs_py.qos`: QoS profiles and the topic -> (type, QoS) table;
- :mod:`~wip_msgs_py.conversions`: messages <-> typed values, validated;
- :mod:`~wip_msgs_py.diagnostics`: ``/diagnostics`` builders, one-log-line-per-burst limiter;
- :mod:`~wip_msgs_py.sync_ros`: subscription -> stamp buffer glue, ``spin_until``.
"""
