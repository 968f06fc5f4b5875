"""Shared test helpers and the real assets the tests use."""
import contextlib
import pathlib
import time

import pybullet_data

ROOT = pathlib.Path(__file__).resolve().parent.parent
DATA = pathlib.Path(pybullet_data.getDataPath())
MUG_URDF = DATA / "objects" / "mug.urdf"


def wait_future(future, timeout):
    deadline = time.monotonic() + timeout
    while not future.done():
        if time.monotonic() > deadline:
            raise TimeoutError("no answer in time")
        time.sleep(0.05)
    return future.result()


@contextlib.contextmanager
def spun_node(domain: int, name: str):
    """A plain rclpy node on its own context and ROS domain, spun in a background thread."""
    import threading

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node(name, context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        yield node
    finally:
        executor.shutdown()
        thread.join(timeout=5)
        node.destroy_node()
        rclpy.shutdown(context=ctx)
