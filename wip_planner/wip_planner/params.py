"""Physical parameters of the two-body simplified WIP model (paper section II-B).

The simplified model is a two-body tree: the two wheels (on one axle) and one rigid body that
lumps the whole upper body (base link, spine, torso, arms).  Frames follow REP-103: x forward
(heading), y left (along the axle, left wheel at +y), z up.  ``theta`` is the angle from vertical
of the line axle-midpoint -> body COM, positive when the COM leans forward (+x), i.e. a rotation
about +y.

``WipParameters.from_lumped_body`` re-parameterises the model from the numbers the full-body
model provides for a configuration (``FullBodyModel.lumped_body(state)``): body mass, COM
position and COM inertia in frame 0 (origin at the axle midpoint, x along the heading, z up).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wip_msgs_py import names

GRAVITY_MPS2 = 9.81


class LumpedTwoBody(Protocol):
    """The two-body model of section II-B that :meth:`WipParameters.from_lumped` reads:
    ``wip_wbc.model.LumpedBody`` is one (wip_planner does not import wip_wbc, which depends on
    it).  Masses [kg], COM position [m] and inertia about the COM [kg m^2] in frame 0, one
    wheel's inertias [kg m^2], ``n_wheels`` 2 (3-D) or 1 (planar, lumped), R and L [m]."""

    @property
    def body_mass(self) -> float: ...
    @property
    def com_in_frame0(self) -> NDArray[np.float64]: ...
    @property
    def inertia_about_com_in_frame0(self) -> NDArray[np.float64]: ...
    @property
    def wheel_mass(self) -> float: ...
    @property
    def n_wheels(self) -> int: ...
    @property
    def wheel_spin_inertia(self) -> float: ...
    @property
    def wheel_diametral_inertia(self) -> float: ...
    @property
    def wheel_radius(self) -> float: ...
    @property
    def axle_track(self) -> float: ...


