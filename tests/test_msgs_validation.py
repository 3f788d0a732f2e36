"""wip_msgs_py ROS-free parts: names, NamedArrays validation, geometry, sim time, typed values."""

import math
import subprocess
import sys

import numpy as np
import pytest
from wip_msgs_py.geometry import (
    matrix_to_quat_wxyz,
    quat_wxyz_to_matrix,
    se3_from_position_quat,
    se3_to_position_quat,
    yaw_of_wxyz,
)
from wip_msgs_py.simtime import join_ns, ns_to_seconds, seconds_to_ns, split_ns
from wip_msgs_py.validation import (
    DuplicateJointError,
    InvalidInputError,
    InvalidQuaternionError,
    LengthMismatchError,
    MissingJointError,
    NamedArrays,
    NonFiniteValueError,
    UnknownJointError,
    WrongFrameError,
    require_frame,
    validate_command,
)
from wip_msgs_py.values import BalanceCommand, ComState, ImuReading, PoseValue, WipPlan

from wip_msgs_py import names


def test_every_input_error_is_an_invalid_input_error_and_a_value_error():
    for cls in (
        NonFiniteValueError,
        LengthMismatchError,
        UnknownJointError,
        MissingJointError,
        WrongFrameError,
        DuplicateJointError,
        InvalidQuaternionError,
    ):
        assert issubclass(cls, InvalidInputError)
    assert issubclass(InvalidInputError, ValueError)


