"""wip_sim_bridge."""
