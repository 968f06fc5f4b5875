"""Fixtures that run the real graph: `aa up` in its own process group on a random ROS domain."""
import os
import pathlib
import random
import signal
import subprocess
import sys
import time

import pytest

from aa_testing import spun_node

AA = pathlib.Path(sys.executable).parent / "aa"


def free_domain() -> int:
    return random.SystemRandom().randint(1, 101)


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    import pybullet_data

    out = tmp_path_factory.mktemp("bags")
    # generated assets (scene-synthesizer furniture) go here; the rest are aa up's default roots
    furniture = tmp_path_factory.mktemp("furniture")
    roots = [os.getcwd(), pybullet_data.getDataPath(), str(furniture)]
    domain = free_domain()
    proc = subprocess.Popen([str(AA), "up", "--domain", str(domain), "--validators", "2",
                             "--optimizers", "2", "--out", str(out), "--logs",
                             *(arg for root in roots for arg in ("--asset-root", root))],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    yield {"domain": domain, "out": out, "proc": proc, "furniture": furniture}
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        raise
    assert proc.returncode == 0, proc.stdout.read().decode()


@pytest.fixture(scope="module")
def ros(graph):
    """A plain rclpy client node on the graph's domain."""
    with spun_node(graph["domain"], "aa_test_client") as node:
        yield node
