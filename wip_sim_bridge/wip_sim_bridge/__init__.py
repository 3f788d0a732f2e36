"""wip_sim_bridge: the simulated robot and what composes it with the high and low levels.

Subpackages, one job each: :mod:`~wip_sim_bridge.sim` (the MuJoCo simulator, the robot-side
faults, the ROS-free stepping and ``sim_node``), :mod:`~wip_sim_bridge.bringup` (the whole stack
for a scenario as supervised processes over DDS: ``python -m wip_sim_bridge.bringup``) and
:mod:`~wip_sim_bridge.experiments` (the in-process closed loop, the paper's experiments and
their report: ``python -m wip_sim_bridge.experiments``; ``python -m wip_sim_bridge.demo``).
"""
