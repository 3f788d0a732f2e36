"""Scenario files (``config/scenarios/<name>.yaml``): robot, duration, initial pose, targets, goal,
pushes.  ROS-free: read by ``bringup`` (DDS stack) and by in-process runners alike.

File format (every key optional except ``name``; SI units, angles in rad)::

    name: reach
    description: free text
    robot: krang                  # krang | krang_planar
    duration_s: 4.0               # sim seconds
    control_period_s: 0.01        # effort command period (sim and wbc)
    initial:
      base_pitch: null            # null: the simulator's balanced pitch
      joints: {JWaist: 1.0}       # body joint positions; others the simulator's default
    tray: false
    cup: false
    hand_targets:                 # operational-space targets for the wbc
      - hand: left                # left | right (planar robot: its one hand is "left")
        time_s: 0.0
        offset_m: [0.1, 0.0, 0.0] # added to the hand's initial position, frame 0 axes
    goals:                        # /goal_pose (odom frame, yaw only)
      - {time_s: 0.0, x: 1.0, y: 0.0, yaw: 0.0}
    pushes:                       # external forces on a body's COM
      - {time_s: 1.0, force_n: [40.0, 0.0, 0.0], duration_s: 0.2, body: base_link}
    expect:                       # pass criteria checked by bringup's summary
      max_abs_theta_rad: 0.3
      falls: 0

Events at ``time_s = 0`` are delivered before the simulation starts, so lockstep runs of a
scenario are reproducible; later goals and hand targets are published when the sim clock
reaches them (the step they take effect at then depends on DDS delivery).  Pushes are sim
parameters and always act at the first control step at or after their time.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml
from wip_msgs_py.paths import config_path

if TYPE_CHECKING:
    from wip_sim_bridge.sim.simulator import Simulator

ROBOTS = ("krang", "krang_planar")
HANDS = ("left", "right")


class ScenarioError(ValueError):
    """A scenario file that cannot be used (unknown key, bad value, missing file)."""


@dataclass(frozen=True)
class HandTarget:
    """A hand position target: ``offset_m`` from the hand's initial position (frame-0 axes)."""

    hand: str
    time_s: float
    offset_m: tuple[float, float, float]


@dataclass(frozen=True)
class Goal:
    """A ``/goal_pose`` in ``odom``: position ``(x, y)`` and heading ``yaw``."""

    time_s: float
    x: float
    y: float = 0.0
    yaw: float = 0.0


@dataclass(frozen=True)
class Push:
    """An external force [N, odom axes] on ``body``'s COM for ``duration_s``."""

    time_s: float
    force_n: tuple[float, float, float]
    duration_s: float
    body: str = "base_link"


@dataclass(frozen=True)
class Scenario:
    """A parsed scenario file; see the module docstring."""

    name: str
    description: str = ""
    robot: str = "krang"
    duration_s: float = 4.0
    control_period_s: float = 0.01
    initial_base_pitch: float | None = None
    initial_joints: dict[str, float] = field(default_factory=dict)
    tray: bool = False
    cup: bool = False
    hand_targets: tuple[HandTarget, ...] = ()
    goals: tuple[Goal, ...] = ()
    pushes: tuple[Push, ...] = ()
    expect: dict[str, float] = field(default_factory=dict)
    source: str = ""

    @property
    def planar(self) -> bool:
        """True for the planar robot."""
        return self.robot == "krang_planar"

    def with_overrides(self, **changes: Any) -> Scenario:
        """A copy with some fields replaced (``None`` values are ignored); re-validated."""
        data = {k: getattr(self, k) for k in self.__dataclass_fields__}
        data.update({k: v for k, v in changes.items() if v is not None})
        out = Scenario(**data)
        out.validate()
        return out

    def validate(self) -> None:
        """Raise :class:`ScenarioError` on an inconsistent scenario."""
        if self.robot not in ROBOTS:
            raise ScenarioError(f"robot must be one of {ROBOTS}, got {self.robot!r}")
        if not (self.duration_s > 0 and math.isfinite(self.duration_s)):
            raise ScenarioError(f"duration_s must be > 0, got {self.duration_s}")
        if not (self.control_period_s > 0 and math.isfinite(self.control_period_s)):
            raise ScenarioError(f"control_period_s must be > 0, got {self.control_period_s}")
        for t in self.hand_targets:
            if t.hand not in HANDS:
                raise ScenarioError(f"hand must be one of {HANDS}, got {t.hand!r}")
            if self.planar and t.hand != "left":
                raise ScenarioError("the planar robot has one hand: use hand: left")
        events: tuple[HandTarget | Goal | Push, ...] = (
            *self.hand_targets,
            *self.goals,
            *self.pushes,
        )
        for ev in events:
            if not (ev.time_s >= 0 and math.isfinite(ev.time_s)):
                raise ScenarioError(f"event time must be >= 0: {ev}")
        if self.planar and any(g.y != 0.0 or g.yaw != 0.0 for g in self.goals):
            raise ScenarioError("planar robot: goals have y = 0 and yaw = 0")

    def sim_parameters(self) -> dict[str, Any]:
        """``sim_node`` parameters of this scenario (robot, period, initial pose, scene, pushes)."""
        p: dict[str, Any] = {
            "robot": self.robot,
            "control_period": float(self.control_period_s),
            "tray": bool(self.tray),
            "cup": bool(self.cup),
            "initial_base_pitch": (
                math.nan if self.initial_base_pitch is None else float(self.initial_base_pitch)
            ),
        }
        if self.initial_joints:
            p["initial_joint_names"] = list(self.initial_joints)
            p["initial_joint_positions"] = [float(v) for v in self.initial_joints.values()]
        if self.pushes:
            bodies = {push.body for push in self.pushes}
            if len(bodies) != 1:
                raise ScenarioError(f"sim_node pushes act on one body; scenario has {bodies}")
            p["push_body"] = bodies.pop()
            p["push_start_times"] = [float(push.time_s) for push in self.pushes]
            p["push_forces"] = [float(f) for push in self.pushes for f in push.force_n]
            p["push_durations"] = [float(push.duration_s) for push in self.pushes]
        return p


