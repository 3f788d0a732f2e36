"""Serialized (CDR) form of the control-rate messages sensor_msgs/JointState and Imu, and of
nav_msgs/Odometry (encoding only) (ROS-free).

``Publisher.publish(data: bytes)`` publishes already serialized data and a
``create_subscription(..., raw=True)`` callback receives the serialized bytes, so a node that
encodes and decodes here skips rclpy's message objects and their Python <-> C conversion.

Format: the ROS 2 CDR that rmw_fastrtps writes (XCDR1).  A 4-byte encapsulation
``00 01 00 00`` (CDR little endian), then the fields, each aligned to its size (int32 / uint32:
4, float64: 8) counted from the end of the encapsulation.  A string is a uint32 length that
counts the terminating NUL, the UTF-8 bytes and the NUL; a sequence is a uint32 count and the
elements (an empty float64 sequence is its count alone, without alignment padding); a fixed array
or a nested message is its elements in order.

The encoders write zero padding and exactly the serialized length.
``rclpy.serialization.serialize_message`` leaves its padding bytes uninitialised and appends a
few bytes of slack (its size estimate), so the two agree byte for byte everywhere else.  The
decoders ignore padding and trailing bytes and reject a string that is not NUL-terminated UTF-8
free of other NULs (where rclpy would replace bad bytes or cut the string at the NUL).

Values follow :mod:`wip_msgs_py.conversions`: stamps are integer nanoseconds of sim time,
quaternions ``(w, x, y, z)`` (the message's ``x, y, z, w`` through
:func:`~wip_msgs_py.values.wxyz_to_xyzw` / :func:`~wip_msgs_py.values.xyzw_to_wxyz`), IMU
covariances zero (ground-truth sim sensor).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from wip_msgs_py.geometry import normalized_wxyz
from wip_msgs_py.names import BASE_LINK_FRAME, ODOM_FRAME
from wip_msgs_py.simtime import join_ns, split_ns
from wip_msgs_py.validation import (
    JOINT_FIELDS,
    FloatArray,
    InvalidInputError,
    JointField,
    NamedArrays,
    WrongFrameError,
    check_names,
    finite_array,
    require_frame,
)
from wip_msgs_py.values import (
    ImuReading,
    OdometryState,
    checked_imu_arrays,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
)

ENCAPSULATION_CDR_LE = b"\x00\x01\x00\x00"
"""Encapsulation header of plain CDR, little endian (representation id 0x0001, options 0)."""

_HEADER_LEN = len(ENCAPSULATION_CDR_LE)
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time: sec int32, nanosec uint32
_QUATERNION = struct.Struct("<4d")  # geometry_msgs/Quaternion: x, y, z, w
_VECTOR3 = struct.Struct("<3d")
_F8 = np.dtype("<f8")
_EMPTY: FloatArray = np.zeros(0)
_EMPTY.setflags(write=False)

# sensor_msgs/Imu after the header: orientation (4) + covariance (9), angular velocity (3) +
# covariance (9), linear acceleration (3) + covariance (9), all float64 and contiguous.
_IMU_ANGULAR_VELOCITY = 8 * (4 + 9)
_IMU_LINEAR_ACCELERATION = 8 * (4 + 9 + 3 + 9)
_IMU_BODY_LEN = 8 * (4 + 9 + 3 + 9 + 3 + 9)
# nav_msgs/Odometry after child_frame_id: pose (position 3, orientation 4, covariance 36), twist
# (linear 3, angular 3, covariance 36), all float64 and contiguous.
_ODOM_ORIENTATION = 8 * 3
_ODOM_LINEAR = 8 * (3 + 4 + 36)
_ODOM_ANGULAR = _ODOM_LINEAR + 8 * 3
_ODOM_BODY_LEN = 8 * (3 + 4 + 36 + 3 + 3 + 36)


class CdrError(InvalidInputError):
    """Bytes that are not a little-endian CDR serialization of the expected message type
    (truncated, garbled, another encapsulation)."""

    fault = "malformed"


# --- writing (the templates) ----------------------------------------------------------------


def _pad(buf: bytearray, size: int) -> int:
    """Append zero padding so that the next field is ``size``-aligned; return its offset."""
    buf += bytes(-(len(buf) - _HEADER_LEN) % size)
    return len(buf)


def _put_u32(buf: bytearray, value: int) -> None:
    _pad(buf, 4)
    buf += _U32.pack(value)


def _put_string(buf: bytearray, text: str) -> None:
    raw = text.encode() + b"\0"
    _put_u32(buf, len(raw))
    buf += raw


def _put_zeros(buf: bytearray, count: int) -> int:
    """Append ``count`` float64 zeros (aligned when ``count > 0``); return their offset."""
    offset = _pad(buf, 8) if count else len(buf)
    buf += bytes(8 * count)
    return offset


def _new_template(frame_id: str) -> bytearray:
    """Encapsulation, a zero stamp (written by :func:`_put_stamp`) and ``frame_id``."""
    buf = bytearray(ENCAPSULATION_CDR_LE)
    buf += bytes(_STAMP.size)
    _put_string(buf, frame_id)
    return buf


def _put_stamp(buf: bytearray, stamp_ns: int) -> None:
    """Write the header stamp [integer ns of sim time] into a template."""
    sec, nanosec = split_ns(stamp_ns)
    try:
        _STAMP.pack_into(buf, _HEADER_LEN, sec, nanosec)
    except struct.error:
        raise InvalidInputError(f"stamp {stamp_ns} ns: seconds do not fit int32") from None


class JointStateEncoder:
    """Serializes sensor_msgs/JointState over fixed joint names, frame id and fields.

    ``encode(stamp_ns, *values)`` returns the bytes of
    ``named_to_joint_state(NamedArrays(names, **dict(zip(fields, values)), frame_id=frame_id),
    stamp_ns)``; the fields not in ``fields`` are empty.  ``fields=("effort",)`` and
    ``frame_id=""`` give the ``/wbc/effort_command`` of :func:`conversions.effort_command_msg`.
    The message is built once; each ``encode`` copies the values into it.  Not thread-safe: one
    encoder per publishing thread.

    Attributes:
        names: the joint names, unique.
        frame_id: the header's frame id (empty for joint data).
        fields: the fields ``encode`` takes, in that order.
    """

    def __init__(
        self,
        names: Sequence[str],
        frame_id: str = "",
        fields: Sequence[JointField] = JOINT_FIELDS,
    ) -> None:
        """Build the message template.

        Raises:
            DuplicateJointError, UnknownJointError: a duplicate or empty joint name.
            ValueError: ``fields`` has an unknown or repeated field name.
        """
        self.names = check_names("joint names", names)
        self.frame_id = frame_id
        self.fields: tuple[JointField, ...] = tuple(fields)
        if len(set(self.fields)) != len(self.fields) or not set(self.fields) <= set(JOINT_FIELDS):
            raise ValueError(f"fields must be distinct names of {JOINT_FIELDS}, got {fields!r}")
        n = len(self.names)
        buf = _new_template(frame_id)
        _put_u32(buf, n)
        for name in self.names:
            _put_string(buf, name)
        offsets: dict[JointField, int] = {}
        for fname in JOINT_FIELDS:
            count = n if fname in self.fields else 0
            _put_u32(buf, count)
            offsets[fname] = _put_zeros(buf, count)
        self._buf = buf
        self._shape = (n,)
        self._views = tuple((f, np.frombuffer(buf, _F8, n, offsets[f])) for f in self.fields)

    def encode(self, stamp_ns: int, *values: ArrayLike) -> bytes:
        """The serialized JointState stamped ``stamp_ns`` [integer ns of sim time].

        Args:
            stamp_ns: header stamp [ns].
            values: one array per field of :attr:`fields`, in that order, ``len(names)`` long
                each, in the joints' SI units (rad or m, rad/s or m/s, N m or N).

        Raises:
            TypeError: not one array per field.
            LengthMismatchError: an array of the wrong shape or not numeric.
            NonFiniteValueError: a NaN or an infinity (nothing non-finite is serialized).
            InvalidInputError: the stamp's seconds do not fit int32.
        """
        if len(values) != len(self._views):
            raise TypeError(f"encode takes one array per field of {self.fields}, got {len(values)}")
        for (fname, view), v in zip(self._views, values, strict=True):
            view[:] = finite_array(fname, v, self._shape)
        _put_stamp(self._buf, stamp_ns)
        return bytes(self._buf)


class ImuEncoder:
    """Serializes sensor_msgs/Imu in a fixed frame, covariances zero.

    ``encode(stamp_ns, q, w, a)`` returns the bytes of
    ``imu_to_msg(ImuReading(stamp_ns, frame_id, q, w, a))``, with the same checks as
    :class:`ImuReading`.  Not thread-safe: one encoder per publishing thread.

    Attributes:
        frame_id: the sensor frame (``base_link`` for the sim).
    """

    def __init__(self, frame_id: str = BASE_LINK_FRAME) -> None:
        """Build the message template."""
        self.frame_id = frame_id
        self._buf = _new_template(frame_id)
        self._body = _put_zeros(self._buf, _IMU_BODY_LEN // 8)

    def encode(
        self,
        stamp_ns: int,
        orientation_wxyz: ArrayLike,
        angular_velocity_rad_s: ArrayLike,
        linear_acceleration_m_s2: ArrayLike,
    ) -> bytes:
        """The serialized Imu stamped ``stamp_ns`` [integer ns of sim time].

        Args:
            stamp_ns: header stamp [ns].
            orientation_wxyz: orientation of ``frame_id`` in ``odom``, quaternion (w, x, y, z),
                normalised here (as :class:`ImuReading` does).
            angular_velocity_rad_s: body rates in ``frame_id`` [rad/s].
            linear_acceleration_m_s2: specific force in ``frame_id`` [m/s²].

        Raises:
            NonFiniteValueError, LengthMismatchError, InvalidQuaternionError: as
                :class:`ImuReading`.
            InvalidInputError: the stamp's seconds do not fit int32.
        """
        buf = self._buf
        _put_stamp(buf, stamp_ns)
        q, w, a = checked_imu_arrays(
            orientation_wxyz, angular_velocity_rad_s, linear_acceleration_m_s2
        )
        _QUATERNION.pack_into(buf, self._body, *wxyz_to_xyzw(q))
        _VECTOR3.pack_into(buf, self._body + _IMU_ANGULAR_VELOCITY, *w.tolist())
        _VECTOR3.pack_into(buf, self._body + _IMU_LINEAR_ACCELERATION, *a.tolist())
        return bytes(buf)


class OdometryEncoder:
    """Serializes nav_msgs/Odometry between fixed frames, covariances zero.

    ``encode(odom)`` returns the bytes of :func:`conversions.odometry_to_msg(odom)
    <wip_msgs_py.conversions.odometry_to_msg>` for an :class:`~wip_msgs_py.values.OdometryState`
    (checked when it was built) in the encoder's frames.  Not thread-safe: one encoder per
    publishing thread.

    Attributes:
        frame_id: the parent frame (``odom``).
        child_frame_id: the body frame (``base_link``), in which the twist is expressed.
    """

    def __init__(self, frame_id: str = ODOM_FRAME, child_frame_id: str = BASE_LINK_FRAME) -> None:
        """Build the message template."""
        self.frame_id = frame_id
        self.child_frame_id = child_frame_id
        self._buf = _new_template(frame_id)
        _put_string(self._buf, child_frame_id)
        self._body = _put_zeros(self._buf, _ODOM_BODY_LEN // 8)

    def encode(self, odom: OdometryState) -> bytes:
        """The serialized Odometry of ``odom``.

        Raises:
            WrongFrameError: ``odom`` is not in the encoder's frames.
            InvalidInputError: the stamp's seconds do not fit int32.
        """
        if (odom.frame_id, odom.child_frame_id) != (self.frame_id, self.child_frame_id):
            raise WrongFrameError(
                f"odometry of {odom.child_frame_id!r} in {odom.frame_id!r}: this encoder writes "
                f"{self.child_frame_id!r} in {self.frame_id!r}"
            )
        buf, body = self._buf, self._body
        _put_stamp(buf, odom.stamp_ns)
        _VECTOR3.pack_into(buf, body, *odom.position_m.tolist())
        # normalised again, as odometry_to_msg's quaternion conversion does: the same bytes
        q = normalized_wxyz(odom.orientation_wxyz)
        _QUATERNION.pack_into(buf, body + _ODOM_ORIENTATION, *wxyz_to_xyzw(q))
        _VECTOR3.pack_into(buf, body + _ODOM_LINEAR, *odom.linear_velocity_m_s.tolist())
        _VECTOR3.pack_into(buf, body + _ODOM_ANGULAR, *odom.angular_velocity_rad_s.tolist())
        return bytes(buf)


# --- reading ------------------------------------------------------------------------------------


def _aligned(offset: int, size: int) -> int:
    return offset + (-(offset - _HEADER_LEN) % size)


def _get_string(data: bytes, offset: int) -> tuple[str, int]:
    """The string at ``offset`` (before alignment) and the offset after it."""
    offset = _aligned(offset, 4)
    (length,) = _U32.unpack_from(data, offset)
    start = offset + 4
    end = start + length
    if length == 0 or end > len(data) or data[end - 1] != 0:
        raise CdrError(f"string of length {length} at byte {offset}: past the end or no NUL")
    raw = data[start : end - 1]
    if b"\0" in raw:
        raise CdrError(f"string at byte {offset} holds a NUL")
    return raw.decode(), end


def header_stamp_ns(data: bytes) -> int | None:
    """``header.stamp`` [ns] of a serialized message that starts with a std_msgs/Header (4
    bytes of encapsulation, int32 sec, uint32 nanosec), without decoding the rest; None if the
    bytes are not little-endian CDR or too short."""
    if len(data) < _HEADER_LEN + _STAMP.size or data[:2] != ENCAPSULATION_CDR_LE[:2]:
        return None
    return join_ns(*_STAMP.unpack_from(data, _HEADER_LEN))


def _get_header(data: bytes) -> tuple[int, str, int]:
    """``(stamp [ns], frame_id, offset after the header)`` of a serialized stamped message."""
    if data[:2] != ENCAPSULATION_CDR_LE[:2]:
        if len(data) < _HEADER_LEN:
            kind = f"{len(data)} bytes"
        else:  # representation ids: even big endian, odd little endian
            order = "big" if data[1] % 2 == 0 else "little"
            kind = f"encapsulation {data[:2].hex()} ({order} endian)"
        raise CdrError(f"{kind}: expected CDR little endian ({ENCAPSULATION_CDR_LE[:2].hex()})")
    sec, nanosec = _STAMP.unpack_from(data, _HEADER_LEN)
    frame_id, offset = _get_string(data, _HEADER_LEN + _STAMP.size)
    return join_ns(sec, nanosec), frame_id, offset


_NAME_LAYOUTS: tuple[tuple[bytes, tuple[str, ...]], ...] = ()
"""Recently parsed name sequences ``(raw bytes from the count to the last NUL, names)``, newest
first.  A stream repeats its names, so the next message matches with one ``startswith``; the
padding between names is part of the key, so a publisher that leaves it uninitialised may miss
(then the names are parsed again: slower, same result).  The tuple is replaced, never mutated,
so concurrent callbacks read a consistent snapshot."""
_NAME_LAYOUTS_MAX = 8


def _get_names(data: bytes, offset: int) -> tuple[tuple[str, ...], int]:
    """The string sequence at ``offset`` (before alignment) and the offset after it."""
    global _NAME_LAYOUTS
    offset = _aligned(offset, 4)
    for raw, names in _NAME_LAYOUTS:
        if data.startswith(raw, offset):
            return names, offset + len(raw)
    (count,) = _U32.unpack_from(data, offset)
    end = offset + 4
    if 5 * count > len(data) - end:  # every string takes >= 5 bytes (length and NUL)
        raise CdrError(f"{count} names do not fit in the {len(data) - end} bytes left")
    parsed = []
    for _ in range(count):
        name, end = _get_string(data, end)
        parsed.append(name)
    names = tuple(parsed)
    _NAME_LAYOUTS = ((bytes(data[offset:end]), names), *_NAME_LAYOUTS[: _NAME_LAYOUTS_MAX - 1])
    return names, end


def _get_doubles(data: bytes, offset: int) -> tuple[FloatArray, int]:
    """A read-only view of the float64 sequence at ``offset`` and the offset after it."""
    offset = _aligned(offset, 4)
    (count,) = _U32.unpack_from(data, offset)
    offset += 4
    if count == 0:
        return _EMPTY, offset
    offset = _aligned(offset, 8)
    end = offset + 8 * count
    if end > len(data):
        raise CdrError(f"{count} float64 at byte {offset} run past the end ({len(data)} bytes)")
    return np.frombuffer(data, _F8, count, offset), end


def decode_joint_state(data: bytes) -> NamedArrays:
    """Serialized sensor_msgs/JointState -> :class:`NamedArrays`.

    Equals ``conversions.joint_state_to_named(deserialize_message(data, JointState))``, with the
    same checks and exceptions, without building the message.

    Raises:
        CdrError: ``data`` is truncated, garbled or not little-endian CDR.
        DuplicateJointError, UnknownJointError, LengthMismatchError, NonFiniteValueError: as
            :class:`NamedArrays`.
    """
    try:
        stamp_ns, frame_id, offset = _get_header(data)
        joint_names, offset = _get_names(data, offset)
        position, offset = _get_doubles(data, offset)
        velocity, offset = _get_doubles(data, offset)
        effort, _ = _get_doubles(data, offset)
    except (struct.error, UnicodeDecodeError, CdrError) as exc:
        raise CdrError(f"sensor_msgs/JointState: {exc}") from exc
    return NamedArrays(
        joint_names, position, velocity, effort, stamp_ns=stamp_ns, frame_id=frame_id
    )


def decode_imu(data: bytes, expected_frame: str | None = BASE_LINK_FRAME) -> ImuReading:
    """Serialized sensor_msgs/Imu -> :class:`ImuReading` (covariances ignored).

    Equals ``conversions.imu_from_msg(deserialize_message(data, Imu), expected_frame)``, with
    the same checks and exceptions, without building the message.

    Raises:
        CdrError: ``data`` is truncated, garbled or not little-endian CDR.
        WrongFrameError: the frame is not ``expected_frame`` (unless that is None).
        NonFiniteValueError, InvalidQuaternionError: as :class:`ImuReading`.
    """
    try:
        stamp_ns, frame_id, offset = _get_header(data)
        body = _aligned(offset, 8)
        if body + _IMU_BODY_LEN > len(data):
            raise CdrError(f"{len(data)} bytes, need {body + _IMU_BODY_LEN}")
    except (struct.error, UnicodeDecodeError, CdrError) as exc:
        raise CdrError(f"sensor_msgs/Imu: {exc}") from exc
    if expected_frame is not None:
        require_frame("imu", frame_id, expected_frame)
    return ImuReading(
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        orientation_wxyz=xyzw_to_wxyz(*_QUATERNION.unpack_from(data, body)),
        angular_velocity_rad_s=np.array(_VECTOR3.unpack_from(data, body + _IMU_ANGULAR_VELOCITY)),
        linear_acceleration_m_s2=np.array(
            _VECTOR3.unpack_from(data, body + _IMU_LINEAR_ACCELERATION)
        ),
    )
