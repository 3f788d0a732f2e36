"""wip_tvlqr."""