_TOP_KEYS = {
    "name",
    "description",
    "robot",
    "duration_s",
    "control_period_s",
    "initial",
    "tray",
    "cup",
    "hand_targets",
    "goals",
    "pushes",
    "expect",
}


def _vec3(value: Any, what: str) -> tuple[float, float, float]:
    try:
        v = tuple(float(x) for x in value)
    except TypeError as exc:
        raise ScenarioError(f"{what} must be 3 numbers, got {value!r}") from exc
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise ScenarioError(f"{what} must be 3 finite numbers, got {value!r}")
    return v


def _events(items: Any, cls: type, what: str) -> tuple[Any, ...]:
    out = []
    for item in items or []:
        if not isinstance(item, Mapping):
            raise ScenarioError(f"{what}: each entry is a mapping, got {item!r}")
        item = dict(item)
        for key in ("offset_m", "force_n"):
            if key in item:
                item[key] = _vec3(item[key], f"{what}.{key}")
        try:
            out.append(cls(**item))
        except TypeError as exc:
            raise ScenarioError(f"{what}: {exc}") from exc
    return tuple(sorted(out, key=lambda e: e.time_s))


def parse_scenario(data: Mapping[str, Any], source: str = "") -> Scenario:
    """Build a :class:`Scenario` from a parsed YAML mapping."""
    if not isinstance(data, Mapping) or "name" not in data:
        raise ScenarioError(f"{source or 'scenario'}: a mapping with a 'name' key is required")
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ScenarioError(f"{source or 'scenario'}: unknown keys {sorted(unknown)}")
    initial = dict(data.get("initial") or {})
    unknown = set(initial) - {"base_pitch", "joints"}
    if unknown:
        raise ScenarioError(f"initial: unknown keys {sorted(unknown)}")
    pitch = initial.get("base_pitch")
    sc = Scenario(
        name=str(data["name"]),
        description=str(data.get("description", "")).strip(),
        robot=str(data.get("robot", "krang")),
        duration_s=float(data.get("duration_s", 4.0)),
        control_period_s=float(data.get("control_period_s", 0.01)),
        initial_base_pitch=None if pitch is None else float(pitch),
        initial_joints={str(k): float(v) for k, v in (initial.get("joints") or {}).items()},
        tray=bool(data.get("tray", False)),
        cup=bool(data.get("cup", False)),
        hand_targets=_events(data.get("hand_targets"), HandTarget, "hand_targets"),
        goals=_events(data.get("goals"), Goal, "goals"),
        pushes=_events(data.get("pushes"), Push, "pushes"),
        expect={str(k): float(v) for k, v in (data.get("expect") or {}).items()},
        source=source,
    )
    sc.validate()
    return sc


