"""The paper's experiments (section IV) with the baselines, in process: ``python -m
wip_sim_bridge.experiments`` (``make experiments``), and ``make demo``.

Modules: :mod:`~wip_sim_bridge.experiments.suite` (every experiment x high level x low level,
the weighted-QP tuning, the command line), :mod:`~wip_sim_bridge.experiments.config`
(``config/experiments.yaml``, the controllers' parameter sets, a run's spec),
:mod:`~wip_sim_bridge.experiments.closed_loop` (the in-process closed loop: simulator,
estimator, controller, balance policy), :mod:`~wip_sim_bridge.experiments.runner` (one lockstep
run of a scenario on it and its tick log), :mod:`~wip_sim_bridge.experiments.wbc_scenarios`
(the low level's standing, step and push runs), :mod:`~wip_sim_bridge.experiments.metrics` (a
log's figures and pass/fail), :mod:`~wip_sim_bridge.experiments.report` (``report.md`` and the
figures) and :mod:`~wip_sim_bridge.experiments.demo` (``make demo``: the tray-and-cup scenario
over DDS through :mod:`wip_sim_bridge.bringup`, recorded).
"""

from wip_sim_bridge.experiments.suite import (
    kind_weights,
    main,
    run_all,
    run_specs,
    source_fingerprint,
    tune_weighted_qp,
)

__all__ = [
    "kind_weights",
    "main",
    "run_all",
    "run_specs",
    "source_fingerprint",
    "tune_weighted_qp",
]
