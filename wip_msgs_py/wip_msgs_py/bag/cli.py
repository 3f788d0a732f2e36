"""``bag {record,play,info,reindex}`` command line.

Parsing (and ``--help``) imports nothing from ROS; ``record`` and ``play`` import rclpy only when
they run.  Arguments after ``--ros-args`` go to rclpy.
"""

from __future__ import annotations

import argparse
import sys

from .writer import COMPRESSIONS, DEFAULT_CHUNK_SIZE, DEFAULT_FLUSH_INTERVAL_S


def build_parser() -> argparse.ArgumentParser:
    """The ``bag`` argument parser."""
    parser = argparse.ArgumentParser(
        prog="bag", description="Record, play and inspect rosbag2 MCAP bags (no rosbag2 needed)."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    rec = sub.add_parser("record", help="record topics into a new bag directory")
    rec.add_argument("topics", nargs="*", help="topics to record")
    rec.add_argument("-a", "--all", action="store_true", help="record every topic")
    rec.add_argument("-o", "--output", help="bag directory (default rosbag2_<date>-<time>)")
    rec.add_argument("-x", "--exclude", help="regex of topics not to record (with --all)")
    rec.add_argument("--use-sim-time", action="store_true", help="stamp log times with /clock")
    rec.add_argument(
        "--depth", type=int, default=1000, help="subscription keep-last depth (default 1000)"
    )
    rec.add_argument(
        "--chunk-size",
        type=int,
        default=DEFAULT_CHUNK_SIZE,
        help=f"uncompressed bytes per MCAP chunk (default {DEFAULT_CHUNK_SIZE})",
    )
    rec.add_argument(
        "--compression",
        choices=sorted(COMPRESSIONS),
        default="zstd",
        help="chunk compression (default zstd)",
    )
    rec.add_argument(
        "--flush-interval",
        type=float,
        default=DEFAULT_FLUSH_INTERVAL_S,
        help="write the open chunk at least every this many seconds "
        f"(default {DEFAULT_FLUSH_INTERVAL_S}; bounds the loss on SIGKILL)",
    )
    rec.add_argument(
        "--max-duration", type=float, default=None, help="stop after this many seconds"
    )

    play = sub.add_parser("play", help="publish a bag at its recorded timing")
    play.add_argument("bag", help="bag directory or .mcap file")
    play.add_argument("-r", "--rate", type=float, default=1.0, help="speed factor (default 1)")
    play.add_argument("-l", "--loop", action="store_true", help="play again at the end")
    play.add_argument("--topics", nargs="+", help="only these topics")
    play.add_argument(
        "--clock",
        type=float,
        nargs="?",
        const=40.0,
        default=None,
        metavar="HZ",
        help="publish bag time on /clock at HZ (default 40)",
    )
    play.add_argument("-d", "--delay", type=float, default=0.0, help="seconds before playing")
    play.add_argument(
        "--wait-for-subscribers",
        type=float,
        default=0.0,
        metavar="TIMEOUT",
        help="wait up to TIMEOUT s until every topic has a subscriber",
    )

    info = sub.add_parser("info", help="print files, duration, start/end, topics and counts")
    info.add_argument("bag", help="bag directory or .mcap file")
    info.add_argument(
        "--metadata-yaml",
        action="store_true",
        help="report metadata.yaml instead of reading the MCAP summary",
    )

    re_ = sub.add_parser(
        "reindex",
        help="make a bag readable again from its .mcap files (after a killed recorder)",
        description="Like 'ros2 bag reindex': rebuild BAG/metadata.yaml from the .mcap files. "
        "A file without summary (recorder killed, disk full) is first rewritten into a complete "
        "MCAP file holding its complete chunks (the original is kept as <name>.mcap.truncated), "
        "so rosbag2, rosbags and this tool all open the bag afterwards.",
    )
    re_.add_argument("bag", help="bag directory")
    return parser


def main(args: list[str] | None = None) -> int:
    """Run the ``bag`` command line with ``args`` (defaults to ``sys.argv[1:]``)."""
    argv = list(sys.argv[1:] if args is None else args)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i:]
    ns = build_parser().parse_args(argv)
    ns.ros_args = ["bag", *ros_args] if ros_args else None
    try:
        return _run(ns)
    except (OSError, ValueError, LookupError) as exc:  # no bag, an existing output, bad values
        print(f"bag {ns.command}: {exc}", file=sys.stderr)
        return 1


def _run(ns: argparse.Namespace) -> int:
    if ns.command == "record":
        from .record import run

        return run(ns)
    if ns.command == "play":
        from .play import run as run_play

        return run_play(ns)
    if ns.command == "info":
        from .info import format_info
        from .reader import BagReader

        print(format_info(BagReader(ns.bag).info(use_metadata_yaml=ns.metadata_yaml)))
        return 0
    if ns.command == "reindex":
        from .reader import rebuild_metadata

        print(f"wrote {rebuild_metadata(ns.bag)}")
        return 0
    return 2  # pragma: no cover - argparse rejects unknown commands


if __name__ == "__main__":
    sys.exit(main())
