"""wip_msgs_py: the shared vocabulary of the WIP stack."""
