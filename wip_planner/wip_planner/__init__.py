"""wip_planner."""
