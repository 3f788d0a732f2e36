"""Write rosbag2-compatible MCAP bags from serialized (CDR) messages (ROS-free).

A bag is a directory ``<bag>/`` holding ``<bag>_0.mcap`` and, after a clean :meth:`BagWriter.close`,
``metadata.yaml``: the names and layout ``ros2 bag record`` gives a bag.  The MCAP file uses the
``ros2`` profile, ``ros2msg`` schemas (complete definitions, see :mod:`.schemas`) and ``cdr``
channels whose metadata carries ``offered_qos_profiles`` and ``topic_type_hash``, and it holds
the bag's metadata as a ``rosbag2`` metadata record (``serialized_metadata``), written when the
file is opened and again before its summary, like rosbag2's MCAP plugin (see :mod:`.metadata`).

Crash safety: messages are grouped in chunks (compressed, with a CRC of the uncompressed data).
Every chunk is handed to the operating system as soon as it is complete, through an unbuffered
stream; a chunk is completed when it exceeds ``chunk_size`` bytes or when ``flush_interval_s``
of wall time has passed since the last one.  A process killed with SIGKILL therefore loses at
most the open chunk; every chunk before it is readable by :class:`.reader.BagReader` (which
checks CRCs and stops at the first incomplete record) and ``metadata.yaml`` can be rebuilt
with :func:`.reader.rebuild_metadata` (``bag reindex``), which also makes the file complete again.
"""

from __future__ import annotations

import datetime
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, IndexType, Writer

from .metadata import (
    ROS_DISTRO,
    BagMetadata,
    FileMetadata,
    TopicMetadata,
    dump_qos_profiles,
    serialize_metadata,
    write_metadata,
)
from .schemas import has_header_first, header_stamp_ns, message_definition, normalize_type_name

DEFAULT_CHUNK_SIZE = 1024 * 1024
"""Bytes of uncompressed records per chunk (rosbag2's MCAP default is 768 KiB)."""
DEFAULT_FLUSH_INTERVAL_S = 1.0
"""A chunk is closed and written at least this often [s of wall time] while messages arrive."""
COMPRESSIONS = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
LIBRARY = f"wip_msgs_py.bag; {LIBRARY_IDENTIFIER}"


def default_bag_name(now: datetime.datetime | None = None) -> str:
    """``rosbag2_YYYY_MM_DD-HH_MM_SS`` (local time), the name ``ros2 bag record`` picks."""
    now = now or datetime.datetime.now()
    return now.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")


class _UnbufferedFile:
    """File stream for the MCAP writer that passes every write straight to the OS.

    (``mcap.writer.Writer`` wraps raw streams in a ``BufferedWriter``; this class is not a
    ``RawIOBase``, so it stays unbuffered and a finished chunk survives a SIGKILL.)
    """

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._pos = 0

    def write(self, data: bytes | memoryview) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def fsync(self) -> None:
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


@dataclass
class _Topic:
    meta: TopicMetadata
    channel_id: int
    first_ns: int | None = None
    last_ns: int | None = None
    sequence: int = 0
    has_header: bool = False


