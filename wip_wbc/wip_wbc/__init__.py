"""wip_wbc."""
