"""Typed input errors and the :class:`NamedArrays` value (ROS-free).

Every rejection of bad input raises a subclass of :class:`InvalidInputError` (itself a
``ValueError``), so a node can catch one type, log one line, count it on ``/diagnostics`` and keep
running.  Joint data are looked up by joint name, never by position in an array.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
JointField = Literal["position", "velocity", "effort"]
JOINT_FIELDS: tuple[JointField, ...] = ("position", "velocity", "effort")
_FLOAT64 = np.dtype(np.float64)
_SUM_TEST_MAX_LEN = 64
"""Longest 1-D array whose finiteness :func:`finite_array` tests by a Python sum (faster below)."""


class InvalidInputError(ValueError):
    """Base class of every rejected input (malformed, non-finite, wrong names or frame).

    ``fault`` names the kind of rejection in the per-cause logs and ``/diagnostics``
    (:class:`wip_msgs_py.rejections.InputGuard`); ``detail`` is the message.
    """

    fault: str = "invalid"

    @property
    def detail(self) -> str:
        """The rejection in one line."""
        return str(self)


class NonFiniteValueError(InvalidInputError):
    """A value is NaN or infinite."""

    fault = "non_finite"


class LengthMismatchError(InvalidInputError):
    """Arrays that must have matching lengths (or a fixed shape) do not."""

    fault = "malformed"


class UnknownJointError(InvalidInputError):
    """A joint name is not one of the names this consumer knows."""

    fault = "unknown_joint"


class MissingJointError(InvalidInputError):
    """A joint name that this consumer requires is absent."""

    fault = "missing_joint"


class DuplicateJointError(InvalidInputError):
    """A joint name appears more than once."""

    fault = "duplicate_joint"


class WrongFrameError(InvalidInputError):
    """A message is expressed in a frame other than the one required."""

    fault = "wrong_frame"


class InvalidQuaternionError(InvalidInputError):
    """A quaternion is zero or far from unit norm."""

    fault = "bad_quaternion"


def finite_array(what: str, values: ArrayLike, shape: tuple[int, ...] | None = None) -> FloatArray:
    """Return ``values`` as a new float64 array, checking finiteness and optionally the shape.

    A float64 ndarray is copied once (memory layout kept); anything else goes through
    ``np.array``.  A short 1-D array is tested with one Python float sum: a finite sum proves
    every element finite (NaN and +-Inf propagate through additions, and Python floats raise no
    numpy floating-point warnings); only a non-finite sum, which finite values also give by
    overflowing, and longer or multi-dimensional arrays pay for the element-wise check.

    Raises:
        LengthMismatchError: not numeric, or the shape differs from ``shape``.
        NonFiniteValueError: any element is NaN or infinite.
    """
    if type(values) is np.ndarray and values.dtype is _FLOAT64:
        arr = values.copy(order="K")
    else:
        try:
            arr = np.array(values, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise LengthMismatchError(f"{what}: not a numeric array ({exc})") from exc
    if shape is not None and arr.shape != shape:
        raise LengthMismatchError(f"{what}: expected shape {shape}, got {arr.shape}")
    short = arr.ndim == 1 and arr.shape[0] <= _SUM_TEST_MAX_LEN
    if not (short and math.isfinite(sum(arr.tolist()))) and not np.isfinite(arr).all():
        bad = np.flatnonzero(~np.isfinite(arr.ravel()))
        raise NonFiniteValueError(f"{what}: non-finite value(s) at flat index {bad.tolist()}")
    return arr


def finite_scalar(what: str, value: float) -> float:
    """Return ``value`` as ``float``; raise :class:`NonFiniteValueError` if NaN/Inf."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{what}: not a number ({value!r})") from exc
    if not np.isfinite(v):
        raise NonFiniteValueError(f"{what}: non-finite value {v!r}")
    return v


def require_frame(what: str, frame_id: str, expected: str) -> None:
    """Raise :class:`WrongFrameError` unless ``frame_id == expected`` (leading ``/`` ignored)."""
    if frame_id.lstrip("/") != expected.lstrip("/"):
        raise WrongFrameError(f"{what}: frame_id {frame_id!r}, expected {expected!r}")


