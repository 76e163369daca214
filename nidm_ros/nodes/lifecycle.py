"""The life of every node process: init, spin until done or a signal, report bad input, shut down."""

from __future__ import annotations

import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


def run_node(name: str, make_node: Callable[[], Node], args: list[str] | None,
             errors: tuple[type[BaseException], ...]) -> int:
    """
    Run a node until it finishes (its `finished` future, if it has one) or SIGINT/SIGTERM.

    :param name: the executable's name, for error messages.
    :param make_node: builds the node (after rclpy.init).
    :param args: command-line arguments for rclpy.init.
    :param errors: exceptions that mean bad input: printed in one line, exit code 2.
    :return: the process exit code: the node's `exit_code` (0 by default), or 2 for bad input.
    """
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = make_node()
        finished = getattr(node, 'finished', None)
        if finished is not None:
            rclpy.spin_until_future_complete(node, finished)
        else:
            rclpy.spin(node)
        code = int(getattr(node, 'exit_code', 0))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except errors as error:
        print(f'{name}: {error}', file=sys.stderr)
        code = 2
    except Exception:  # noqa: BLE001
        # a callback that was running when SIGINT/SIGTERM shut the context down fails on the now
        # invalid context (e.g. RCLError from a graph query): that is the shutdown, not a fault
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
