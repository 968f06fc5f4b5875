"""Shared test helpers and the real assets the tests use."""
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
