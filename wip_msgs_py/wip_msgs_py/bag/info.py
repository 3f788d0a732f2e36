"""``bag info``: human-readable summary of a bag (ROS-free)."""

from __future__ import annotations

import datetime

from .reader import BagInfo


def _seconds(t_ns: int) -> str:
    """``t_ns`` [ns] as exact decimal seconds (a float would round the nanoseconds off)."""
    s, ns = divmod(int(t_ns), 1_000_000_000)
    return f"{s}.{ns:09d}"


def _stamp(t_ns: int) -> str:
    if t_ns == 0:
        return "0"
    dt = datetime.datetime.fromtimestamp(t_ns // 1_000_000_000, tz=datetime.UTC)
    return f"{dt.strftime('%b %d %Y %H:%M:%S')}.{t_ns % 1_000_000_000:09d} UTC ({_seconds(t_ns)})"


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024
    return f"{n} B"  # pragma: no cover


def format_info(info: BagInfo) -> str:
    """The text ``bag info`` prints: files, ROS distro, compression, duration, start, end,
    per-topic type and count.

    ``Compression`` is rosbag2's (``compression_format`` and ``compression_mode`` of the
    metadata: a compressed file or compressed messages); ``Chunk compression`` is the MCAP
    storage's own, per chunk, which rosbag2's metadata does not count as compression.
    """
    lines = []
    for i, f in enumerate(info.files):
        note = (
            ""
            if f.has_summary
            else (
                "  [no summary: scanned" + ("" if f.complete else ", truncated tail ignored") + "]"
            )
        )
        label = "Files:" if i == 0 else ""
        lines.append(f"{label:<19}{f.path.name} ({_size(f.size_bytes)}){note}")
    lines.append(f"{'Storage id:':<19}mcap")
    lines.append(f"{'ROS Distro:':<19}{info.ros_distro or 'unknown'}")
    # rosbag2-level compression as the metadata says it; MCAP chunk compression is below it
    fmt = info.compression_format
    lines.append(f"{'Compression:':<19}{f'{fmt} ({info.compression_mode})' if fmt else 'none'}")
    if not info.from_metadata_yaml:  # only the files know their chunks
        chunks = sorted({f.compression or "none" for f in info.files})
        lines.append(f"{'Chunk compression:':<19}{', '.join(chunks)}")
    lines.append(f"{'Duration:':<19}{_seconds(info.duration_ns)}s")
    lines.append(f"{'Start:':<19}{_stamp(info.start_ns)}")
    lines.append(f"{'End:':<19}{_stamp(info.end_ns)}")
    lines.append(f"{'Messages:':<19}{info.message_count}")
    width = max((len(t.name) for t in info.topics), default=0)
    for i, t in enumerate(sorted(info.topics, key=lambda t: t.name)):
        label = "Topic information:" if i == 0 else ""
        lines.append(
            f"{label:<19}Topic: {t.name:<{width}} | Type: {t.type} | Count: {t.message_count}"
            f" | Serialization Format: {t.serialization_format}"
        )
    return "\n".join(lines)
