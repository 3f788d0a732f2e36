"""``python -m wip_sim_bridge.experiments`` (``make experiments``): :func:`suite.main`."""

import sys

from wip_sim_bridge.experiments.suite import main

sys.exit(main())
