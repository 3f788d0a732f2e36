"""wip_msgs_py.cdr: serialized JointState / Imu / Odometry equal rmw_fastrtps' bytes and decode
like the conversions (same values, same exceptions); truncated or garbled bytes raise CdrError."""

from __future__ import annotations

import contextlib
import math
import os
import string
import timeit

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, JointState
from wip_msgs_py.cdr import (
    ENCAPSULATION_CDR_LE,
    CdrError,
    ImuEncoder,
    JointStateEncoder,
    OdometryEncoder,
    decode_imu,
    decode_joint_state,
)
from wip_msgs_py.validation import (
    JOINT_FIELDS,
    DuplicateJointError,
    InvalidInputError,
    InvalidQuaternionError,
    LengthMismatchError,
    NamedArrays,
    NonFiniteValueError,
    UnknownJointError,
    WrongFrameError,
)
from wip_msgs_py.values import ComState, ImuReading, OdometryState

from wip_msgs_py import conversions as cv
from wip_msgs_py import names

INT32_S = 2**31 * 1_000_000_000  # |stamp| bound [ns] for int32 seconds
FRAMES = ("", "a", "ab", "abc", "odom", "base_link", "imu_link_frame", "/x")


def _assert_same_serialization(ours: bytes, ref: bytes, msg_type: type) -> None:
    """``ours`` is rclpy's ``ref`` byte for byte except padding (uninitialised in ``ref``, zero in
    ours) and ``ref``'s trailing slack (its size estimate: up to 4 bytes per empty float64[])."""
    assert ours[:4] == ENCAPSULATION_CDR_LE
    assert len(ours) <= len(ref) <= len(ours) + 12
    assert all(o == r or o == 0 for o, r in zip(ours, ref, strict=False))
    assert deserialize_message(ours, msg_type) == deserialize_message(ref, msg_type)


def _assert_named_equal(a: NamedArrays, b: NamedArrays) -> None:
    assert (a.names, a.stamp_ns, a.frame_id) == (b.names, b.stamp_ns, b.frame_id)
    for f in JOINT_FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype == np.float64 and not x.flags.writeable
        np.testing.assert_array_equal(x, y, strict=True)


def _assert_imu_equal(a: ImuReading, b: ImuReading) -> None:
    assert (a.stamp_ns, a.frame_id) == (b.stamp_ns, b.frame_id)
    for f in ("orientation_wxyz", "angular_velocity_rad_s", "linear_acceleration_m_s2"):
        x, y = getattr(a, f), getattr(b, f)
        assert not x.flags.writeable
        np.testing.assert_array_equal(x, y, strict=True)


def _random_names(rng: np.random.Generator, n: int) -> tuple[str, ...]:
    letters = list(string.ascii_letters + string.digits + "_/")
    out: dict[str, None] = {}
    while len(out) < n:  # lengths 1..13: every string end alignment occurs
        out["".join(rng.choice(letters, size=int(rng.integers(1, 14))))] = None
    return tuple(out)


def _random_stamp(rng: np.random.Generator) -> int:
    kind = rng.integers(4)
    if kind == 0:
        return int(rng.integers(-INT32_S, INT32_S))
    if kind == 1:
        return int(rng.choice([0, -1, 1, 999_999_999, 1_000_000_000, -INT32_S, INT32_S - 1]))
    return int(rng.integers(0, 10**12))