def test_ros_free_modules_do_not_import_rclpy():
    code = (
        "import sys\n"
        "import wip_msgs_py.names, wip_msgs_py.validation, wip_msgs_py.sync, "
        "wip_msgs_py.geometry, wip_msgs_py.values, wip_msgs_py.simtime, wip_msgs_py.cdr\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in "
        "('rclpy', 'sensor_msgs', 'std_msgs', 'builtin_interfaces', 'rosidl_parser')]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=30)


def test_names_match_contract():
    assert names.COM_STATE_JOINTS == ("x", "psi", "theta", "x0", "y0")
    assert names.PLAN_JOINTS[:3] == ("x", "psi", "theta")
    assert set(names.TOPIC_TYPE_NAMES) == set(names.ALL_TOPICS)
    # The 15 topics of the contract table plus the documented extension /wip/replan_request.
    assert len(set(names.ALL_TOPICS)) == 17 and names.REPLAN_REQUEST in names.ALL_TOPICS
    assert names.PLAN_PENDING in names.ALL_TOPICS
    # relative in code, so a namespace moves them; the contract table's names at the root
    assert names.EFFORT_COMMAND == "wbc/effort_command"
    assert names.resolve_topic(names.EFFORT_COMMAND) == "/wbc/effort_command"
    assert names.resolve_topic(names.EFFORT_COMMAND, "/robot1") == "/robot1/wbc/effort_command"
    assert [t for t in names.ALL_TOPICS if t.startswith("/")] == [names.CLOCK]
    assert names.resolve_topic(names.CLOCK, "/robot1") == "/clock"
    assert names.ODOM_FRAME == "odom" and names.BASE_LINK_FRAME == "base_link"


def test_named_arrays_lookup_by_name_and_reorder():
    na = NamedArrays(("b", "a", "c"), [2.0, 1.0, 3.0], [20.0, 10.0, 30.0])
    assert na.position_of("a") == 1.0 and na.velocity_of("c") == 30.0
    assert not na.has("effort") and na.has("position")
    r = na.reordered(("a", "b"))
    assert r.names == ("a", "b")
    np.testing.assert_array_equal(r.position, [1.0, 2.0])
    np.testing.assert_array_equal(r.velocity, [10.0, 20.0])
    np.testing.assert_array_equal(na.select("position", ["c", "a"]), [3.0, 1.0])
    assert na.as_dict("position") == {"b": 2.0, "a": 1.0, "c": 3.0}
    with pytest.raises(UnknownJointError):
        na.position_of("zz")
    with pytest.raises(LengthMismatchError):
        na.effort_of("a")
    with pytest.raises(MissingJointError):
        na.reordered(("a", "d"))
    with pytest.raises(UnknownJointError):
        na.reordered(("a", "b"), allow_extra=False)
    with pytest.raises(LengthMismatchError):
        na.reordered(("a", "b"), require_fields=("effort",))
    assert na.position.flags.writeable is False


def test_named_arrays_from_mapping():
    na = NamedArrays.from_mapping(position={"q1": 0.1, "q2": 0.2}, effort={"q2": 2.0, "q1": 1.0})
    assert na.names == ("q1", "q2") and na.effort_of("q1") == 1.0
    with pytest.raises(MissingJointError):
        NamedArrays.from_mapping(position={"q1": 0.1, "q2": 0.2}, effort={"q1": 1.0})
    with pytest.raises(UnknownJointError):
        NamedArrays.from_mapping(position={"q1": 0.1}, effort={"q1": 1.0, "q9": 1.0})


@pytest.mark.parametrize(
    "kwargs, err",
    [
        ({"names": ("a", "b"), "position": [1.0, math.nan]}, NonFiniteValueError),
        ({"names": ("a", "b"), "velocity": [1.0, math.inf]}, NonFiniteValueError),
        ({"names": ("a", "b"), "effort": [-math.inf, 0.0]}, NonFiniteValueError),
        ({"names": ("a", "b"), "position": [1.0]}, LengthMismatchError),
        ({"names": ("a", "b"), "effort": [1.0, 2.0, 3.0]}, LengthMismatchError),
        ({"names": ("a", "a"), "position": [1.0, 2.0]}, DuplicateJointError),
        ({"names": ("a", ""), "position": [1.0, 2.0]}, UnknownJointError),
        ({"names": ("a",), "position": [[1.0]]}, LengthMismatchError),
        ({"names": ("a",), "position": ["x"]}, LengthMismatchError),
    ],
)
def test_named_arrays_rejects_bad_input(kwargs, err):
    with pytest.raises(err):
        NamedArrays(**kwargs)


def test_validate_command_orders_by_name_rejects_missing_unknown_or_wrong_field():
    joints = ("w_l", "w_r", "waist")
    cmd = NamedArrays(("waist", "w_r", "w_l"), effort=[3.0, 2.0, 1.0])
    np.testing.assert_array_equal(validate_command(cmd, joints), [1.0, 2.0, 3.0])
    with pytest.raises(MissingJointError):
        validate_command(NamedArrays(("w_l", "w_r"), effort=[1.0, 2.0]), joints)
    with pytest.raises(UnknownJointError):
        validate_command(NamedArrays((*joints, "x"), effort=[1.0, 2.0, 3.0, 4.0]), joints)
    with pytest.raises(LengthMismatchError):
        validate_command(NamedArrays(joints, position=[1.0, 2.0, 3.0]), joints)


def test_require_frame_accepts_a_leading_slash_and_rejects_another_frame():
    require_frame("pose", "odom", "odom")
    require_frame("pose", "/odom", "odom")
    with pytest.raises(WrongFrameError):
        require_frame("pose", "base_link", "odom")


def test_quaternion_matrix_round_trip():
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        R = quat_wxyz_to_matrix(q)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(matrix_to_quat_wxyz(R), q, atol=1e-12)
    # 90 deg about z: x axis -> y axis
    qz = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]
    np.testing.assert_allclose(quat_wxyz_to_matrix(qz) @ [1.0, 0, 0], [0, 1.0, 0], atol=1e-12)
    assert yaw_of_wxyz(qz) == pytest.approx(math.pi / 2)
    # 180 deg rotations hit the non-trace branches
    for q in ([0.0, 1.0, 0, 0], [0.0, 0, 1.0, 0], [0.0, 0, 0, 1.0]):
        np.testing.assert_allclose(
            np.abs(matrix_to_quat_wxyz(quat_wxyz_to_matrix(q))), q, atol=1e-12
        )


