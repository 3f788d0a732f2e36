"""The simulated robot: the MuJoCo scene built from the robot description, the simulator (physics,
sensors, pushes, divergence), the robot-side fault handling, the ROS-free lockstep/realtime
stepping (``stepping``), and its nodes (``sim_node``, the PD
``responder_node`` stand-in)."""