class BagWriter:
    """Write serialized messages into a new rosbag2 MCAP bag directory.

    :param path: bag directory to create (must not exist, or be empty).
    :param chunk_size: uncompressed bytes per chunk.
    :param compression: ``"zstd"``, ``"lz4"`` or ``"none"`` (per chunk, MCAP-level).
    :param flush_interval_s: close the open chunk at least this often while writing [s];
        ``0`` disables time-based flushing.
    :param custom_data: strings stored in ``metadata.yaml``'s ``custom_data``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        compression: str = "zstd",
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        custom_data: dict[str, str] | None = None,
    ) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(COMPRESSIONS)}")
        self.path = Path(path)
        if self.path.exists() and any(self.path.iterdir()):
            raise FileExistsError(f"bag directory {self.path} exists and is not empty")
        self.path.mkdir(parents=True, exist_ok=True)
        self.file_name = f"{self.path.name}_0.mcap"
        self._stream = _UnbufferedFile(self.path / self.file_name)
        self._writer = Writer(
            self._stream,  # type: ignore[arg-type]
            chunk_size=chunk_size,
            compression=COMPRESSIONS[compression],
            index_types=IndexType.ALL,
            enable_crcs=True,
        )
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._flush_interval_s = float(flush_interval_s)
        self._last_flush = time.monotonic()
        self._dirty = False
        self._custom_data = dict(custom_data or {})
        self._closed = False
        self.message_count = 0
        self._writer.start(profile="ros2", library=LIBRARY)
        self._write_metadata_record()

    # --- topics -----------------------------------------------------------------------------
    def add_topic(
        self,
        name: str,
        type_name: str,
        offered_qos_profiles: list[dict[str, Any]] | None = None,
        type_description_hash: str = "",
        definition: str | None = None,
    ) -> None:
        """Declare a topic (idempotent for the same name and type).

        :param name: topic name, e.g. ``/joint_states``.
        :param type_name: ``pkg/msg/Type``.
        :param offered_qos_profiles: the publishers' QoS profiles (dicts, see :mod:`.metadata`).
        :param type_description_hash: ``RIHS01_...`` type hash, if known.
        :param definition: complete ``ros2msg`` text; looked up from the ament prefixes if None.
        """
        type_name = normalize_type_name(type_name)
        if name in self._topics:
            if self._topics[name].meta.type != type_name:
                raise ValueError(f"topic {name} already has type {self._topics[name].meta.type}")
            return
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            text = definition if definition is not None else message_definition(type_name)
            schema_id = self._writer.register_schema(type_name, SchemaEncoding.ROS2, text.encode())
            self._schemas[type_name] = schema_id
        profiles = list(offered_qos_profiles or [])
        channel_id = self._writer.register_channel(
            topic=name,
            message_encoding=MessageEncoding.CDR,
            schema_id=schema_id,
            metadata={
                "offered_qos_profiles": dump_qos_profiles(profiles),
                "topic_type_hash": type_description_hash,
            },
        )
        self._topics[name] = _Topic(
            TopicMetadata(
                name=name,
                type=type_name,
                offered_qos_profiles=profiles,
                type_description_hash=type_description_hash,
            ),
            channel_id,
            has_header=has_header_first(type_name),
        )

    def update_offered_qos(self, name: str, offered_qos_profiles: list[dict[str, Any]]) -> None:
        """Replace a topic's offered QoS list in ``metadata.yaml`` (the channel keeps the first)."""
        self._topics[name].meta.offered_qos_profiles = list(offered_qos_profiles)

    @property
    def topics(self) -> dict[str, TopicMetadata]:
        """Declared topics with their running message counts."""
        return {name: t.meta for name, t in self._topics.items()}

    # --- messages ---------------------------------------------------------------------------
    def write(
        self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Append one serialized message.

        :param topic: a topic declared with :meth:`add_topic`.
        :param data: CDR bytes (with encapsulation header).
        :param log_time_ns: receive time [ns]; the bag's time axis.
        :param publish_time_ns: publish time [ns]; None: the ``std_msgs/Header`` stamp when the
            type starts with a header and the stamp is non-zero, else ``log_time_ns``.
        """
        t = self._topics[topic]
        if publish_time_ns is None:
            stamp = header_stamp_ns(data) if t.has_header else None
            publish_time_ns = log_time_ns if stamp is None else stamp
        t.sequence += 1
        self._writer.add_message(
            channel_id=t.channel_id,
            log_time=log_time_ns,
            data=data,
            publish_time=publish_time_ns,
            sequence=t.sequence,
        )
        t.meta.message_count += 1
        if t.first_ns is None or log_time_ns < t.first_ns:
            t.first_ns = log_time_ns
        if t.last_ns is None or log_time_ns > t.last_ns:
            t.last_ns = log_time_ns
        self.message_count += 1
        self._dirty = True
        if (
            self._flush_interval_s > 0
            and time.monotonic() - self._last_flush >= self._flush_interval_s
        ):
            self.flush()

    def flush_if_due(self) -> None:
        """Close the open chunk if ``flush_interval_s`` has passed (call from a timer)."""
        if (
            self._dirty
            and self._flush_interval_s > 0
            and (time.monotonic() - self._last_flush >= self._flush_interval_s)
        ):
            self.flush()

    def flush(self) -> None:
        """Close the open chunk and hand it to the OS (readable after a crash from now on)."""
        self._writer.flush()
        self._last_flush = time.monotonic()
        self._dirty = False

    # --- close ------------------------------------------------------------------------------
    def metadata(self) -> BagMetadata:
        """``metadata.yaml`` contents for what has been written so far."""
        firsts = [t.first_ns for t in self._topics.values() if t.first_ns is not None]
        lasts = [t.last_ns for t in self._topics.values() if t.last_ns is not None]
        file = FileMetadata.spanning(
            self.file_name, min(firsts, default=0), max(lasts, default=0), self.message_count
        )
        return BagMetadata.of_files(
            [t.meta for t in self._topics.values()], [file], self._custom_data, ROS_DISTRO
        )

    def _write_metadata_record(self) -> None:
        self._writer.add_metadata(
            "rosbag2", {"serialized_metadata": serialize_metadata(self.metadata())}
        )

    def close(self) -> Path:
        """Write the last chunk and the final ``rosbag2`` record, finish the MCAP file (summary,
        indexes, footer), fsync, and write ``metadata.yaml``."""
        if not self._closed:
            self._closed = True
            self._writer.flush()
            self._write_metadata_record()
            self._writer.finish()
            self._stream.fsync()
            self._stream.close()
            write_metadata(self.path, self.metadata())
        return self.path

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
