"""The Jazzy main() every node shares: init, spin, clean shutdown."""
from __future__ import annotations

import signal
import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor


def run_node(factory: Callable[[], "rclpy.node.Node"], threads: int = 4, args=None) -> None:
    rclpy.init(args=args if args is not None else sys.argv)
    # SIGTERM (process managers, `aa up` stopping) ends the spin like Ctrl-C.
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    node = None
    try:
        node = factory()
        executor = MultiThreadedExecutor(num_threads=threads)
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
