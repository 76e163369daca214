"""The life of every node process: init, spin until done or a signal, report bad input, shut down."""

from __future__ import annotations

import gc
import signal
import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from nidm_ros.nodes.params import warn_unknown_parameters
from nidm_ros.nodes.transport import use_large_message_profile


def run_node(name: str, make_node: Callable[[], Node], args: list[str] | None,
             errors: tuple[type[BaseException], ...], large_messages: bool = False) -> int:
    """
    Run a node until it finishes (its `finished` future, if it has one) or SIGINT/SIGTERM.

    The first SIGINT or SIGTERM shuts the node down (rclpy's handlers end the spin); from then on
    further signals only say that shutdown is under way, so a second Ctrl-C never interrupts the
    node's own cleanup (the evaluator closing its bag, the predictor's worker).

    :param name: the executable's name, for error messages.
    :param make_node: builds the node (after rclpy.init).
    :param args: command-line arguments for rclpy.init.
    :param errors: exceptions that mean bad input: printed in one line, exit code 2.
    :param large_messages: the node publishes messages of megabytes: its participant gets the
        shipped Fast DDS profile with a larger shared-memory segment (`transport`).
    :return: the process exit code: the node's `exit_code` (0 by default, also after a signal,
        however early), 2 for bad input or unparsable ROS arguments.
    """
    if large_messages:
        use_large_message_profile()
    try:
        rclpy.init(args=args)
    except KeyboardInterrupt:
        return 0
    except Exception as error:  # noqa: BLE001 - rcl's RCLError for arguments it cannot parse
        print(f'{name}: cannot start: {_first_line(error)}', file=sys.stderr)
        return 2
    node = None
    code = 0
    try:
        node = make_node()
        warn_unknown_parameters(node)
        # what starting made (the model, torch's, numpy's and rclpy's modules: a few hundred thousand objects)
        # lives as long as the process: frozen out of the garbage collector, a full collection while the node
        # runs (between two scenes) walks only what the node made since, not all of it (bench/bench_inference.py)
        gc.freeze()
        finished = getattr(node, 'finished', None)
        if finished is not None:
            rclpy.spin_until_future_complete(node, finished)
        else:
            rclpy.spin(node)
        code = int(getattr(node, 'exit_code', 0))
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    except errors as error:
        print(f'{name}: {error}', file=sys.stderr)
        code = 2
    except Exception:  # noqa: BLE001
        # a callback that was running when SIGINT/SIGTERM shut the context down fails on the now
        # invalid context (e.g. RCLError from a graph query): that is the shutdown, not a fault
        if rclpy.ok():
            raise
    finally:
        _hold_signals(name)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        # the interpreter's own shutdown follows (torch's can take a second): Python resets its signal
        # handlers to the default (killing the process) then, but leaves ignored signals ignored
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                signal.signal(sig, signal.SIG_IGN)
            except ValueError:
                pass
    return code


def _hold_signals(name: str) -> None:
    """From now on SIGINT and SIGTERM only say that the node is shutting down (main thread only)."""
    told: list[int] = []  # the first signal received

    def shutting_down(signum: int, frame) -> None:
        if not told:
            told.append(signum)
            print(f'[{name}] shutting down; {signal.Signals(signum).name} ignored', file=sys.stderr, flush=True)

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, shutting_down)
        except ValueError:  # not the main thread: leave the handlers alone
            pass


def _first_line(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__
