"""A validator killed mid-batch: its work is re-dispatched, nothing is lost or counted twice."""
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
        victim = next(p for p in graph.procs if "worker_id:=worker_0" in " ".join(p.args))
        killed = threading.Event()

        def on_feedback(msg):
            # Kill once validation is under way, so worker_0 holds a batch.
            if msg.feedback.stage == "validate" and msg.feedback.fraction > 0.3 and not killed.is_set():
                os.kill(victim.pid, signal.SIGKILL)
                killed.set()

        budget = 600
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
    assert "re-dispatching" in log
    fault_row("fault", "validator SIGKILLed mid-validation", result.message,
              f"the whole bank: {budget} originals, each simulated once, {len(ids)} retained, none twice")