_CHECKED_NAMES: dict[tuple[str, ...], None] = {}
"""Name tuples already found valid (a stream repeats the same names in every message)."""
_CHECKED_NAMES_MAX = 256


def check_names(what: str, names: Iterable[str]) -> tuple[str, ...]:
    """Return names as a tuple; raise on empty or duplicate names."""
    out = names if type(names) is tuple else tuple(names)
    try:
        if out in _CHECKED_NAMES:
            return out
    except TypeError:  # an unhashable entry: not a name, rejected or converted below
        pass
    out = tuple(str(n) for n in out)
    if any(not n for n in out):
        raise UnknownJointError(f"{what}: empty joint name in {list(out)}")
    if len(set(out)) != len(out):
        dups = sorted({n for n in out if out.count(n) > 1})
        raise DuplicateJointError(f"{what}: duplicate joint name(s) {dups}")
    if len(_CHECKED_NAMES) >= _CHECKED_NAMES_MAX:
        _CHECKED_NAMES.clear()
    _CHECKED_NAMES[out] = None
    return out


def check_known(what: str, names: Iterable[str], known: Collection[str]) -> None:
    """Raise :class:`UnknownJointError` if any of ``names`` is not in ``known``."""
    unknown = [n for n in names if n not in known]
    if unknown:
        raise UnknownJointError(f"{what}: unknown joint name(s) {unknown}")


def check_present(what: str, names: Collection[str], required: Iterable[str]) -> None:
    """Raise :class:`MissingJointError` if any of ``required`` is not in ``names``."""
    missing = [n for n in required if n not in names]
    if missing:
        raise MissingJointError(f"{what}: missing joint name(s) {missing}")


def _empty() -> FloatArray:
    return np.zeros(0)


