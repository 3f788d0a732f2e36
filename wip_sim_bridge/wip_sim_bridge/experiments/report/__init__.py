"""Report of the experiments: figures (PNG, matplotlib Agg) and ``report.md`` with the table.

Reads what ``wip_sim_bridge.experiments`` wrote under the output directory
(``<experiment>/<high>-<low>/{metrics.json, log.npz, log_meta.json}``) and writes, next to them:

* ``fig4_planar_<low>.png``: the paper's Fig. 4, simplified-model x, theta, x_dot, theta_dot,
  theta_ddot of ``planar_move``: plan reference (red), TVLQR (green), MPC (blue), one figure per
  low level;
* ``ee_error_<experiment>.png``: end-effector position and orientation error over time, every run;
* ``cup_<experiment>.png``: cup displacement on the tray (tray runs);
* ``snapshots_<experiment>_<high>-<low>.png``: the robot at several instants (Figs. 3 and 5),
  drawn from the kinematics of the logged configurations (Pinocchio forward kinematics of the
  same URDF), COM blue, tray red, cup brown;
* ``report.md``: the summary table of every run, each run beside the same run at the other
  control rates (``<high>-<low>@<rate>hz``), the largest push recovered at each rate
  (``push_recovery.json``), the one-parameter-set check, the comparison with the paper, and the
  figures (of the runs at the paper's rate).

Nothing here changes a number: every value shown comes from the run's own files.

Modules: :mod:`~wip_sim_bridge.experiments.report.runs` (reading the runs),
:mod:`~wip_sim_bridge.experiments.report.figures` (the figures),
:mod:`~wip_sim_bridge.experiments.report.renders` (MuJoCo renders),
:mod:`~wip_sim_bridge.experiments.report.tables` (the Markdown),
:mod:`~wip_sim_bridge.experiments.report.document` (``report.md`` and the command line
``python -m wip_sim_bridge.experiments.report``).
"""

import matplotlib

matplotlib.use("Agg")

from wip_sim_bridge.experiments.report.document import main, write_report
from wip_sim_bridge.experiments.report.runs import load_runs
from wip_sim_bridge.experiments.report.tables import summary_table

__all__ = ["load_runs", "main", "summary_table", "write_report"]