def test_se3_round_trip_and_bad_quaternions():
    q = np.array([0.9, 0.1, -0.3, 0.2])
    q /= np.linalg.norm(q)
    T = se3_from_position_quat([1.0, 2.0, 3.0], q)
    p, q2 = se3_to_position_quat(T)
    np.testing.assert_allclose(p, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(q2, q, atol=1e-12)
    with pytest.raises(InvalidQuaternionError):
        quat_wxyz_to_matrix([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(InvalidQuaternionError):
        quat_wxyz_to_matrix([2.0, 0.0, 0.0, 0.0])
    with pytest.raises(NonFiniteValueError):
        quat_wxyz_to_matrix([math.nan, 0.0, 0.0, 1.0])
    with pytest.raises(LengthMismatchError):
        se3_to_position_quat(np.zeros((4, 4)))
    with pytest.raises(LengthMismatchError):
        matrix_to_quat_wxyz(np.diag([1.0, 1.0, -1.0]))


def test_sim_time_integer_ns():
    assert seconds_to_ns(0.0) == 0
    # 1000 control periods of 0.01 s accumulate float error; integer ns do not
    assert seconds_to_ns(sum([0.01] * 1000)) == 10 * 10**9
    assert split_ns(1_500_000_001) == (1, 500_000_001)
    assert join_ns(*split_ns(123_456_789_012)) == 123_456_789_012
    assert ns_to_seconds(2_500_000_000) == 2.5
    with pytest.raises(ValueError):
        seconds_to_ns(math.nan)


def test_typed_values_validate():
    ImuReading(0, "base_link", [1.0, 0, 0, 0], [0, 0, 0], [0, 0, 9.81])
    with pytest.raises(NonFiniteValueError):
        ImuReading(0, "base_link", [1.0, 0, 0, 0], [0, math.nan, 0], [0, 0, 9.81])
    with pytest.raises(LengthMismatchError):
        ImuReading(0, "base_link", [1.0, 0, 0, 0], [0, 0], [0, 0, 9.81])
    with pytest.raises(InvalidQuaternionError):
        PoseValue(0, "odom", [0, 0, 0], [0.0, 0, 0, 0])
    with pytest.raises(NonFiniteValueError):
        BalanceCommand(0, 0.0, math.inf, 0.0)
    c = ComState(5, [1, 0.5, 0.1, 2, 0.2, 0.3, 4, 5])
    assert (c.x, c.psi, c.theta, c.x_dot, c.psi_dot, c.theta_dot, c.x0, c.y0) == (
        1,
        0.5,
        0.1,
        2,
        0.2,
        0.3,
        4,
        5,
    )
    cp = ComState(5, [1, 0.1, 2, 0.3], planar=True)
    assert cp.psi == 0.0 and cp.x0 == 1.0 and cp.theta_dot == 0.3
    with pytest.raises(LengthMismatchError):
        ComState(0, [1.0, 2.0, 3.0, 4.0])
    with pytest.raises(LengthMismatchError):
        WipPlan(0, "odom", [0.0, 0.0], np.zeros((2, 8)), np.zeros((2, 2)))
    with pytest.raises(LengthMismatchError):
        WipPlan(0, "odom", [0.0, 0.1], np.zeros((2, 8)), np.zeros((1, 2)))
    pose = PoseValue.from_matrix(7, "odom", se3_from_position_quat([1, 2, 3], [1.0, 0, 0, 0]))
    np.testing.assert_allclose(pose.as_matrix()[:3, 3], [1, 2, 3])


def test_finite_array_fast_paths_keep_semantics():
    import warnings

    from wip_msgs_py.validation import finite_array

    src = np.array([1.0, 2.0, 3.0])
    out = finite_array("v", src, (3,))
    assert out is not src and not np.shares_memory(out, src) and out.dtype == np.float64
    out[0] = 9.0  # a new, writable copy: the caller decides to freeze it
    assert src[0] == 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the sum test raises no floating-point warnings
        big = finite_array("v", [1e308, 1e308, -1e308])  # finite, but the sum overflows
        np.testing.assert_array_equal(big, [1e308, 1e308, -1e308])
        for bad, idx in (
            ([math.inf, -math.inf], "[0, 1]"),
            ([1.0, math.nan], "[1]"),
            ([math.inf], "[0]"),
            ([-math.inf, 1e308], "[0]"),
            ([0.0, math.nan, 1.0, math.inf], "[1, 3]"),
        ):
            with pytest.raises(NonFiniteValueError) as err:
                finite_array("v", np.array(bad))
            assert str(err.value) == f"v: non-finite value(s) at flat index {idx}"
            with pytest.raises(NonFiniteValueError):
                finite_array("v", bad)  # a list: the np.array path
    long = np.zeros(200)
    long[150] = math.nan
    with pytest.raises(NonFiniteValueError, match=r"\[150\]"):
        finite_array("v", long)
    grid = np.asfortranarray(np.arange(6.0).reshape(2, 3))
    g = finite_array("g", grid, (2, 3))
    assert g.flags.f_contiguous and not np.shares_memory(g, grid)  # layout kept, as np.array
    grid[0, 1] = math.inf
    with pytest.raises(NonFiniteValueError, match=r"\[1\]"):
        finite_array("g", grid)
    for other in (np.array([1, 2], dtype=np.int32), np.array([1.0, 2.0], dtype=">f8")):
        conv = finite_array("o", other)
        assert conv.dtype == np.float64 and conv.tolist() == [1.0, 2.0]
    assert finite_array("e", []).shape == (0,) and finite_array("s", 2.5).shape == ()
    with pytest.raises(NonFiniteValueError):
        finite_array("s", np.float64(math.nan))
    with pytest.raises(LengthMismatchError, match="expected shape"):
        finite_array("v", src, (4,))


def test_values_store_new_read_only_copies():
    q, w, a = np.array([1.0, 0, 0, 0]), np.array([0.1, 0.2, 0.3]), np.array([0.0, 0, 9.81])
    r = ImuReading(5, "base_link", q, w, a)
    for arr, src in (
        (r.orientation_wxyz, q),
        (r.angular_velocity_rad_s, w),
        (r.linear_acceleration_m_s2, a),
    ):
        assert not arr.flags.writeable and not np.shares_memory(arr, src)
    p = np.array([1.0, 2.0])
    na = NamedArrays(("a", "b"), p, effort=p)
    assert not np.shares_memory(na.position, p) and not na.effort.flags.writeable
    p[0] = 5.0
    assert na.position_of("a") == 1.0
    with pytest.raises(AttributeError):
        na.stamp_ns = 3  # type: ignore[misc]


def _finite_array_reference(what, values, shape=None):
    """The element-wise definition finite_array must keep (its implementation before the fast
    paths)."""
    try:
        arr = np.array(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise LengthMismatchError(f"{what}: not a numeric array ({exc})") from exc
    if shape is not None and arr.shape != shape:
        raise LengthMismatchError(f"{what}: expected shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        bad = np.flatnonzero(~np.isfinite(arr.ravel()))
        raise NonFiniteValueError(f"{what}: non-finite value(s) at flat index {bad.tolist()}")
    return arr


def _outcome(fn, *args):
    try:
        out = fn(*args)
    except InvalidInputError as exc:
        return type(exc), str(exc)
    return out.dtype, out.shape, out.tobytes(), out.flags.c_contiguous


def test_finite_array_equals_the_element_wise_definition():
    from wip_msgs_py.validation import finite_array

    rng = np.random.default_rng(23)
    specials = [math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0]
    for _ in range(2000):
        shape = [(), (0,), (int(rng.integers(1, 80)),), (int(rng.integers(1, 5)), 3)][
            int(rng.integers(4))
        ]
        arr = rng.normal(size=shape) * 10.0 ** rng.integers(-5, 300)
        for _ in range(int(rng.integers(0, 3))):
            if arr.size:
                arr.flat[int(rng.integers(arr.size))] = specials[int(rng.integers(6))]
        kind = int(rng.integers(4))
        with np.errstate(over="ignore"):  # float32: large values become inf (and are rejected)
            values = [arr, arr.tolist(), arr.astype(np.float32), arr.T][kind]
        want = shape if rng.random() < 0.5 else None
        assert _outcome(finite_array, "x", values, want) == _outcome(
            _finite_array_reference, "x", values, want
        )
