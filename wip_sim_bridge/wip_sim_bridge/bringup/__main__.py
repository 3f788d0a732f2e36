"""``python -m wip_sim_bridge.bringup``: :func:`wip_sim_bridge.bringup.run.main`."""

from wip_sim_bridge.bringup.run import main

main()
