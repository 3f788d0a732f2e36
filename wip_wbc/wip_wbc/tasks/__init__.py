"""Operational-space tasks of the low level (section III-B, eqs. 7-17), one task per module.

A task ``z_tau`` is a function of the body configuration ``q = [q1 ... qn]`` (eq. 4 coordinates,
wheels eliminated) through the outputs the model evaluates: the frames a task declares
(``Task.frames``) and the COM angle (eq. 5).  With ``y`` those outputs and ``J_y`` their stacked
Jacobians (``ModelTerms.jacobian_stack``), every task is a map ``A`` of their velocities,

    z_dot = A y_dot = A J_y q_dot                   so  J = A J_y                 (eq. 7),
    z_ddot = J q_ddot + A J_y_dot q_dot + A_dot y_dot                             (eq. 8),

and :class:`TaskStack` stacks the tasks into ``J_aug = A_aug J_y`` (eq. 17).  Modules:

* :mod:`~wip_wbc.tasks.base`: :class:`Task` (``compute_error``, ``compute_jacobian``,
  ``compute_jdot_qdot``, ``kind``), :class:`FrameTask`, :class:`TaskTerms`;
* :mod:`~wip_wbc.tasks.frame_position`: a frame's position;
* :mod:`~wip_wbc.tasks.frame_orientation`: a frame's orientation (SO(3) log map);
* :mod:`~wip_wbc.tasks.com_angle`: the COM angle of eq. (5) (balance);
* :mod:`~wip_wbc.tasks.posture`: the null-space posture (redundancy resolution, not stacked);
* :mod:`~wip_wbc.tasks.stack`: :class:`TaskStack`, eq. (17).

All quantities are expressed in frame 0 (axle midpoint, x along the heading, z up, not pitched).
"""

from wip_wbc.tasks.base import FrameTask, Task, TaskTerms
from wip_wbc.tasks.com_angle import ComAngleTask
from wip_wbc.tasks.frame_orientation import FrameOrientationTask
from wip_wbc.tasks.frame_position import FramePositionTask
from wip_wbc.tasks.posture import PostureTask
from wip_wbc.tasks.stack import StackTerms, TaskStack

__all__ = [
    "ComAngleTask",
    "FrameOrientationTask",
    "FramePositionTask",
    "FrameTask",
    "PostureTask",
    "StackTerms",
    "Task",
    "TaskStack",
    "TaskTerms",
]
