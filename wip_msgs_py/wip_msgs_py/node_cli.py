"""``--help`` of the node executables: the module docstring and the node's ROS parameters.

Message side (reads ``rclpy.parameter.Parameter.Type`` for parameters without a default).  The
ROS arguments are removed before parsing (``rclpy.utilities.remove_ros_args``).
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping

from rclpy.parameter import Parameter


def node_arg_parser(prog: str, doc: str, epilog: str) -> argparse.ArgumentParser:
    """Parser whose description is the first paragraph of ``doc``, epilog kept as written."""
    return argparse.ArgumentParser(
        prog=prog,
        description=doc.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=epilog,
    )


def parameters_epilog(
    parameters: Mapping[str, tuple[object, str]], params_file: str | None = None
) -> str:
    """One line per ``{name: (default, description)}`` parameter (a ``Parameter.Type`` default
    reads "unset"), under a header naming ``config/<params_file>`` when given."""
    how = "--ros-args -p name:=value"
    if params_file is not None:
        how += f", or --params-file config/{params_file}"
    lines = [
        f"  {k} (default {'unset' if isinstance(d, Parameter.Type) else repr(d)}): {text}"
        for k, (d, text) in parameters.items()
    ]
    return f"ROS parameters ({how}):\n" + "\n".join(lines)
