"""The worker pools: a validator killed mid-batch, and an optimizer killed mid-optimization; the
work of each is re-dispatched, nothing is lost or counted twice."""
import os
import signal
import time

import pytest

from aa_testing import MUG_URDF, fault_row, spun_node, wait_future

pytestmark = pytest.mark.graph


def test_worker_killed_mid_batch(tmp_path):
    import contextlib
    import threading

    from aa_testing import ActionClient

    from aa_cli.graph import Graph, random_domain
    from aa_interfaces.action import Annotate

    domain = random_domain()
    stack = contextlib.ExitStack()
    graph = Graph(domain, validators=2, output_dir=tmp_path / "bags", log_dir=tmp_path / "logs").start()
    try:
        node = stack.enter_context(spun_node(domain, "pool_test"))
        client = ActionClient(node, Annotate, "/aa/annotate")
        assert client.wait_for_server(timeout_sec=60)
        # wait_for_server means we see the server, not that it sees us: on a loaded machine the fresh graph's
        # coordinator has once answered the goal before discovering our response reader, and DDS dropped it
        # ("failed to send response (timeout)") while the goal ran
        time.sleep(3.0)
        victim = next(p for p in graph.procs if "worker_id:=worker_0" in " ".join(p.args))
        killed = threading.Event()

        def on_feedback(msg):
            # Kill once validation is under way, so worker_0 holds a batch.
            if msg.feedback.stage == "validate" and msg.feedback.fraction > 0.3 and not killed.is_set():
                os.kill(victim.pid, signal.SIGKILL)
                killed.set()

        budget = 400
        goal = Annotate.Goal(asset_uri=str(MUG_URDF), skills=["grasp"], seed=11, candidate_budget=budget)
        handle = wait_future(client.send_goal_async(goal, feedback_callback=on_feedback), 60)
        assert handle.accepted
        result = wait_future(handle.get_result_async(), 600).result
    finally:
        stack.close()
        graph.stop()
    assert killed.is_set(), "validation finished before the worker could be killed"
    assert victim.returncode == -signal.SIGKILL
    assert result.success, result.message
    banks = result.banks
    augmented = sum(int({m.name: m.value for m in b.metrics}["augmented_generated"]) for b in banks)
    assert sum(b.funnel.generated for b in banks) - augmented == budget
    for b in banks:
        metrics = {m.name: m.value for m in b.metrics}
        # Every geometry-feasible candidate was simulated exactly once.
        assert metrics["simulated"] == b.funnel.geometry_feasible
    ids = [c.candidate_id for b in banks for c in b.candidates]
    assert len(ids) == len(set(ids)) and ids
    log = (tmp_path / "logs" / "aa_candidate_node.log").read_text()
    # noticed by the worker leaving the graph (the 3 s lease), not waited out as a straggler
    assert "left the ROS graph holding candidates" in log and "re-dispatching" in log
    fault_row("fault", "validator SIGKILLed mid-validation", result.message,
              f"the whole bank: {budget} originals, each simulated once, {len(ids)} retained, none twice")


def test_optimization_is_sharded_and_a_vanished_optimizers_batch_re_dispatched(tmp_path, mug, panda):
    """Two optimizer processes and the coordinator's pool in this process. The second request
    SIGKILLs one optimizer as soon as it has answered a batch: it dies idle or holding the next."""
    import collections
    import logging
    import math

    from aa_candidate_node.worker_pool import MIN_STRAGGLER_TIMEOUT, OPTIMIZERS, WorkerPool
    from aa_cli.graph import OPTIMIZER_MODULE, Graph, random_domain
    from aa_core.schema import STAGE_IK_FEASIBLE
    from aa_core.skills import REGISTRY
    from aa_ros import qos
    from aa_ros.conversions import asset_msg, candidates_from_msg, candidates_msg

    skill = REGISTRY["grasp"]
    pieces = [f"{mug.asset_id}/part_{j}" for j in range(len(mug.collision_parts))]
    generated = skill.generate(mug, panda, 400, 0, pieces, logging.getLogger("test_optimizer_pool"))
    request = candidates_msg(generated)
    domain = random_domain()
    graph = Graph(domain, validators=0, optimizers=2, output_dir=tmp_path / "bags", log_dir=tmp_path / "logs",
                  localhost_only=True)
    graph.members = [m for m in graph.members if m.module == OPTIMIZER_MODULE]
    graph.start()  # not supervised: the victim stays dead
    try:
        with spun_node(domain, "aa_candidate_node") as node:
            pool = WorkerPool(node, None, OPTIMIZERS, discovery_timeout=60.0, call_timeout=600.0)
            services = ["/" + qos.optimizer_service(f"optimizer_{i}") for i in range(2)]
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and pool.workers() != services:
                time.sleep(0.2)
            assert pool.workers() == services

            def run(batch, progress):
                return candidates_from_msg(pool.run(asset_msg(mug), panda.name, request, batch, progress,
                                                    lambda: False, cost_class=skill.name))

            # the coordinator's batch for two optimizers; it also connects the pool to both
            first = run(math.ceil(len(generated) / 2), lambda *_: None)
            victim = graph.members[0].proc
            assert "worker_id:=optimizer_0" in " ".join(victim.args)
            before, seen = collections.Counter(pool.served), []

            def progress(n_done, n_total):
                seen.append(n_done)
                if pool.served[services[0]] > before[services[0]] and victim.poll() is None:
                    os.kill(victim.pid, signal.SIGKILL)
                    victim.wait(timeout=10)

            t0 = time.monotonic()
            second = run(25, progress)
            wall = time.monotonic() - t0
    finally:
        graph.stop()
    assert victim.returncode == -signal.SIGKILL
    ids = [c.candidate_id for c in generated]
    for optimized in (first, second):
        assert [c.candidate_id for c in optimized] == ids
        # each went through an optimizer: feasible, or refused with a reason
        assert all(c.stage >= STAGE_IK_FEASIBLE or c.validation.failure_reason for c in optimized)
    assert [c.stage for c in first] == [c.stage for c in second]
    # both optimizers did part of the second request, each batch counted once: the batch lost
    # with the victim went again
    shares = {w: pool.served[w] - before[w] for w in services}
    assert all(n > 0 for n in shares.values()) and sum(shares.values()) == len(generated), shares
    assert pool.redispatched >= 1
    # sent again once the victim left the graph (the 3 s DDS lease), not after waiting it out
    # as a straggler
    assert wall < MIN_STRAGGLER_TIMEOUT
    assert seen == sorted(seen) and seen[-1] == len(generated)


def test_a_pool_with_no_worker_on_the_graph_fails_with_what_to_start(mug):
    """A graph started without optimizers: a dexterous request fails after the wait, saying what is missing."""
    from aa_candidate_node.worker_pool import OPTIMIZERS, PoolError, WorkerPool
    from aa_cli.graph import random_domain
    from aa_ros.conversions import asset_msg

    with spun_node(random_domain(), "aa_candidate_node") as node:
        pool = WorkerPool(node, None, OPTIMIZERS, discovery_timeout=1.0, call_timeout=10.0)
        t0 = time.monotonic()
        with pytest.raises(PoolError, match=r"no optimizer on the ROS graph after 1 s: start some "
                                            r"\(aa up --optimizers N, or the launch file's optimizers:=N\)"):
            pool.run(asset_msg(mug), "allegro_right", [object()] * 3, 2, lambda *_: None, lambda: False)
        assert 1.0 <= time.monotonic() - t0 < 10.0
