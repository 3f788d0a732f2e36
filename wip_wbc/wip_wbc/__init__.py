"""wip_wbc: the low level of the hierarchy (paper section III-B, eqs. 1-28, and section V).

Modules: ``model``/``projection`` (full model, eqs. 1-5), ``tasks`` (operational-space tasks, one
per module, eqs. 7-17), ``clf`` (RES-CLFs, eqs. 21-27), ``limits`` (actuator torque limits,
eq. 3), ``qp`` (QP data, proxsuite workspace, verification), ``controllers`` (the tick's I/O
types, the shared base and one module per controller: eq. 17, RES-CLF-QP eqs. 20/28 with the
section-V relaxation, weighted QP of [8]; ``make_controller``), ``compiled`` (the same tick in
C++, ``src/``: the default backend), ``estimator`` (encoders + IMU -> state), ``config``
(parameters), ``wbc_node`` (ROS 2 adapter).  The in-process closed loop with the simulator is
``wip_sim_bridge.experiments.closed_loop`` (the package that composes the three levels).
"""