def _random_values(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.normal(size=n) * 10.0 ** rng.uniform(-6, 6, size=n)


def _random_joint_case(rng: np.random.Generator):
    names = _random_names(rng, int(rng.integers(0, 26)))
    fields = tuple(f for f in JOINT_FIELDS if rng.random() < 0.6)
    arrays = {f: _random_values(rng, len(names)) for f in fields}
    return names, str(rng.choice(FRAMES)), fields, arrays, _random_stamp(rng)


def _random_unit_wxyz(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q) * (1.0 + rng.uniform(-5e-3, 5e-3))  # within the norm tolerance


# --- encoding -------------------------------------------------------------------------------


def test_joint_state_encoding_equals_rclpy_serialization():
    rng = np.random.default_rng(20261216)
    for _ in range(400):
        names, frame, fields, arrays, stamp = _random_joint_case(rng)
        enc = JointStateEncoder(names, frame, fields)
        ours = enc.encode(stamp, *(arrays[f] for f in fields))
        msg = cv.named_to_joint_state(NamedArrays(names, **arrays, frame_id=frame), stamp)
        _assert_same_serialization(ours, serialize_message(msg), JointState)


def test_effort_command_encoding_equals_rclpy_serialization():
    rng = np.random.default_rng(7)
    for n in range(26):
        names = _random_names(rng, n)
        enc = JointStateEncoder(names, fields=("effort",))
        for _ in range(3):
            effort, stamp = _random_values(rng, n), _random_stamp(rng)
            ref = serialize_message(cv.effort_command_msg(stamp, names, effort))
            _assert_same_serialization(enc.encode(stamp, effort.tolist()), ref, JointState)


def test_imu_encoding_equals_rclpy_serialization():
    rng = np.random.default_rng(11)
    for k in range(300):
        frame = FRAMES[k % len(FRAMES)]
        stamp = _random_stamp(rng)
        q, w, a = _random_unit_wxyz(rng), _random_values(rng, 3), _random_values(rng, 3)
        ours = ImuEncoder(frame).encode(stamp, q, w, a)
        ref = serialize_message(cv.imu_to_msg(ImuReading(stamp, frame, q, w, a)))
        _assert_same_serialization(ours, ref, Imu)


def test_odometry_encoding_equals_rclpy_serialization():
    """What sim_node publishes on /odom: the bytes of odometry_to_msg, for every frame pair."""
    rng = np.random.default_rng(12)
    for k in range(300):
        frame, child = FRAMES[k % len(FRAMES)], FRAMES[(k // len(FRAMES)) % len(FRAMES)]
        stamp = _random_stamp(rng)
        p, v, w = (_random_values(rng, 3) for _ in range(3))
        odom = OdometryState(stamp, frame, child, p, _random_unit_wxyz(rng), v, w)
        ours = OdometryEncoder(frame, child).encode(odom)
        _assert_same_serialization(ours, serialize_message(cv.odometry_to_msg(odom)), Odometry)


def test_odometry_encoder_takes_its_frames_only():
    odom = OdometryState(5, "map", "base_link", np.zeros(3), [1.0, 0, 0, 0], np.zeros(3), [0, 0, 1])
    with pytest.raises(WrongFrameError):
        OdometryEncoder("odom", "base_link").encode(odom)
    enc = OdometryEncoder("map", "base_link")
    assert enc.encode(odom) == enc.encode(odom)  # the template is reused, bytes independent


@pytest.mark.parametrize("planar", [False, True])
def test_com_state_encoding_equals_the_conversion(planar):
    """What wbc_node publishes on /wip/com_state: com_state_named's arrays through a
    JointStateEncoder are the bytes of com_state_to_msg."""
    rng = np.random.default_rng(13)
    joints = names.COM_STATE_JOINTS_PLANAR if planar else names.COM_STATE_JOINTS
    enc = JointStateEncoder(joints, "", ("position", "velocity"))
    for _ in range(100):
        com = ComState(_random_stamp(rng), _random_values(rng, 4 if planar else 8), planar)
        named = cv.com_state_named(com)
        ours = enc.encode(com.stamp_ns, named.position, named.velocity)
        _assert_same_serialization(ours, serialize_message(cv.com_state_to_msg(com)), JointState)


def test_encoder_reuses_its_template_and_returns_independent_bytes():
    enc = JointStateEncoder(("a", "b"), fields=("position", "effort"))
    first = enc.encode(5, [1.0, 2.0], [3.0, 4.0])
    second = enc.encode(6, np.array([5.0, 6.0]), (7.0, 8.0))
    assert deserialize_message(first, JointState).position.tolist() == [1.0, 2.0]
    back = decode_joint_state(second)
    assert back.stamp_ns == 6 and back.effort.tolist() == [7.0, 8.0] and not back.has("velocity")
    imu = ImuEncoder()
    one = imu.encode(1, [1.0, 0, 0, 0], [0, 0, 0], [0, 0, 9.81])
    imu.encode(2, [0.0, 1.0, 0, 0], [1, 2, 3], [4, 5, 6])
    assert decode_imu(one).orientation_wxyz.tolist() == [1.0, 0, 0, 0]


def test_encoders_reject_bad_values():
    enc = JointStateEncoder(("a", "b"))
    good = [1.0, 2.0]
    with pytest.raises(NonFiniteValueError):
        enc.encode(0, good, [0.0, math.nan], good)
    with pytest.raises(NonFiniteValueError):
        enc.encode(0, good, good, [math.inf, 0.0])
    with pytest.raises(LengthMismatchError):
        enc.encode(0, good, good, [1.0])  # no broadcasting
    with pytest.raises(LengthMismatchError):
        enc.encode(0, good, good, [[1.0, 2.0]])
    with pytest.raises(LengthMismatchError):
        enc.encode(0, good, good, ["x", "y"])
    with pytest.raises(TypeError):
        enc.encode(0, good, good)
    with pytest.raises(InvalidInputError):
        enc.encode(INT32_S, good, good, good)  # seconds beyond int32
    with pytest.raises(DuplicateJointError):
        JointStateEncoder(("a", "a"))
    with pytest.raises(UnknownJointError):
        JointStateEncoder(("a", ""))
    for fields in (("force",), ("effort", "effort")):
        with pytest.raises(ValueError):
            JointStateEncoder(("a",), fields=fields)  # type: ignore[arg-type]
    imu = ImuEncoder()
    with pytest.raises(NonFiniteValueError):
        imu.encode(0, [1.0, 0, 0, 0], [0, math.nan, 0], [0, 0, 9.81])
    with pytest.raises(LengthMismatchError):
        imu.encode(0, [1.0, 0, 0, 0], [0, 0], [0, 0, 9.81])
    with pytest.raises(InvalidQuaternionError):
        imu.encode(0, [0.0, 0, 0, 0], [0, 0, 0], [0, 0, 9.81])


# --- decoding -------------------------------------------------------------------------------


def test_decode_joint_state_equals_deserialize_and_convert():
    rng = np.random.default_rng(3)
    for _ in range(300):
        names, frame, _, arrays, stamp = _random_joint_case(rng)
        msg = cv.named_to_joint_state(NamedArrays(names, **arrays, frame_id=frame), stamp)
        data = serialize_message(msg)
        for _ in range(2):  # second time: from the name layout cache
            _assert_named_equal(decode_joint_state(data), cv.joint_state_to_named(msg))


def test_decode_imu_equals_deserialize_and_convert():
    rng = np.random.default_rng(5)
    for k in range(200):
        frame = FRAMES[k % len(FRAMES)]
        msg = cv.imu_to_msg(
            ImuReading(
                _random_stamp(rng),
                frame,
                _random_unit_wxyz(rng),
                _random_values(rng, 3),
                _random_values(rng, 3),
            )
        )
        msg.orientation_covariance[4] = 1.0  # covariances are read past, not checked
        data = serialize_message(msg)
        _assert_imu_equal(decode_imu(data, None), cv.imu_from_msg(msg, None))
        _assert_imu_equal(decode_imu(data, frame), cv.imu_from_msg(msg, frame))


def _assert_rejected_alike(convert, decode, msg, err):
    """The decoder of ``msg``'s bytes raises what the message conversion raises, same text."""
    with pytest.raises(err) as expected:
        convert(msg)
    with pytest.raises(err) as got:
        decode(serialize_message(msg))
    assert str(got.value) == str(expected.value)


def _js(names, position=(), velocity=(), effort=(), frame_id=""):
    msg = JointState(
        name=list(names), position=list(position), velocity=list(velocity), effort=list(effort)
    )
    msg.header.frame_id = frame_id
    return msg


@pytest.mark.parametrize(
    "msg, err",
    [
        (_js(["a", "b"], effort=[1.0, math.nan]), NonFiniteValueError),
        (_js(["a", "b"], position=[1.0, math.inf]), NonFiniteValueError),
        (_js(["a", "b"], velocity=[-math.inf, 1.0]), NonFiniteValueError),
        (_js(["a", "b"], effort=[1.0]), LengthMismatchError),
        (_js(["a"], velocity=[1.0, 2.0]), LengthMismatchError),
        (_js([], position=[1.0]), LengthMismatchError),
        (_js(["a", "b", "a"]), DuplicateJointError),
        (_js(["a", ""]), UnknownJointError),
    ],
)
def test_decode_joint_state_rejects_like_the_conversion(msg, err):
    _assert_rejected_alike(cv.joint_state_to_named, decode_joint_state, msg, err)


def _imu(frame="base_link", q=(0.0, 0.0, 0.0, 1.0), w=(0.0, 0.0, 0.0)):
    msg = Imu()
    msg.header.frame_id = frame
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = q
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = w
    return msg


@pytest.mark.parametrize(
    "msg, err",
    [
        (_imu(frame="odom"), WrongFrameError),
        (_imu(frame=""), WrongFrameError),
        (_imu(q=(0.0, 0.0, 0.0, 0.0)), InvalidQuaternionError),
        (_imu(q=(0.0, 0.0, 0.0, 2.0)), InvalidQuaternionError),
        (_imu(q=(math.nan, 0.0, 0.0, 1.0)), NonFiniteValueError),
        (_imu(w=(0.0, math.inf, 0.0)), NonFiniteValueError),
        (_imu(frame="odom", w=(math.nan, 0.0, 0.0)), WrongFrameError),  # the frame first
    ],
)
def test_decode_imu_rejects_like_the_conversion(msg, err):
    _assert_rejected_alike(cv.imu_from_msg, decode_imu, msg, err)


def test_decode_imu_frame_leading_slash_and_no_check():
    data = serialize_message(_imu(frame="/base_link"))
    assert decode_imu(data).frame_id == "/base_link"
    assert decode_imu(serialize_message(_imu(frame="odom")), None).frame_id == "odom"


def _cases() -> list[tuple[str, bytes]]:
    rng = np.random.default_rng(13)
    out = []
    for n, frame in ((0, ""), (1, "a"), (3, "abc"), (7, "base_link")):
        names = _random_names(rng, n)
        for fields in (JOINT_FIELDS, ("effort",), ("position", "velocity")):
            enc = JointStateEncoder(names, frame, fields)
            out.append(("js", enc.encode(12, *(_random_values(rng, n) for _ in fields))))
    for frame in FRAMES[:4]:
        out.append(("imu", ImuEncoder(frame).encode(3, [1.0, 0, 0, 0], [1, 2, 3], [4, 5, 6])))
    return out


def _decode(kind: str, data: bytes):
    return decode_joint_state(data) if kind == "js" else decode_imu(data, None)


def test_truncated_bytes_raise_cdr_error_at_every_cut():
    for kind, data in _cases():
        _decode(kind, data)  # whole: fine (and its names are cached now)
        for cut in range(len(data)):
            with pytest.raises(CdrError):
                _decode(kind, data[:cut])


def test_trailing_bytes_are_ignored():
    for kind, data in _cases():
        _decode(kind, data + bytes(8))


def test_other_encapsulations_and_garbage_raise_cdr_error():
    for kind, data in _cases():
        for header in (b"\x00\x00", b"\x00\x07", b"\x01\x00", b"\xff\xff"):  # big endian, ...
            with pytest.raises(CdrError, match="CDR little endian"):
                _decode(kind, header + data[2:])
    for garbage in (b"", b"\x00", b"\x00\x01\x00\x00", b"\x00\x01\x00\x00" + bytes(11)):
        for kind in ("js", "imu"):
            with pytest.raises(CdrError):
                _decode(kind, garbage)
    huge = bytearray(JointStateEncoder(("a",)).encode(0, [1.0], [2.0], [3.0]))
    huge[20:24] = (2**32 - 1).to_bytes(4, "little")  # name count (after an empty frame id)
    with pytest.raises(CdrError, match="names do not fit"):
        decode_joint_state(bytes(huge))
    bad_utf8 = serialize_message(_js(["ab"])).replace(b"ab\x00", b"\xff\xfe\x00")
    with pytest.raises(CdrError):
        decode_joint_state(bad_utf8)
    no_nul = serialize_message(_js(["abc"])).replace(b"abc\x00", b"abcd")
    with pytest.raises(CdrError):
        decode_joint_state(no_nul)


def test_corrupted_bytes_raise_only_invalid_input_errors():
    """Random byte flips: a decoder returns a value or raises an InvalidInputError, nothing else
    (no IndexError / struct.error / MemoryError)."""
    rng = np.random.default_rng(17)
    for kind, data in _cases():
        for _ in range(150):
            b = bytearray(data)
            for i in rng.integers(0, len(b), size=int(rng.integers(1, 4))):
                b[i] = int(rng.integers(256))
            with contextlib.suppress(InvalidInputError):
                _decode(kind, bytes(b))


def test_name_layout_cache_tells_streams_apart():
    a = JointStateEncoder(("ab", "c")).encode(1, [1.0, 2.0], [0.0, 0.0], [0.0, 0.0])
    b = JointStateEncoder(("ab", "cd")).encode(1, [1.0, 2.0], [0.0, 0.0], [0.0, 0.0])
    c = JointStateEncoder(("ab",), fields=("position",)).encode(1, [1.0])
    for _ in range(2):
        assert decode_joint_state(a).names == ("ab", "c")
        assert decode_joint_state(b).names == ("ab", "cd")
        assert decode_joint_state(c).names == ("ab",)
    for k in range(20):  # more streams than the cache holds: still right
        names = tuple(f"j{k}_{i}" for i in range(k % 4))
        data = JointStateEncoder(names, fields=()).encode(k)
        assert decode_joint_state(data).names == names


# --- over DDS and timing --------------------------------------------------------------------


@pytest.mark.dds
def test_bytes_over_dds_reach_typed_and_raw_subscribers():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from wip_msgs_py.qos import state_qos
    from wip_msgs_py.sync_ros import spin_until

    topic = f"/cdr_test_{os.getpid()}"
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("cdr_test", context=ctx, start_parameter_services=False)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        typed: list[JointState] = []
        raw: list[bytes] = []
        node.create_subscription(JointState, topic, typed.append, state_qos())
        node.create_subscription(JointState, topic, raw.append, state_qos(), raw=True)
        pub = node.create_publisher(JointState, topic, state_qos())
        assert spin_until(ex, lambda: pub.get_subscription_count() >= 2, 10.0)
        enc = JointStateEncoder(("w_l", "w_r"), fields=("effort",))
        pub.publish(enc.encode(1_000_000_007, [0.5, -0.5]))
        pub.publish(cv.effort_command_msg(2_000_000_000, ("w_l", "w_r"), [1.5, -1.5]))
        assert spin_until(ex, lambda: len(typed) == 2 and len(raw) == 2, 10.0)
        assert typed[0] == cv.effort_command_msg(1_000_000_007, ("w_l", "w_r"), [0.5, -0.5])
        for msg, data in zip(typed, raw, strict=True):
            _assert_named_equal(decode_joint_state(data), cv.joint_state_to_named(msg))
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.dds
def test_timing_comparison_printed(capsys):
    """Per message [us], the message path vs the cdr path; printed, not asserted.

    Rounds interleave all cases (the machine is noisy); each figure is the best round.
    """
    import rclpy
    from wip_msgs_py.qos import state_qos

    rng = np.random.default_rng(1)
    names = tuple(f"joint_{i}" for i in range(12))
    p, v, e = (rng.normal(size=12) for _ in range(3))
    q, w, a = np.array([0.6, 0.0, 0.8, 0.0]), rng.normal(size=3), rng.normal(size=3)
    named, reading = NamedArrays(names, p, v, e, stamp_ns=5), ImuReading(5, "base_link", q, w, a)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("cdr_timing", context=ctx, start_parameter_services=False)
        tag = f"/cdr_timing_{os.getpid()}"
        pub_js = node.create_publisher(JointState, tag + "/js", state_qos())
        pub_imu = node.create_publisher(Imu, tag + "/imu", state_qos())
        js_msg, imu_msg = JointState(), Imu()
        js_enc, imu_enc = JointStateEncoder(names), ImuEncoder()
        js_bytes, imu_bytes = js_enc.encode(5, p, v, e), imu_enc.encode(5, q, w, a)
        cv.named_to_joint_state(named, out=js_msg)
        cv.imu_to_msg(reading, out=imu_msg)
        cases = {
            "JointState(12) fill+publish(msg)": lambda: pub_js.publish(
                cv.named_to_joint_state(named, out=js_msg)
            ),
            "JointState(12) NamedArrays+fill+publish": lambda: pub_js.publish(
                cv.named_to_joint_state(NamedArrays(names, p, v, e, stamp_ns=5), out=js_msg)
            ),
            "JointState(12) encode+publish(bytes)": lambda: pub_js.publish(
                js_enc.encode(5, p, v, e)
            ),
            "JointState(12) publish(msg) alone": lambda: pub_js.publish(js_msg),
            "JointState(12) publish(bytes) alone": lambda: pub_js.publish(js_bytes),
            "Imu fill+publish(msg)": lambda: pub_imu.publish(cv.imu_to_msg(reading, out=imu_msg)),
            "Imu ImuReading+fill+publish": lambda: pub_imu.publish(
                cv.imu_to_msg(ImuReading(5, "base_link", q, w, a), out=imu_msg)
            ),
            "Imu encode+publish(bytes)": lambda: pub_imu.publish(imu_enc.encode(5, q, w, a)),
            "Imu publish(msg) alone": lambda: pub_imu.publish(imu_msg),
            "Imu publish(bytes) alone": lambda: pub_imu.publish(imu_bytes),
            "JointState(12) deserialize+convert": lambda: cv.joint_state_to_named(
                deserialize_message(js_bytes, JointState)
            ),
            "JointState(12) decode": lambda: decode_joint_state(js_bytes),
            "Imu deserialize+convert": lambda: cv.imu_from_msg(deserialize_message(imu_bytes, Imu)),
            "Imu decode": lambda: decode_imu(imu_bytes),
        }
        number = 1000
        best = dict.fromkeys(cases, math.inf)
        for _ in range(9):
            for label, fn in cases.items():
                best[label] = min(best[label], timeit.timeit(fn, number=number) / number * 1e6)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    with capsys.disabled():
        print(f"\ncdr timing per message [us], best of 9 interleaved rounds x {number}:")
        for label, t in best.items():
            print(f"  {label:42s} {t:8.2f}")