@dataclass(frozen=True)
class WipParameters:
    """Two-body WIP parameters, SI units.

    Attributes:
        wheel_radius_m: wheel radius R.
        axle_track_m: distance L between the two wheel contact points.
        wheel_mass_kg: mass of ONE wheel.
        wheel_inertia_axial_kgm2: inertia of one wheel about its spin axis.
        wheel_inertia_diametral_kgm2: inertia of one wheel about a diameter (yaw contribution).
        body_mass_kg: mass m of the lumped body (everything but the wheels).
        com_distance_m: distance d from the axle midpoint to the body COM.
        body_inertia_roll_kgm2: body inertia about its COM, axis b1 (perpendicular to the COM
            line, in the sagittal plane; the x axis when theta = 0).
        body_inertia_pitch_kgm2: body inertia about its COM, axis b2 = y (pitch).
        body_inertia_yaw_kgm2: body inertia about its COM, axis b3 (along the COM line).
        body_inertia_xz_kgm2: product of inertia I_b1b3 (``I[0, 2]`` of the inertia tensor).
        gravity_mps2: gravitational acceleration g.
    """

    wheel_radius_m: float = 0.275
    axle_track_m: float = 0.715
    wheel_mass_kg: float = 4.66
    wheel_inertia_axial_kgm2: float = 0.176
    wheel_inertia_diametral_kgm2: float = 0.0906
    body_mass_kg: float = 152.7
    com_distance_m: float = 0.6
    body_inertia_roll_kgm2: float = 12.0
    body_inertia_pitch_kgm2: float = 12.0
    body_inertia_yaw_kgm2: float = 6.0
    body_inertia_xz_kgm2: float = 0.0
    gravity_mps2: float = GRAVITY_MPS2

    def __post_init__(self) -> None:
        positive = (
            "wheel_radius_m",
            "axle_track_m",
            "wheel_mass_kg",
            "wheel_inertia_axial_kgm2",
            "body_mass_kg",
            "com_distance_m",
            "body_inertia_pitch_kgm2",
            "gravity_mps2",
        )
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ValueError(f"WipParameters.{f.name} must be finite, got {value}")
            if f.name in positive and value <= 0.0:
                raise ValueError(f"WipParameters.{f.name} must be > 0, got {value}")

    @property
    def total_mass_kg(self) -> float:
        """Body plus both wheels."""
        return self.body_mass_kg + 2.0 * self.wheel_mass_kg

    def as_dict(self) -> dict[str, float]:
        """Plain dict (for YAML and ROS parameters)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> WipParameters:
        """Build from a dict; unknown keys raise ``KeyError`` (catches YAML typos)."""
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise KeyError(f"unknown WipParameters keys: {sorted(unknown)}")
        return cls(**{k: float(v) for k, v in values.items()})

    @classmethod
    def from_lumped_body(
        cls,
        body_mass_kg: float,
        com_position_frame0_m: ArrayLike,
        inertia_com_frame0_kgm2: ArrayLike,
        wheel_mass_kg: float,
        wheel_inertia_axial_kgm2: float,
        wheel_inertia_diametral_kgm2: float,
        wheel_radius_m: float,
        axle_track_m: float,
        gravity_mps2: float = GRAVITY_MPS2,
    ) -> tuple[WipParameters, float]:
        """Parameters from a lumped body given in frame 0 (section II-B, last paragraph).

        Frame 0: origin at the axle midpoint, x along the heading, y along the axle, z up (not
        pitched).  ``com_position_frame0_m`` = (cx, cy, cz) is the mass-weighted mean of the body
        links' COMs; the lateral offset cy is dropped (the model is symmetric).  Then
        d = sqrt(cx^2 + cz^2) and theta = atan2(cx, cz) (eq. 5 inverted).  The inertia is rotated
        into the COM-line frame b = R_y(theta)^T I0 R_y(theta); its roll-pitch and pitch-yaw
        products (which the planar-symmetric model cannot carry) are dropped, I_b1b3 is kept.

        Args:
            body_mass_kg: total mass of everything but the wheels.
            com_position_frame0_m: body COM in frame 0, shape (3,).
            inertia_com_frame0_kgm2: body inertia about its COM in frame 0 axes, shape (3, 3).
            wheel_mass_kg: mass of one wheel.
            wheel_inertia_axial_kgm2: one wheel's inertia about its axle.
            wheel_inertia_diametral_kgm2: one wheel's inertia about a diameter.
            wheel_radius_m: R.
            axle_track_m: L.
            gravity_mps2: g.

        Returns:
            ``(params, theta_rad)``: the parameters and the COM angle of this configuration.
        """
        com = np.asarray(com_position_frame0_m, dtype=float).reshape(3)
        inertia = np.asarray(inertia_com_frame0_kgm2, dtype=float).reshape(3, 3)
        theta = math.atan2(com[0], com[2])
        d = math.hypot(com[0], com[2])
        c, s = math.cos(theta), math.sin(theta)
        rot_y = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        inertia_b = rot_y.T @ inertia @ rot_y
        params = cls(
            wheel_radius_m=wheel_radius_m,
            axle_track_m=axle_track_m,
            wheel_mass_kg=wheel_mass_kg,
            wheel_inertia_axial_kgm2=wheel_inertia_axial_kgm2,
            wheel_inertia_diametral_kgm2=wheel_inertia_diametral_kgm2,
            body_mass_kg=body_mass_kg,
            com_distance_m=d,
            body_inertia_roll_kgm2=float(inertia_b[0, 0]),
            body_inertia_pitch_kgm2=float(inertia_b[1, 1]),
            body_inertia_yaw_kgm2=float(inertia_b[2, 2]),
            body_inertia_xz_kgm2=float(inertia_b[0, 2]),
            gravity_mps2=gravity_mps2,
        )
        return params, theta

    @classmethod
    def from_lumped(cls, lumped: LumpedTwoBody) -> tuple[WipParameters, float]:
        """``from_lumped_body`` on a :class:`LumpedTwoBody` (``wip_wbc.model.LumpedBody``).

        A planar model's single lumped wheel (``n_wheels == 1``) is split into
        two equal wheels, and its zero axle track is replaced by the default ``axle_track_m``
        (the planar model does not use it).

        Returns:
            ``(params, theta_rad)`` as ``from_lumped_body``.
        """
        share = 0.5 if int(lumped.n_wheels) == 1 else 1.0
        track = float(lumped.axle_track)
        return cls.from_lumped_body(
            body_mass_kg=float(lumped.body_mass),
            com_position_frame0_m=lumped.com_in_frame0,
            inertia_com_frame0_kgm2=lumped.inertia_about_com_in_frame0,
            wheel_mass_kg=float(lumped.wheel_mass) * share,
            wheel_inertia_axial_kgm2=float(lumped.wheel_spin_inertia) * share,
            wheel_inertia_diametral_kgm2=float(lumped.wheel_diametral_inertia) * share,
            wheel_radius_m=float(lumped.wheel_radius),
            axle_track_m=track if track > 0.0 else cls.axle_track_m,
        )


MODEL_FILE = "wip_model.yaml"
"""Default ``model_file``: the one YAML holding the simplified model's ``wip.*`` parameters."""