@dataclass(frozen=True, eq=False)
class NamedArrays:
    """Joint names with optional position / velocity / effort arrays (a JointState, ROS-free).

    Each array is either empty (field absent) or as long as ``names``.  All values are finite and
    names are unique; both are checked on construction.  Units are the joint's SI units
    (rad or m, rad/s or m/s, N m or N).

    Attributes:
        names: joint names, unique.
        position: positions, ``len(names)`` or empty.
        velocity: velocities, ``len(names)`` or empty.
        effort: efforts, ``len(names)`` or empty.
        stamp_ns: time stamp [integer ns of sim time]; 0 when unknown.
        frame_id: the header's frame id, usually empty for joint data.
    """

    names: tuple[str, ...]
    position: FloatArray = field(default_factory=_empty)
    velocity: FloatArray = field(default_factory=_empty)
    effort: FloatArray = field(default_factory=_empty)
    stamp_ns: int = 0
    frame_id: str = ""

    def __post_init__(self) -> None:
        d = self.__dict__  # frozen: store checked values here (faster than object.__setattr__)
        d["names"] = names = check_names("joint names", self.names)
        n = len(names)
        for fname in JOINT_FIELDS:
            arr = finite_array(fname, d[fname])
            if arr.ndim != 1 or arr.shape[0] not in (0, n):
                raise LengthMismatchError(
                    f"{fname}: length {arr.shape} does not match {n} joint name(s)"
                )
            arr.setflags(write=False)
            d[fname] = arr
        d["stamp_ns"] = int(self.stamp_ns)

    @functools.cached_property
    def _index(self) -> dict[str, int]:
        """``{name: position}``, built on the first look-up by name."""
        return {name: i for i, name in enumerate(self.names)}

    @classmethod
    def from_mapping(
        cls,
        position: Mapping[str, float] | None = None,
        velocity: Mapping[str, float] | None = None,
        effort: Mapping[str, float] | None = None,
        *,
        names: Sequence[str] | None = None,
        stamp_ns: int = 0,
    ) -> NamedArrays:
        """Build from ``{joint: value}`` mappings; every given mapping must cover ``names``.

        ``names`` defaults to the keys of the first mapping given, in insertion order.
        """
        given = [m for m in (position, velocity, effort) if m is not None]
        if names is None:
            names = tuple(given[0]) if given else ()
        names = check_names("joint names", names)
        arrays: list[FloatArray] = []
        for fname, m in zip(JOINT_FIELDS, (position, velocity, effort), strict=True):
            if m is None:
                arrays.append(_empty())
                continue
            check_known(fname, m.keys(), names)
            check_present(fname, m.keys(), names)
            arrays.append(np.array([m[n] for n in names], dtype=float))
        pos, vel, eff = arrays
        return cls(names, pos, vel, eff, stamp_ns=stamp_ns)

    def __len__(self) -> int:
        return len(self.names)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def has(self, fname: JointField) -> bool:
        """True if field ``fname`` is present (non-empty, or there are no joints at all)."""
        return getattr(self, fname).shape[0] == len(self.names)

    def index(self, name: str) -> int:
        """Position of joint ``name``; raise :class:`UnknownJointError` if absent."""
        try:
            return self._index[name]
        except KeyError:
            raise UnknownJointError(f"unknown joint name {name!r}") from None

    def _field(self, fname: JointField) -> FloatArray:
        arr: FloatArray = getattr(self, fname)
        if arr.shape[0] != len(self.names):
            raise LengthMismatchError(f"{fname}: field absent (empty) for {len(self)} joint(s)")
        return arr

    def value(self, fname: JointField, name: str) -> float:
        """Value of field ``fname`` for joint ``name``."""
        return float(self._field(fname)[self.index(name)])

    def position_of(self, name: str) -> float:
        """Position of joint ``name``."""
        return self.value("position", name)

    def velocity_of(self, name: str) -> float:
        """Velocity of joint ``name``."""
        return self.value("velocity", name)

    def effort_of(self, name: str) -> float:
        """Effort of joint ``name``."""
        return self.value("effort", name)

    def select(self, fname: JointField, names: Sequence[str]) -> FloatArray:
        """Values of ``fname`` for ``names`` in that order; raise on a missing name or field."""
        check_present(fname, self._index, names)
        arr = self._field(fname)
        return arr[[self._index[n] for n in names]]

    def as_dict(self, fname: JointField) -> dict[str, float]:
        """``{joint: value}`` for field ``fname``."""
        arr = self._field(fname)
        return {n: float(v) for n, v in zip(self.names, arr, strict=True)}

    def reordered(
        self,
        required: Sequence[str],
        *,
        allow_extra: bool = True,
        require_fields: Iterable[JointField] = (),
    ) -> NamedArrays:
        """Return the same data over exactly ``required`` names, in that order.

        Args:
            required: the names wanted, in the wanted order.
            allow_extra: if False, a name outside ``required`` raises :class:`UnknownJointError`.
            require_fields: fields that must be present, else :class:`LengthMismatchError`.

        Raises:
            MissingJointError: a required name is absent.
            UnknownJointError: an extra name is present and ``allow_extra`` is False.
            LengthMismatchError: a field listed in ``require_fields`` is absent.
        """
        required = check_names("required names", required)
        if required == self.names:  # already in that order: the same (immutable) value
            for fname in require_fields:
                self._field(fname)
            return self
        if not allow_extra:
            check_known("joint names", self.names, required)
        check_present("joint names", self._index, required)
        for fname in require_fields:
            self._field(fname)
        idx = [self._index[n] for n in required]
        position, velocity, effort = (
            getattr(self, f)[idx] if self.has(f) and len(self) else _empty() for f in JOINT_FIELDS
        )
        return NamedArrays(
            required, position, velocity, effort, stamp_ns=self.stamp_ns, frame_id=self.frame_id
        )


def validate_command(
    command: NamedArrays, joint_names: Sequence[str], fname: JointField = "effort"
) -> FloatArray:
    """Validate a command over exactly ``joint_names`` and return ``fname`` in that order.

    Unknown names, missing names and an absent field are all rejected; values are known finite.
    """
    ordered = command.reordered(joint_names, allow_extra=False, require_fields=(fname,))
    return np.array(getattr(ordered, fname), dtype=float)
