"""What every node shares: the Jazzy main() (init, spin, clean shutdown) and ending an action goal."""
from __future__ import annotations

import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor


def run_node(factory: Callable[[], "rclpy.node.Node"], threads: int = 4, args=None) -> None:
    """Spin the node ``factory`` makes; a node's ``executor_threads`` attribute overrides ``threads``."""
    # rclpy's own handlers (SIGINT and SIGTERM) shut the context down, which
    # ends the spin with ExternalShutdownException; a Python-level handler
    # would only run once the executor wakes up.
    rclpy.init(args=args if args is not None else sys.argv)
    node = None
    try:
        node = factory()
        executor = MultiThreadedExecutor(num_threads=getattr(node, "executor_threads", threads))
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def answer_errors(node: "rclpy.node.Node", handler):
    """Wrap a service handler so every failure becomes ``success = false`` with a message.

    ``AnnotateError`` is bad input and its text goes to the client as is; any
    other exception is a bug, logged with its traceback, and the client still
    gets an answer instead of a dead server.
    """
    import functools
    import traceback

    from aa_core.errors import AnnotateError

    @functools.wraps(handler)
    def wrapped(request, response):
        try:
            return handler(request, response)
        except AnnotateError as exc:
            response.success, response.message = False, str(exc)
            node.get_logger().warning(response.message)
        except Exception as exc:
            node.get_logger().error(f"internal error: {traceback.format_exc()}")
            response.success, response.message = False, f"internal error: {type(exc).__name__}: {exc}"
        return response

    return wrapped


def finish_goal(goal_handle, result):
    """End an action goal by how its work went: cancelled, succeeded (``result.success``) or aborted."""
    if goal_handle.is_cancel_requested:
        goal_handle.canceled()
    elif result.success:
        goal_handle.succeed()
    else:
        goal_handle.abort()
    return result
