"""``python -m wip_msgs_py.bag {record,play,info,reindex} ...``."""

import sys

from .cli import main

sys.exit(main())