def scenario_path(name_or_path: str | Path) -> Path:
    """A scenario file: an existing path, or ``config/scenarios/<name>.yaml``."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") and p.is_file():
        return p
    try:
        return config_path("scenarios", f"{name_or_path}.yaml")
    except FileNotFoundError as exc:
        raise ScenarioError(f"no scenario {name_or_path!r}: {exc}") from exc


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Read and validate a scenario by name (``config/scenarios``) or path."""
    path = scenario_path(name_or_path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: {exc}") from exc
    return parse_scenario(data, source=str(path))


def scenario_names() -> list[str]:
    """Names of the scenarios shipped in ``config/scenarios``."""
    try:
        return sorted(p.stem for p in config_path("scenarios").glob("*.yaml"))
    except FileNotFoundError:
        return []


def end_effector_of(robot: str, hand: str) -> str:
    """Scenario hand name -> the model's end-effector frame (planar: its one ``hand``)."""
    return "hand" if robot == "krang_planar" else f"{hand}_hand"


def initial_hand_poses(sc: Scenario) -> dict[str, Any]:
    """4x4 pose in frame 0 of every end effector at the scenario's initial state (the pose the
    wbc latches as its target at its first tick), from the simulator's initial configuration
    and the full-body model."""
    from wip_wbc.model import FullBodyModel

    model = FullBodyModel.load(sc.robot)
    terms = model.compute(model.create_data(), scenario_simulator(sc).full_state())
    return {ee: terms.frames[ee].pose_in_frame0.copy() for ee in model.end_effectors}


def hand_target_pose(sc: Scenario, target: HandTarget, initial: Mapping[str, Any]) -> Any:
    """4x4 frame-0 target of a scenario hand event: the initial pose moved by ``offset_m``."""
    T = initial[end_effector_of(sc.robot, target.hand)].copy()
    T[:3, 3] += target.offset_m
    return T


# --- the scene and the controllers' payload at the start ----------------------------------------

PAYLOAD_BODIES = {"none": (), "tray": ("tray",), "tray_and_cup": ("tray", "cup")}
"""``payload_model`` choices: the scene bodies the controllers' model carries in the hand."""


def scenario_simulator(sc: Scenario, physics_dt_s: float = 0.001) -> Simulator:
    """The scenario's scene at its start: robot, tray and cup, initial pose."""
    from wip_sim_bridge.sim.simulator import SimOptions, Simulator  # MuJoCo: import late

    return Simulator(
        SimOptions(
            robot=sc.robot,
            physics_dt=physics_dt_s,
            tray=sc.tray or sc.cup,
            cup=sc.cup,
            initial_body_joints=dict(sc.initial_joints) or None,
            initial_base_pitch=sc.initial_base_pitch,
        )
    )


def scene_payload_bodies(sc: Scenario, payload_model: str) -> tuple[str, ...]:
    """The scene bodies of ``PAYLOAD_BODIES[payload_model]`` that the scenario has."""
    bodies = PAYLOAD_BODIES[payload_model] if (sc.tray or sc.cup) else ()
    return tuple(b for b in bodies if b != "cup" or sc.cup)


def payload_frame(model: Any) -> str:
    """The hand that carries the tray: the planar robot's one hand, Krang's left."""
    return "hand" if model.planar else "left_hand"


def start_parameters(sc: Scenario) -> tuple[dict[str, Any], dict[str, float]]:
    """``(wbc_node payload parameters, simplified-model parameters)`` of the scenario's start,
    as the experiments' controllers have them (``payload_model: tray_and_cup``,
    ``simplified_model: lumped``): the tray and cup measured in the hand frame, and the
    simplified model lumped from the full model carrying them.  No tray: no payload."""
    from wip_planner.params import WipParameters
    from wip_wbc.model import FullBodyModel

    sim = scenario_simulator(sc)
    model = FullBodyModel.load(sc.robot)
    bodies = scene_payload_bodies(sc, "tray_and_cup")
    payload: dict[str, Any] = {}
    if bodies:
        hand = payload_frame(model)
        total = attach_payload(model, sim, bodies, hand)
        payload = {
            "payload_frame": hand,
            "payload_mass_kg": float(total.mass),
            "payload_com_m": [float(v) for v in total.lever],
            "payload_inertia_kgm2": [float(v) for v in total.inertia.reshape(-1)],
        }
    params, _ = WipParameters.from_lumped(model.lumped_body(sim.full_state()))
    return payload, params.as_dict()


def measure_payload(sim: Simulator, bodies: tuple[str, ...], hand: str) -> Any:
    """The scene bodies ``bodies`` as one rigid ``pinocchio.Inertia`` in the ``hand`` frame
    (mass, COM and inertia about it, at the simulator's current state; the cup is a free body in
    the simulation and counts as fixed where it rests)."""
    import mujoco
    import pinocchio as pin

    m, d = sim.model, sim.data
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    h = m.body(hand).id
    R_h, p_h = d.xmat[h].reshape(3, 3), d.xpos[h]
    total = pin.Inertia.Zero()
    for name in bodies:
        b = m.body(name).id
        R_i = d.ximat[b].reshape(3, 3)  # principal inertia frame in the world
        I_world = R_i @ np.diag(m.body_inertia[b]) @ R_i.T
        com_h = R_h.T @ (d.xipos[b] - p_h)
        total += pin.Inertia(float(m.body_mass[b]), com_h, R_h.T @ I_world @ R_h)
    return total


def attach_payload(model: Any, sim: Simulator, bodies: tuple[str, ...], hand: str) -> Any:
    """Attach the scene bodies ``bodies`` (:func:`measure_payload`) rigidly to the controllers'
    model in the ``hand`` frame (:meth:`FullBodyModel.attach_payload`), so eqs. 1-5 and the
    simplified model's lumped body carry the payload.  Returns what was attached (a zero
    inertia for no bodies)."""
    import pinocchio as pin

    if not bodies:
        return pin.Inertia.Zero()
    total = measure_payload(sim, bodies, hand)
    model.attach_payload(hand, float(total.mass), total.lever, total.inertia)
    return total
