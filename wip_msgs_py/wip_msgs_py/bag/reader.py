"""Read rosbag2 MCAP bags, including ones whose recorder was killed (ROS-free).

:class:`BagReader` opens a bag directory (or a single ``.mcap`` file).  A file with a valid
summary section is read through its indexes; a file without one (recorder killed, disk full) is
scanned from the start, chunk by chunk, verifying each chunk's CRC, and the scan stops at the
first incomplete or corrupt record, so what it yields is exactly the complete chunks: a prefix,
in write order, of what was recorded.

:func:`rebuild_metadata` (``bag reindex``) turns such a bag back into one that every rosbag2
reader opens: complete MCAP files and a ``metadata.yaml`` built from them.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import yaml
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.summary import Summary
from mcap.writer import CompressionType, Writer

from .metadata import (
    BagMetadata,
    FileMetadata,
    TopicMetadata,
    load_qos_profiles,
    read_metadata,
    write_metadata,
)
from .writer import LIBRARY

# What a truncated or partly written tail can raise while scanning.
_TAIL_ERRORS: tuple[type[BaseException], ...] = (
    McapError,
    CRCValidationError,
    EOFError,
    struct.error,
    zlib.error,
    ValueError,
    KeyError,
    IndexError,
    MemoryError,
    RuntimeError,
)
try:  # decompression errors
    import zstandard

    _TAIL_ERRORS = (*_TAIL_ERRORS, zstandard.ZstdError)
except ImportError:  # pragma: no cover - zstandard ships with mcap's extras here
    pass


class BagMessage(NamedTuple):
    """One recorded message."""

    topic: str
    type: str
    log_time_ns: int
    """Receive time (the recorder's clock: wall time, or /clock under use_sim_time)."""
    publish_time_ns: int
    """Header stamp when the type has one (and it is set), else the receive time."""
    data: bytes
    """CDR payload, exactly as received."""
    sequence: int = 0


@dataclass
class FileInfo:
    """What one ``.mcap`` file holds."""

    path: Path
    size_bytes: int
    message_count: int
    start_ns: int
    end_ns: int
    has_summary: bool
    """False when the file was scanned because its summary is missing (e.g. SIGKILL)."""
    complete: bool
    """False when the scan stopped at an incomplete or corrupt record."""
    compression: str = ""
    """MCAP chunk compression (storage level: rosbag2's metadata says no compression)."""
    recorded_metadata: BagMetadata | None = None
    """The bag's metadata as the file's last ``rosbag2`` record holds it (None without one)."""


@dataclass
class BagInfo:
    """Summary of a bag: files, time range, per-topic type and count."""

    path: Path
    files: list[FileInfo]
    topics: list[TopicMetadata]
    start_ns: int
    end_ns: int
    message_count: int
    from_metadata_yaml: bool = False
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str = ""
    compression_format: str = ""
    """rosbag2-level (file or message) compression, as the metadata says; MCAP chunks are
    compressed below it (:attr:`FileInfo.compression`)."""
    compression_mode: str = ""

    @property
    def duration_ns(self) -> int:
        """End minus start [ns] (0 for an empty bag)."""
        return max(0, self.end_ns - self.start_ns)

    def counts(self) -> dict[str, int]:
        """Message count per topic."""
        return {t.name: t.message_count for t in self.topics}

    def to_metadata(self) -> BagMetadata:
        """``metadata.yaml`` contents equivalent to this info."""
        md = BagMetadata.of_files(
            self.topics,
            [
                FileMetadata.spanning(
                    os.path.relpath(f.path, self.path), f.start_ns, f.end_ns, f.message_count
                )
                for f in self.files
            ],
            self.custom_data,
            self.ros_distro,
        )
        md.compression_format = self.compression_format
        md.compression_mode = self.compression_mode
        return md


def _recorded_metadata(records: Iterable[Metadata]) -> BagMetadata | None:
    """The bag metadata of the last ``rosbag2`` record (``serialized_metadata``; an older
    record holding only ``ROS_DISTRO`` gives that), None without a readable one."""
    found = None
    for record in records:
        if record.name != "rosbag2":
            continue
        text = record.metadata.get("serialized_metadata")
        if text is not None:
            try:
                found = BagMetadata.from_dict(yaml.safe_load(text))
            except (yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError):
                continue
        elif "ROS_DISTRO" in record.metadata:
            found = BagMetadata([], [], ros_distro=record.metadata["ROS_DISTRO"])
    return found


def _read_summary(path: Path) -> Summary | None:
    try:
        with path.open("rb") as f:
            summary = SeekingReader(f).get_summary()
    except _TAIL_ERRORS:
        return None
    if summary is None or summary.statistics is None:
        return None
    return summary


class _Scan:
    """Linear, CRC-checked scan of an MCAP file that stops at the first bad record."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.complete = False
        self.compression = ""
        self.header: Header | None = None
        self.metadata: list[Metadata] = []

    def messages(self) -> Iterator[tuple[Channel, Message]]:
        with self.path.open("rb") as f:
            reader = StreamReader(f, validate_crcs=True, emit_chunks=True)
            records = iter(reader.records)
            while True:
                try:
                    record = next(records)
                    if isinstance(record, Chunk):
                        self.compression = record.compression or self.compression
                        inner = breakup_chunk(record, validate_crc=True)
                    else:
                        inner = [record]
                except StopIteration:
                    self.complete = True
                    return
                except _TAIL_ERRORS:
                    return
                for rec in inner:
                    if isinstance(rec, Schema):
                        self.schemas[rec.id] = rec
                    elif isinstance(rec, Header):
                        self.header = rec
                    elif isinstance(rec, Metadata):
                        self.metadata.append(rec)
                    elif isinstance(rec, Channel):
                        self.channels[rec.id] = rec
                    elif isinstance(rec, Message):
                        channel = self.channels.get(rec.channel_id)
                        if channel is not None:
                            yield channel, rec


def _type_of(channel: Channel, schemas: dict[int, Schema]) -> str:
    schema = schemas.get(channel.schema_id)
    return schema.name if schema is not None else ""


class BagReader:
    """Read a rosbag2 MCAP bag directory or a single ``.mcap`` file.

    :param path: the bag directory (``metadata.yaml`` optional) or an ``.mcap`` file.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        p = Path(path)
        if p.is_file():
            self.path = p.parent
            self.files = [p]
            self.metadata = None
        elif p.is_dir():
            self.path = p
            self.metadata = read_metadata(p)
            files: list[Path] = []
            if self.metadata is not None:
                files = [p / f.path for f in self.metadata.files if (p / f.path).is_file()]
            self.files = files or sorted(p.glob("*.mcap"))
        else:
            raise FileNotFoundError(f"no bag at {p}")
        if not self.files:
            raise FileNotFoundError(f"no .mcap file in {p}")

    # --- messages ---------------------------------------------------------------------------
    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Yield the recorded messages, in log-time order within each file, files in order.

        :param topics: only these topics (all when None).
        """
        wanted = None if topics is None else set(topics)
        for path in self.files:
            summary = _read_summary(path)
            if summary is not None:
                with path.open("rb") as f:
                    reader = SeekingReader(f, validate_crcs=True)
                    for schema, channel, msg in reader.iter_messages(
                        topics=None if wanted is None else sorted(wanted), log_time_order=True
                    ):
                        yield BagMessage(
                            channel.topic,
                            schema.name if schema is not None else "",
                            msg.log_time,
                            msg.publish_time,
                            msg.data,
                            msg.sequence,
                        )
            else:
                scan = _Scan(path)
                for channel, msg in scan.messages():
                    if wanted is None or channel.topic in wanted:
                        yield BagMessage(
                            channel.topic,
                            _type_of(channel, scan.schemas),
                            msg.log_time,
                            msg.publish_time,
                            msg.data,
                            msg.sequence,
                        )

    def __iter__(self) -> Iterator[BagMessage]:
        return self.messages()

    def decoded(self, topics: Iterable[str] | None = None) -> Iterator[tuple[BagMessage, Any]]:
        """Yield ``(message, decoded)`` using the schemas stored in the bag (no ROS needed).

        Decoding uses ``mcap-ros2-support``'s dynamic CDR decoder; fields are attributes.
        """
        from mcap_ros2.decoder import DecoderFactory

        factory = DecoderFactory()
        decoders: dict[str, Any] = {}
        schemas = {s.name: s for s in self.schemas()}
        for m in self.messages(topics):
            decoder = decoders.get(m.type)
            if decoder is None:
                decoder = factory.decoder_for("cdr", schemas[m.type])
                if decoder is None:
                    raise ValueError(f"{m.type}: no CDR decoder for its schema")
                decoders[m.type] = decoder
            yield m, decoder(m.data)

    def schemas(self) -> list[Schema]:
        """The schemas (one per message type) stored in the bag's files."""
        found: dict[str, Schema] = {}
        for path in self.files:
            summary = _read_summary(path)
            if summary is not None:
                schemas = summary.schemas.values()
            else:
                scan = _Scan(path)
                for _ in scan.messages():
                    pass
                schemas = scan.schemas.values()
            for s in schemas:
                found.setdefault(s.name, s)
        return list(found.values())

    # --- info -------------------------------------------------------------------------------
    def info(self, use_metadata_yaml: bool = False) -> BagInfo:
        """Files, time range, per-topic type, count and offered QoS.

        Reads each file's MCAP summary (statistics); scans files that have none.  With
        ``use_metadata_yaml`` and a ``metadata.yaml`` present, reports that file instead.
        """
        if use_metadata_yaml and self.metadata is not None:
            md = self.metadata
            return BagInfo(
                path=self.path,
                files=[
                    FileInfo(
                        self.path / f.path,
                        (self.path / f.path).stat().st_size,
                        f.message_count,
                        f.starting_time_ns,
                        f.starting_time_ns + f.duration_ns,
                        True,
                        True,
                    )
                    for f in md.files
                ],
                topics=md.topics,
                start_ns=md.starting_time_ns,
                end_ns=md.starting_time_ns + md.duration_ns,
                message_count=md.message_count,
                from_metadata_yaml=True,
                custom_data=md.custom_data,
                ros_distro=md.ros_distro,
                compression_format=md.compression_format,
                compression_mode=md.compression_mode,
            )
        topics: dict[str, TopicMetadata] = {}
        files: list[FileInfo] = []
        for path in self.files:
            files.append(self._file_info(path, topics))
        counted = [f for f in files if f.message_count]
        start = min((f.start_ns for f in counted), default=0)
        end = max((f.end_ns for f in counted), default=0)
        # the bag-level fields: metadata.yaml overrides what the files record, as in rosbag2
        recorded = next((f.recorded_metadata for f in files if f.recorded_metadata), None)
        md = self.metadata or recorded or BagMetadata([], [], ros_distro="")
        return BagInfo(
            path=self.path,
            files=files,
            topics=list(topics.values()),
            start_ns=start,
            end_ns=end,
            message_count=sum(f.message_count for f in files),
            custom_data=md.custom_data,
            ros_distro=md.ros_distro,
            compression_format=md.compression_format,
            compression_mode=md.compression_mode,
        )

    def _topic(
        self, topics: dict[str, TopicMetadata], channel: Channel, type_name: str
    ) -> TopicMetadata:
        t = topics.get(channel.topic)
        if t is None:
            md = channel.metadata or {}
            t = TopicMetadata(
                name=channel.topic,
                type=type_name,
                serialization_format=channel.message_encoding or "cdr",
                offered_qos_profiles=load_qos_profiles(md.get("offered_qos_profiles", "")),
                type_description_hash=md.get("topic_type_hash", ""),
            )
            # metadata.yaml may know publishers seen later, and a type hash that the channel
            # does not carry (writers other than rosbag2's MCAP plugin store it only there)
            for known in self.metadata.topics if self.metadata is not None else []:
                if known.name == t.name:
                    t.offered_qos_profiles = known.offered_qos_profiles or t.offered_qos_profiles
                    t.type_description_hash = t.type_description_hash or (
                        known.type_description_hash
                    )
            topics[channel.topic] = t
        return t

    def _file_info(self, path: Path, topics: dict[str, TopicMetadata]) -> FileInfo:
        size = path.stat().st_size
        summary = _read_summary(path)
        if summary is not None and summary.statistics is not None:
            stats = summary.statistics
            for cid, channel in summary.channels.items():
                t = self._topic(topics, channel, _type_of(channel, summary.schemas))
                t.message_count += stats.channel_message_counts.get(cid, 0)
            compression = next((c.compression for c in summary.chunk_indexes), "")
            n = stats.message_count
            with path.open("rb") as f:
                recorded = _recorded_metadata(SeekingReader(f).iter_metadata())
            return FileInfo(
                path,
                size,
                n,
                stats.message_start_time if n else 0,
                stats.message_end_time if n else 0,
                True,
                True,
                compression,
                recorded,
            )
        scan = _Scan(path)
        n, start, end = 0, None, None
        for channel, msg in scan.messages():
            self._topic(topics, channel, _type_of(channel, scan.schemas)).message_count += 1
            n += 1
            start = msg.log_time if start is None else min(start, msg.log_time)
            end = msg.log_time if end is None else max(end, msg.log_time)
        return FileInfo(
            path,
            size,
            n,
            start or 0,
            end or 0,
            False,
            scan.complete,
            scan.compression,
            _recorded_metadata(scan.metadata),
        )


def read_info(path: str | os.PathLike[str]) -> BagInfo:
    """:meth:`BagReader.info` of the bag at ``path``."""
    return BagReader(path).info()


def iter_messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[BagMessage]:
    """:meth:`BagReader.messages` of the bag at ``path``."""
    return BagReader(path).messages(topics)


TRUNCATED_SUFFIX = ".truncated"
"""Suffix :func:`repair_file` gives the original of a file it rewrote."""


def repair_file(path: str | os.PathLike[str], keep_original: bool = True) -> bool:
    """Rewrite an MCAP file that has no summary (killed recorder) into a complete MCAP file.

    The complete chunks are copied (same schemas, channels, metadata records, compression) into
    a new file with summary, indexes and footer, which replaces ``path``; the original is kept
    as ``<name>.truncated`` unless ``keep_original`` is False.  Tools that need the summary
    (``rosbags``, most viewers) can then open the bag.  The ``rosbag2`` record written when the
    file was opened is copied as it is, like every other metadata record.  Returns False when
    the file already has a summary (nothing done).
    """
    path = Path(path)
    if _read_summary(path) is not None:
        return False
    scan = _Scan(path)
    tmp = path.with_name(path.name + ".tmp")
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    with tmp.open("wb") as f:
        writer: Writer | None = None

        def ensure_channel(writer: Writer, channel: Channel) -> int:
            if channel.id not in channel_ids:
                sid = 0
                schema = scan.schemas.get(channel.schema_id)
                if schema is not None:
                    if schema.id not in schema_ids:
                        schema_ids[schema.id] = writer.register_schema(
                            schema.name, schema.encoding, schema.data
                        )
                    sid = schema_ids[schema.id]
                channel_ids[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, sid, dict(channel.metadata)
                )
            return channel_ids[channel.id]

        for channel, msg in scan.messages():
            if writer is None:
                compression = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}.get(
                    scan.compression, CompressionType.NONE
                )
                writer = Writer(f, compression=compression)
                header = scan.header
                writer.start(
                    profile=header.profile if header else "ros2",
                    library=header.library if header else LIBRARY,
                )
                for md in scan.metadata:
                    writer.add_metadata(md.name, dict(md.metadata))
            writer.add_message(
                ensure_channel(writer, channel),
                msg.log_time,
                msg.data,
                msg.publish_time,
                msg.sequence,
            )
        if writer is None:  # no complete chunk: an empty but valid file
            writer = Writer(f)
            writer.start(profile="ros2", library=LIBRARY)
        for channel in scan.channels.values():
            ensure_channel(writer, channel)
        writer.finish()
    if keep_original:
        os.replace(path, path.with_name(path.name + TRUNCATED_SUFFIX))
    os.replace(tmp, path)
    return True


def rebuild_metadata(path: str | os.PathLike[str]) -> Path:
    """``bag reindex``: make a bag directory readable again from its ``.mcap`` files alone; return
    the path of the ``metadata.yaml`` it wrote.

    rosbag2's ``ros2 bag reindex`` semantics (``metadata.yaml`` rebuilt from the storage files,
    replacing any old one), plus what a killed recorder needs: every file without a summary
    is first made complete by :func:`repair_file` (its complete chunks; the original is kept as
    ``<name>.mcap.truncated``), so readers that need the summary open the bag too.  Topics,
    counts and times come from the files; ``custom_data`` and ``ros_distro`` from their
    ``rosbag2`` record.
    """
    bag_dir = Path(path)
    if bag_dir.is_file():
        bag_dir = bag_dir.parent
    if not bag_dir.is_dir():
        raise FileNotFoundError(f"no bag at {bag_dir}")
    files = sorted(bag_dir.glob("*.mcap"))
    if not files:
        raise FileNotFoundError(f"no .mcap file in {bag_dir}")
    for f in files:
        repair_file(f)
    reader = BagReader(files[0])  # opened on a file: the metadata.yaml it replaces is not read
    reader.files = files
    return write_metadata(bag_dir, reader.info().to_metadata())
