"""Command line of the node executables: ``--help`` (the module docstring and the node's ROS
parameters), the ROS arguments, start-up errors as one FATAL line, unset typed parameters,
a dataclass's fields declared as parameters.

Message side (reads ``rclpy.parameter.Parameter.Type`` for parameters without a default).  The
ROS arguments are removed before parsing (:func:`user_args`).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from collections.abc import Callable, Mapping
from dataclasses import fields
from typing import Any, NoReturn

import rclpy.logging
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

_RCL_SOURCE = re.compile(r", at /\S+:\d+")
"""The ``, at /path/file.c:123`` source locations rcl appends to its error messages."""


def exit_fatal(exc: BaseException) -> NoReturn:
    """Log ``exc`` as one FATAL line under the program's name and exit with code 1 (what a node
    does for a bad parameter, parameter file or ROS argument at start)."""
    logger = rclpy.logging.get_logger(os.path.basename(sys.argv[0]) or "node")
    logger.fatal(f"cannot start: {type(exc).__name__}: {_RCL_SOURCE.sub('', str(exc))}")
    raise SystemExit(1) from None


def user_args(args: list[str] | None) -> list[str]:
    """``args`` (default ``sys.argv``) without the ROS arguments; invalid ROS arguments (a
    missing ``--params-file``, a malformed ``-p``) end the program through :func:`exit_fatal`."""
    try:
        return remove_ros_args(args=sys.argv if args is None else args)
    except RuntimeError as exc:  # rclpy's RCLInvalidROSArgsError
        exit_fatal(exc)


def parameter_value(node: Node, name: str) -> object:
    """A declared parameter's value; None for a typed parameter (``Parameter.Type`` default)
    that was left unset."""
    try:
        return node.get_parameter(name).value
    except ParameterUninitializedException:
        return None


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


def declare_dataclass(node: Node, prefix: str, default: Any) -> dict[str, Any]:
    """Declare ``<prefix>.<field>`` ROS parameters for a dataclass instance's fields (defaults =
    its values; tuples become double arrays, non-empty tuples of strings string arrays) and return
    ``{field: value}`` as set."""
    out: dict[str, Any] = {}
    for f in fields(default):
        value = getattr(default, f.name)
        is_str = isinstance(value, tuple) and bool(value) and all(isinstance(v, str) for v in value)
        if isinstance(value, tuple):
            value = [str(v) for v in value] if is_str else [float(v) for v in value]
        param = node.declare_parameter(
            f"{prefix}.{f.name}", value, ParameterDescriptor(description=f"{prefix} {f.name}")
        )
        got = param.value
        if isinstance(value, list):
            out[f.name] = tuple(str(v) for v in got) if is_str else tuple(float(v) for v in got)
        else:
            out[f.name] = got
    return out


def declare_dataclass_from_file[T](
    node: Node,
    prefix: str,
    file_parameter: tuple[str, str, str],
    load: Callable[[str], tuple[T, object | None]],
) -> T:
    """Declare a file parameter and ``<prefix>.<field>`` for the dataclass the file holds: the
    file's values are the defaults, parameters given (params file, overrides) win.

    ``file_parameter`` is ``(name, default, description)``; ``load(value)`` returns the
    dataclass instance of that file value and where it came from (None: no file, e.g. empty).
    """
    name, default, description = file_parameter
    value = str(
        node.declare_parameter(name, default, ParameterDescriptor(description=description)).value
    )
    base, source = load(value)
    if source is not None:
        node.get_logger().info(f"{prefix}.* parameters from {source}")
    return type(base)(**declare_dataclass(node, prefix, base))
