"""The experiments' configuration: ``config/experiments.yaml`` parsed (:class:`ExperimentsConfig`,
one :class:`ExperimentSpec` per experiment), the controllers' parameter sets loaded once from
the node files (:class:`ControllerParameters`) and what one run needs (:class:`RunSpec`, sent to
worker processes), with the hash that shows every run of a low level got the same parameters.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml
from wip_msgs_py.paths import config_path

from wip_sim_bridge.bringup.scenario import PAYLOAD_BODIES, Scenario, load_scenario

if TYPE_CHECKING:  # pragma: no cover
    # imported where they are used: this module stays cheap to import
    from wip_planner.params import WipParameters
    from wip_planner.planner import PlannerSettings
    from wip_tvlqr.mpc import MpcSettings
    from wip_tvlqr.tvlqr import TvlqrSettings
    from wip_wbc.config import WbcConfig

HIGH_LEVELS = ("tvlqr", "mpc")
LOW_LEVELS = ("res_clf_qp", "weighted_qp")


@dataclass(frozen=True)
class ExperimentSpec:
    """One experiment (a scenario plus its run settings), from ``config/experiments.yaml``.

    Attributes:
        name: experiment name (``planar_move``, ...).
        scenario: the parsed scenario file.
        plan_final_time_s: DDP final time t_f [s].
        duration_s: simulated time of a run [s].
        success: pass thresholds (see ``metrics.judge``).
        payload_model: what the controllers' model carries in the tray hand (``PAYLOAD_BODIES``).
    """

    name: str
    scenario: Scenario
    plan_final_time_s: float
    duration_s: float
    success: dict[str, float] = field(default_factory=dict)
    payload_model: str = "none"


@dataclass(frozen=True)
class ExperimentsConfig:
    """``config/experiments.yaml`` parsed (see that file for the meaning of each key)."""

    output_dir: str
    workers: int
    physics_dt_s: float
    state_source: str
    fall_pitch_rad: float
    high_levels: tuple[str, ...]
    low_levels: tuple[str, ...]
    parameter_files: dict[str, str]
    simplified_model: str
    snapshots: int
    experiments: dict[str, ExperimentSpec]
    short: dict[str, dict[str, float]]
    weighted_qp_tuning: dict[str, Any] = field(default_factory=dict)
    control_periods_s: tuple[float, ...] = ()
    """The control periods every run is made at (empty: the scenario's own)."""
    push_recovery: dict[str, Any] = field(default_factory=dict)
    """The push-recovery bisections (``robots``, ``iterations``, ``seconds``)."""

    def shortened(self) -> ExperimentsConfig:
        """The short versions of the experiments (the ``short`` section)."""
        exps = {}
        for n, e in self.experiments.items():
            changes: dict[str, Any] = {k: float(v) for k, v in self.short.get(n, {}).items()}
            exps[n] = replace(e, **changes)
        return replace(self, experiments=exps)


def load_experiments_config(path: str | Path | None = None) -> ExperimentsConfig:
    """Read ``config/experiments.yaml`` (or ``path``) and the scenario files it names."""
    p = Path(path) if path is not None else config_path("experiments.yaml")
    data = yaml.safe_load(p.read_text())
    exps = {}
    for name, e in (data.get("experiments") or {}).items():
        sc = load_scenario(e.get("scenario", name))
        exps[name] = ExperimentSpec(
            name=name,
            scenario=sc,
            plan_final_time_s=float(e.get("plan_final_time_s", sc.duration_s)),
            duration_s=float(e.get("duration_s", sc.duration_s)),
            success={k: float(v) for k, v in (e.get("success") or {}).items()},
            payload_model=str(e.get("payload_model", "none")),
        )
        if exps[name].payload_model not in PAYLOAD_BODIES:
            raise ValueError(f"{name}: payload_model must be one of {tuple(PAYLOAD_BODIES)}")
    cfg = ExperimentsConfig(
        output_dir=str(data.get("output_dir", "runs/experiments")),
        workers=int(data.get("workers", 1)),
        physics_dt_s=float(data.get("physics_dt_s", 0.001)),
        state_source=str(data.get("state_source", "estimator")),
        fall_pitch_rad=float(data.get("fall_pitch_rad", 1.0)),
        high_levels=tuple(data.get("high_levels", HIGH_LEVELS)),
        low_levels=tuple(data.get("low_levels", LOW_LEVELS)),
        parameter_files=dict(data.get("parameter_files") or {}),
        simplified_model=str(data.get("simplified_model", "lumped")),
        snapshots=int(data.get("snapshots", 6)),
        experiments=exps,
        short={k: dict(v) for k, v in (data.get("short") or {}).items()},
        weighted_qp_tuning=dict(data.get("weighted_qp_tuning") or {}),
        control_periods_s=tuple(float(v) for v in data.get("control_periods_s") or ()),
        push_recovery=dict(data.get("push_recovery") or {}),
    )
    for period in cfg.control_periods_s:
        if not period > 0.0:
            raise ValueError(f"control_periods_s must be > 0, got {period}")
    if cfg.state_source not in ("estimator", "truth"):
        raise ValueError(f"state_source must be estimator | truth, got {cfg.state_source!r}")
    for h in cfg.high_levels:
        if h not in HIGH_LEVELS:
            raise ValueError(f"unknown high level {h!r}; expected one of {HIGH_LEVELS}")
    for low in cfg.low_levels:
        if low not in LOW_LEVELS:
            raise ValueError(f"unknown low level {low!r}; expected one of {LOW_LEVELS}")
    return cfg


def _ros_section(file: str, node: str) -> dict[str, Any]:
    """``node: ros__parameters`` of a config file, its ``model_file`` resolved (``wip.*``)."""
    from wip_planner.params import load_yaml_section

    return load_yaml_section(config_path(file), node)


@dataclass(frozen=True)
class ControllerParameters:
    """The parameter sets of one run, as loaded from the node files (never per run)."""

    wbc: WbcConfig  # controller field set per run
    wip_file_params: WipParameters  # of planner.yaml
    planner: PlannerSettings
    tvlqr: TvlqrSettings
    tvlqr_period_s: float
    mpc: MpcSettings
    mpc_period_s: float

    @classmethod
    def load(cls, files: Mapping[str, str]) -> ControllerParameters:
        """Load ``wbc.yaml``, ``planner.yaml``, ``tvlqr.yaml`` and ``mpc.yaml`` (or ``files``)."""
        from wip_planner.params import WipParameters
        from wip_planner.planner import PlannerSettings
        from wip_tvlqr.mpc import MpcSettings
        from wip_tvlqr.tvlqr import TvlqrSettings
        from wip_wbc.config import WbcConfig

        wbc = WbcConfig.from_yaml(config_path(files.get("wbc", "wbc.yaml")))
        pl = _ros_section(files.get("planner", "planner.yaml"), "wip_planner")
        tv = _ros_section(files.get("tvlqr", "tvlqr.yaml"), "wip_tvlqr")
        mp = _ros_section(files.get("mpc", "mpc.yaml"), "wip_mpc")
        return cls(
            wbc=wbc,
            wip_file_params=WipParameters.from_dict(pl.get("wip", {})),
            planner=PlannerSettings.from_dict(pl.get("ddp", {})),
            tvlqr=TvlqrSettings.from_dict(tv.get("tvlqr", {})),
            tvlqr_period_s=float(tv.get("control_period_s", 0.1)),
            mpc=MpcSettings.from_dict(mp.get("mpc", {})),
            mpc_period_s=float(mp.get("control_period_s", 0.01)),
        )


@dataclass(frozen=True)
class RunSpec:
    """Everything one run needs (picklable: sent to worker processes)."""

    experiment: ExperimentSpec
    high: str
    low: str
    physics_dt_s: float = 0.001
    state_source: str = "estimator"
    fall_pitch_rad: float = 1.0
    simplified_model: str = "lumped"
    parameter_files: dict[str, str] = field(default_factory=dict)
    wbc_weights: dict[str, float] = field(default_factory=dict)
    control_period_s: float | None = None
    """The whole-body controller's (and the simulator's) control period [s]; None: the
    scenario's (the high levels keep their own periods)."""

    @property
    def label(self) -> str:
        """``<high>-<low>``, with ``@<rate>hz`` at a control period other than the scenario's:
        the run's directory name."""
        base = f"{self.high}-{self.low}"
        return (
            base if self.control_period_s is None else f"{base}@{rate_hz(self.control_period_s)}hz"
        )


def rate_hz(period_s: float) -> int:
    """The control rate [Hz] of ``period_s``, rounded."""
    return round(1.0 / period_s)


def wbc_parameter_set(config: Any) -> dict[str, Any]:
    """The low-level parameters of a run, without the controller's name: the same dict for every
    run of one low level (and of both, since they share one file)."""
    d = asdict(config)
    d.pop("controller", None)
    return d


def wbc_parameter_hash(config: Any) -> str:
    """SHA-1 of :func:`wbc_parameter_set` (canonical JSON): equal hashes, equal parameters."""
    import hashlib

    text = json.dumps(wbc_parameter_set(config), sort_keys=True, default=float)
    return hashlib.sha1(text.encode()).hexdigest()
