"""MCAP bag tools: record, play, info, reindex -- rosbag2-compatible, without rosbag2.

ROS-free API (importing this package does not import rclpy)::

    from wip_msgs_py.bag import BagWriter, BagReader, read_info, iter_messages, rebuild_metadata

    with BagWriter("run1") as w:                     # run1/run1_0.mcap + run1/metadata.yaml
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState", [qos_profile()])
        w.write("/joint_states", cdr_bytes, log_time_ns)
    for m in iter_messages("run1", ["/joint_states"]):  # BagMessage(topic, type, times, data)
        ...

With rclpy: :func:`wip_msgs_py.bag.rosglue.iter_deserialized` yields ``(topic, stamp_ns, msg)``
with generated message classes (replay as regression); :mod:`.record` and :mod:`.play` are the
nodes behind ``bag record`` / ``bag play``; :mod:`.cli` is the command line.
"""

from .metadata import BagMetadata, TopicMetadata, qos_profile, read_metadata, write_metadata
from .reader import BagInfo, BagMessage, BagReader, iter_messages, read_info, rebuild_metadata
from .schemas import message_definition
from .writer import BagWriter, default_bag_name

__all__ = [
    "BagInfo",
    "BagMessage",
    "BagMetadata",
    "BagReader",
    "BagWriter",
    "TopicMetadata",
    "default_bag_name",
    "iter_messages",
    "message_definition",
    "qos_profile",
    "read_info",
    "read_metadata",
    "rebuild_metadata",
    "write_metadata",
]
