"""``make demo``: the Krang tray-and-cup scenario, whole stack over DDS in lockstep, recorded.

Runs :mod:`wip_sim_bridge.bringup` (sim, planner, TVLQR, RES-CLF-QP wbc and the bag recorder
as separate processes), prints its run summary, then what the bag holds (``bag info``).
Extra arguments go to bringup (e.g. ``--low-level weighted_qp``, ``--duration 5``).
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from wip_msgs_py.bag import read_info
from wip_msgs_py.bag.info import format_info

from wip_sim_bridge.bringup import parse_options, run

DEMO_DIR = Path("runs") / "demo"
DEFAULT_ARGS = ("--scenario", "tray_cup", "--mode", "lockstep", "--progress", "lines")


def main(args: list[str] | None = None) -> int:
    """Run the demo; returns bringup's exit code."""
    bag = DEMO_DIR / "bag"
    if bag.exists():
        shutil.rmtree(bag)  # the recorder refuses to overwrite a bag
    argv = [*DEFAULT_ARGS, "--record", str(bag), "--log-dir", str(DEMO_DIR / "logs")]
    opts = parse_options([*argv, *(sys.argv[1:] if args is None else args)])
    code, _ = run(opts)
    if bag.exists():
        print(f"\n[demo] recorded {bag}:")
        print(format_info(read_info(bag)))
    return code
