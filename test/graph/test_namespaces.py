"""Names are relative: `--ros-args -r __ns:=/left` gives a second graph on the same domain whose
coordinator uses only its own validators, and the CLI hands --ros-args to the nodes it starts."""
import os
import random
import signal
import subprocess
import sys
import time

import pytest

from aa_testing import spun_node

pytestmark = pytest.mark.graph


def _validator(domain, namespace, worker):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return subprocess.Popen([sys.executable, "-m", "aa_validator_node.node", "--ros-args", "-r",
                             f"__ns:={namespace}", "-p", f"worker_id:={worker}"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True)


def test_a_coordinator_pools_only_the_validators_of_its_namespace():
    import rclpy

    from aa_candidate_node.worker_pool import VALIDATORS, WorkerPool

    domain = random.SystemRandom().randint(1, 101)
    procs = [_validator(domain, "/left", "w_left"), _validator(domain, "/", "w_root")]
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        left = rclpy.create_node("aa_candidate_node", namespace="/left", context=ctx)
        root = rclpy.create_node("aa_candidate_node", context=ctx)
        pools = {"left": WorkerPool(left, None, VALIDATORS, 10.0, 10.0),
                 "root": WorkerPool(root, None, VALIDATORS, 10.0, 10.0)}
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not all(p.workers() for p in pools.values()):
            time.sleep(0.2)
        assert pools["left"].workers() == ["/left/aa/validators/w_left/validate_candidates"]
        assert pools["root"].workers() == ["/aa/validators/w_root/validate_candidates"]
    finally:
        for p in procs:
            os.killpg(p.pid, signal.SIGTERM)
            p.wait(timeout=20)
        rclpy.shutdown(context=ctx)


def test_ros_args_reach_every_node_the_cli_starts(tmp_path):
    from aa_cli.graph import Graph
    from aa_cli.main import split_ros_args

    own, ros = split_ros_args(["up", "--validators", "1", "--ros-args", "-r", "__ns:=/left",
                               "--params-file", "mine.yaml"])
    assert own == ["up", "--validators", "1"] and ros == ["-r", "__ns:=/left", "--params-file", "mine.yaml"]
    graph = Graph(0, 1, tmp_path, extra_params=ros)
    for member in graph.members:
        # after the graph's own parameters: the user's last word wins
        assert member.cmd[-4:] == ros, member.name
