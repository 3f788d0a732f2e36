"""``python -m wip_sim_bridge.report [OUTPUT_DIR]``: rewrite the report of existing runs."""

from wip_sim_bridge.report.document import main

main()
