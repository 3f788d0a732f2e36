"""``python -m wip_sim_bridge.experiments.report [OUTPUT_DIR]``: rewrite the report of existing
runs."""

from wip_sim_bridge.experiments.report.document import main

main()