def resolve_model_file(name: str | Path, base_dir: str | Path | None = None) -> Path:
    """Path of a ``model_file`` value: absolute as given; relative: next to ``base_dir`` (the
    YAML that names it) when it exists there, else in the config directory
    (:func:`wip_msgs_py.paths.config_path`, which raises ``ConfigNotFoundError`` if missing)."""
    path = Path(name)
    if path.is_absolute():
        if not path.exists():
            raise FileNotFoundError(f"model_file not found: {path}")
        return path
    if base_dir is not None and (Path(base_dir) / path).exists():
        return Path(base_dir) / path
    from wip_msgs_py.paths import config_path

    return config_path(str(path))


def load_model_file(path: str | Path) -> dict[str, Any]:
    """The ``wip`` group (``WipParameters`` fields) of a model file such as ``wip_model.yaml``.

    The file is a ROS 2 params file with the ``/**`` wildcard section (any node name); unknown
    keys raise ``KeyError`` when turned into :class:`WipParameters`.
    """
    section = load_yaml_section(path, "/**", resolve_model=False)
    if "wip" not in section:
        raise KeyError(f"{path}: no 'wip' group under ros__parameters")
    return dict(section["wip"])


MODEL_FILE_PARAMETER = (
    "model_file",
    MODEL_FILE,
    "YAML with the simplified model's wip.* parameters",
)
"""The ``model_file`` ROS parameter of the planner, TVLQR and MPC nodes: (name, default,
description); its file's values are the ``wip.*`` defaults (:func:`wip_parameters_from_file`)."""


def wip_parameters_from_file(name: str) -> tuple[WipParameters, Path | None]:
    """``(parameters, path)`` of a ``model_file`` value: absolute path, or a name in the config
    directory (:func:`resolve_model_file`); empty: the built-in :class:`WipParameters`
    defaults and no path."""
    if not name:
        return WipParameters(), None
    path = resolve_model_file(name)
    return load_wip_parameters(path), path


def load_wip_parameters(path: str | Path) -> WipParameters:
    """:class:`WipParameters` of a model file (``wip_model.yaml``)."""
    return WipParameters.from_dict(load_model_file(path))


def load_yaml_section(
    path: str | Path, node_name: str, resolve_model: bool = True
) -> dict[str, Any]:
    """Return ``<node_name>.ros__parameters`` of a ROS 2 parameter YAML file as a nested dict.

    Dotted parameter names (``wip.wheel_radius_m``) stay nested as YAML writes them.  With
    ``resolve_model`` (default), a ``model_file`` entry is resolved (:func:`resolve_model_file`,
    relative to this YAML's directory first) and its ``wip`` group becomes the section's
    ``wip`` group, keys set in the section itself taking precedence - what the nodes see.
    """
    import yaml

    with open(path, encoding="utf-8") as handle:
        data = yaml.safe_load(handle) or {}
    for key in names.params_file_keys(node_name):
        if key in data:
            section = dict(data[key].get("ros__parameters", {}))
            break
    else:
        raise KeyError(f"{path}: no '{node_name}: ros__parameters' section")
    if resolve_model and "model_file" in section:
        model = resolve_model_file(str(section["model_file"]), Path(path).resolve().parent)
        section["wip"] = {**load_model_file(model), **dict(section.get("wip") or {})}
    return section
