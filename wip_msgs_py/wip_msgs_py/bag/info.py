"""``bag info``: human-readable summary of a bag (ROS-free)."""

from __future__ import annotations

import datetime

from .reader import BagInfo


def _stamp(t_ns: int) -> str:
    if t_ns == 0:
        return "0"
    dt = datetime.datetime.fromtimestamp(t_ns / 1e9, tz=datetime.UTC)
    return f"{dt.strftime('%b %d %Y %H:%M:%S.%f')} UTC ({t_ns / 1e9:.9f})"


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024
    return f"{n} B"  # pragma: no cover


def format_info(info: BagInfo) -> str:
    """The text ``bag info`` prints: files, duration, start, end, per-topic type and count."""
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
    lines.append(f"{'Compression:':<19}{info.files[0].compression if info.files else ''}")
    lines.append(f"{'Duration:':<19}{info.duration_ns / 1e9:.9f}s")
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
