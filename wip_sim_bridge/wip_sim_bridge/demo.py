"""``python -m wip_sim_bridge.demo`` (``make demo``): runs
:func:`wip_sim_bridge.experiments.demo.main`."""

import sys

from wip_sim_bridge.experiments.demo import main

if __name__ == "__main__":
    sys.exit(main())
