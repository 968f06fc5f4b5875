"""Full-robot rollouts on the real graph: annotate the mug, execute its bank on the arm, compare to
the baseline on the same scenes, and check topics, bag, VQA file and metrics agree.

The plumbing alone (with a fake episode runner) is tested in test_rollout_node_plumbing.py.
"""
import json
import os
import pathlib
import subprocess
import sys
import time

import pytest

from aa_testing import MUG_URDF, wait_future

pytestmark = pytest.mark.graph
AA = pathlib.Path(sys.executable).parent / "aa"
BUDGET = 300          # a small bank is plenty for 3 episodes and keeps the test short
EPISODES = 3
SEED = 5
METRICS = {"episodes", "successes", "exec_first", "exec_fallback", "data_success", "traj_per_hour",
           "attempts_per_success"}   # at least these (the core may add more)


@pytest.fixture(scope="module")
def annotated(ros):
    from aa_interfaces.srv import AnnotateAsset

    client = ros.create_client(AnnotateAsset, "/aa/annotate_asset")
    try:
        assert client.wait_for_service(timeout_sec=60), "the graph did not come up"
        req = AnnotateAsset.Request(asset_uri=str(MUG_URDF), skills=["grasp"], seed=0, candidate_budget=BUDGET)
        r = wait_future(client.call_async(req), timeout=600)
    finally:
        ros.destroy_client(client)
    assert r.success, r.message
    assert sum(len(b.candidates) for b in r.banks) > 0
    return r


def _send(ros, timeout, feedback=None, feedback_count=0, **fields):
    """The goal's result; with ``feedback_count``, also waits (briefly) for that many feedback messages.

    Feedback is a topic and the result a service: ROS does not order them, so the last feedback may
    arrive after the result, and a client destroyed at once would never see it.
    """
    from aa_testing import ActionClient

    from aa_interfaces.action import CollectRollouts

    seen = []

    def on_feedback(f):
        seen.append(f)
        if feedback is not None:
            feedback(f)

    client = ActionClient(ros, CollectRollouts, "/aa/collect_rollouts")
    try:
        assert client.wait_for_server(timeout_sec=60), "no /aa/collect_rollouts server"
        handle = wait_future(client.send_goal_async(CollectRollouts.Goal(**fields), feedback_callback=on_feedback),
                             60)
        assert handle.accepted
        answer = wait_future(handle.get_result_async(), timeout)
        # on a loaded machine the last feedback has once not arrived within 10 s of the result
        deadline = time.monotonic() + 30
        while len(seen) < feedback_count and time.monotonic() < deadline:
            time.sleep(0.05)
        return answer
    finally:
        client.destroy()


@pytest.fixture(scope="module")
def collection(ros, annotated):
    from aa_interfaces.msg import Rollout
    from aa_ros import qos

    received, feedback = [], []
    sub = ros.create_subscription(Rollout, qos.ROLLOUT_TOPIC, received.append, qos.ROLLOUT_QOS)
    t0 = time.monotonic()
    answer = _send(ros, 900, feedback=lambda f: feedback.append(f.feedback), feedback_count=2 * EPISODES,
                   asset_uri=str(MUG_URDF), episodes=EPISODES, seed=SEED, baseline=True)
    wall = time.monotonic() - t0
    deadline = time.monotonic() + 20
    while len(received) < 2 * EPISODES and time.monotonic() < deadline:
        time.sleep(0.1)
    ros.destroy_subscription(sub)
    return {"status": answer.status, "result": answer.result, "rollouts": list(received),
            "feedback": list(feedback), "wall": wall}


def test_collection_succeeds_and_reports_consistent_metrics(collection, annotated, record_property):
    r = collection["result"]
    assert r.success, r.message
    assert collection["status"] == 4  # SUCCEEDED
    record_property("rollout_wall_s", round(collection["wall"], 1))
    got = collection["rollouts"]
    bag_name = pathlib.Path(r.bag_path).name
    mine = [m for m in got if m.collection_id == bag_name]
    assert sorted((m.policy, m.episode) for m in mine) == sorted(
        (p, k) for p in ("bank", "baseline") for k in range(EPISODES))
    metrics = {m.name: m.value for m in r.metrics}
    base = {m.name: m.value for m in r.baseline_metrics}
    assert METRICS <= set(metrics) and METRICS <= set(base)
    bank_rollouts = [m for m in mine if m.policy == "bank"]
    base_rollouts = [m for m in mine if m.policy == "baseline"]
    assert metrics["episodes"] == EPISODES == r.episodes and base["episodes"] == EPISODES
    assert metrics["successes"] == sum(m.success for m in bank_rollouts)
    assert base["successes"] == sum(m.success for m in base_rollouts)
    for m in (metrics, base):
        assert 0.0 <= m["data_success"] <= 1.0 and m["traj_per_hour"] >= 0.0
    record_property("bank_data_success", metrics["data_success"])
    record_property("baseline_data_success", base["data_success"])
    # feedback: one per finished episode, the bank policy first
    fb = collection["feedback"]
    assert [f.episodes_done for f in fb] == list(range(1, 2 * EPISODES + 1))
    assert [f.policy for f in fb] == ["bank"] * EPISODES + ["baseline"] * EPISODES
    assert {f.episodes_total for f in fb} == {2 * EPISODES}
    assert fb[EPISODES - 1].successes == metrics["successes"]
    assert fb[-1].successes == base["successes"]
    # dropped candidates are bank candidates
    bank_ids = {c.candidate_id for b in annotated.banks for c in b.candidates}
    assert set(r.dropped_candidates) <= bank_ids


def test_rollouts_are_complete_records(collection, annotated):
    from aa_core.rollout.types import OUTCOMES

    r = collection["result"]
    bank_ids = {c.candidate_id for b in annotated.banks for c in b.candidates}
    mine = [m for m in collection["rollouts"] if m.collection_id == pathlib.Path(r.bag_path).name]
    for m in mine:
        assert m.header.frame_id == "world"
        assert os.path.realpath(m.asset_uri) == os.path.realpath(MUG_URDF)
        assert m.skill == "grasp" and m.embodiment == "franka_panda"
        assert m.seed == SEED + m.episode
        assert m.attempts <= m.considered == len(m.attempt_log)
        assert sum(a.executed for a in m.attempt_log) == m.attempts
        assert {a.outcome for a in m.attempt_log} <= set(OUTCOMES)
        names = list(m.joint_samples.joint_names)
        assert all(len(p.positions) == len(names) for p in m.joint_samples.points)
        times = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in m.joint_samples.points]
        assert times == sorted(times)
        if m.attempts:
            assert m.joint_samples.points, "an executed attempt must leave joint samples"
        if m.success:
            last = [a for a in m.attempt_log if a.executed][-1]
            assert last.outcome == "succeeded" and last.candidate_id == m.candidate_id
        if m.policy == "bank":
            assert {a.candidate_id for a in m.attempt_log} <= bank_ids
    # the baseline ran on the same scenes
    scenes = {(m.policy, m.episode): dict((x.name, x.value) for x in m.randomization) for m in mine}
    for k in range(EPISODES):
        assert scenes[("bank", k)] == scenes[("baseline", k)]


def test_successful_rollouts_resimulate(collection, annotated, mug, panda):
    """A first-attempt success, re-run here from its seed and candidate, succeeds the same way."""
    import numpy as np

    from aa_core.skills.grasp.executor import EpisodeRunner
    from aa_ros.conversions import candidates_from_msg, rollout_from_msg

    r = collection["result"]
    cands = {c.candidate_id: c for b in annotated.banks for c in candidates_from_msg(b.candidates)}
    firsts = [rollout_from_msg(m) for m in collection["rollouts"]
              if m.collection_id == pathlib.Path(r.bag_path).name and m.policy == "bank" and m.success
              and m.attempts == 1]
    assert firsts, "no bank episode succeeded with its first executed candidate"
    with EpisodeRunner(panda) as runner:
        for ro in firsts[:2]:
            again = runner.run(mug, [cands[ro.candidate_id]], "bank", ro.episode, ro.seed)
            assert again.success, again.message
            assert np.allclose(again.ik_solution, ro.ik_solution, atol=1e-9)
            assert again.object_pose == ro.object_pose
            # what the bag carries as actions and the object's motion is what the physics gives again
            assert np.allclose(again.joint_commands, ro.joint_commands, atol=1e-9)
            assert np.allclose([p.position for p in again.object_poses], [p.position for p in ro.object_poses],
                               atol=1e-9)


def test_bag_holds_banks_then_rollouts_for_mcap_readers(collection, annotated):
    from mcap.reader import make_reader

    from aa_ros import qos
    from aa_ros.bag import read_messages, topic_name

    bank_topic, rollout_topic = topic_name(qos.BANK_TOPIC), topic_name(qos.ROLLOUT_TOPIC)  # as recorded
    playback = {topic_name(t) for t in (qos.TF_TOPIC, qos.TF_STATIC_TOPIC, qos.JOINT_STATES_TOPIC,
                                        qos.ROBOT_DESCRIPTION_TOPIC)}
    r = collection["result"]
    bag = pathlib.Path(r.bag_path)
    assert bag.is_dir() and bag.name.startswith("mug-rollouts-seed5-")
    with open(bag / f"{bag.name}_0.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == {bank_topic, rollout_topic} | playback
        schema = summary.schemas[channels[rollout_topic].schema_id]
        assert schema.name == "aa_interfaces/msg/Rollout" and schema.encoding == "ros2msg"
        order = [c.topic for _, c, _ in reader.iter_messages(log_time_order=False)]
    n_banks = len(annotated.banks)
    assert order[:n_banks] == [bank_topic] * n_banks
    assert order.count(rollout_topic) == 2 * EPISODES
    msgs = list(read_messages(bag, log_time_order=False))
    used = [m for t, _, _, m in msgs[:n_banks]]
    assert {b.bank_id for b in used} == {b.bank_id for b in annotated.banks}
    pruned = [m for t, _, _, m in msgs[n_banks:] if t == bank_topic]
    assert bool(pruned) == bool(r.dropped_candidates)
    for b in pruned:
        assert not set(r.dropped_candidates) & {c.candidate_id for c in b.candidates}
    rollouts = [m for t, _, _, m in msgs if t == rollout_topic]
    live = {(m.policy, m.episode): m for m in collection["rollouts"] if m.collection_id == bag.name}
    for m in rollouts:
        assert m.success == live[(m.policy, m.episode)].success
        assert list(m.ik_solution) == list(live[(m.policy, m.episode)].ik_solution)


def test_bag_plays_back_each_episode_for_rviz_and_foxglove(collection, panda):
    """robot_description and world -> base once, the joints and the object at every joint sample."""
    import xml.etree.ElementTree as ET

    from aa_ros import qos
    from aa_ros.bag import read_messages, topic_name
    from aa_testing import viewer_topics

    bag = pathlib.Path(collection["result"].bag_path)
    msgs = list(read_messages(bag))
    by_topic = {}
    for topic, _, stamp, m in msgs:
        by_topic.setdefault(topic, []).append((stamp, m))
    (description,) = by_topic[topic_name(qos.ROBOT_DESCRIPTION_TOPIC)]
    urdf = ET.fromstring(description[1].data)
    assert all(m.get("filename").startswith("file:///") for m in urdf.iter("mesh"))
    rollouts = sorted(by_topic[topic_name(qos.ROLLOUT_TOPIC)], key=lambda x: x[0])
    (static,) = by_topic[topic_name(qos.TF_STATIC_TOPIC)]
    joints = dict(by_topic[topic_name(qos.JOINT_STATES_TOPIC)])
    moving = dict(by_topic[topic_name(qos.TF_TOPIC)])
    # the object moves, so it is on /tf only: tf2 wants a frame either static or moving
    assert [t.child_frame_id for t in static[1].transforms] == ["panda_link0"]
    assert len(joints) == len(moving) == sum(len(m.joint_samples.points) for _, m in rollouts)
    end = 0
    for start, m in rollouts:
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == start
        assert start > end                    # episodes laid end to end: a replay shows one arm at a time
        assert len(m.object_poses) == len(m.joint_samples.points) == len(m.joint_commands.points)
        for point, pose in zip(m.joint_samples.points, m.object_poses):
            t = start + point.time_from_start.sec * 10**9 + point.time_from_start.nanosec
            assert list(joints[t].name) == list(m.joint_samples.joint_names)
            assert list(joints[t].position) == list(point.positions)
            (tf,) = moving[t].transforms
            assert (tf.header.frame_id, tf.child_frame_id) == ("world", "asset/mug")
            assert tf.header.stamp == joints[t].header.stamp
            p = tf.transform.translation
            assert (p.x, p.y, p.z) == (pose.position.x, pose.position.y, pose.position.z)
        end = t
        if m.success:
            # from the last sample with the fingers commanded open (just before the successful close)
            # to the end, the mug goes up with the hand
            arm = len(panda.arm.arm_joints)
            opened = [k for k, c in enumerate(m.joint_commands.points) if max(c.positions[arm:]) > 0.0]
            z = [pose.position.z for pose in m.object_poses]
            assert z[-1] - z[opened[-1]] >= panda.execution.success_height
    assert set(panda.arm.arm_joints) <= set(next(iter(joints.values())).name)
    # the RViz config and the Foxglove layout find their rollout topics here; markers are annotation-only
    assert viewer_topics() - {topic_name(qos.MARKER_TOPIC)} <= set(by_topic)


def test_vqa_file_has_pairs_for_every_rollout(collection):
    r = collection["result"]
    vqa = pathlib.Path(r.vqa_path)
    assert vqa.is_file() and vqa.parent == pathlib.Path(r.bag_path)
    rows = [json.loads(line) for line in vqa.read_text().splitlines() if line.strip()]
    per = {}
    for row in rows:
        # the core's pair plus where it came from
        assert {"rollout", "question_type", "question", "answer", "collection_id", "policy", "episode"} <= set(row)
        assert row["collection_id"] == pathlib.Path(r.bag_path).name and row["question"]
        per.setdefault((row["policy"], row["episode"]), []).append(row)
    assert sorted(per) == sorted((p, k) for p in ("bank", "baseline") for k in range(EPISODES))
    live = {(m.policy, m.episode): m for m in collection["rollouts"]
            if m.collection_id == pathlib.Path(r.bag_path).name}
    for key, pairs in per.items():
        kinds = [p["question_type"] for p in pairs]
        if live[key].candidate_id:  # something was executed: object, part, approach side, success
            assert len(pairs) >= 4 and {"object", "part", "approach_side", "success"} <= set(kinds)
        else:
            assert {"object", "success"} <= set(kinds)
        success = next(p for p in pairs if p["question_type"] == "success")
        assert success["answer"] == ("yes" if live[key].success else "no")
    # at least the bank policy executed something on the mug
    assert any(live[("bank", k)].candidate_id for k in range(EPISODES))


def test_bad_goals_are_refused_with_a_message(ros, graph):
    answer = _send(ros, 60, bag_path=str(graph["out"] / "no_such_bag"), episodes=2)
    assert not answer.result.success and "no such bag" in answer.result.message
    answer = _send(ros, 60, asset_uri=str(MUG_URDF), episodes=0)
    assert not answer.result.success and "episodes must be in 1..10000, got 0" in answer.result.message


def test_aa_rollout_from_the_annotation_bag(graph, annotated):
    proc = subprocess.run([str(AA), "rollout", annotated.bag_path, "--domain", str(graph["domain"]),
                           "--episodes", "1", "--seed", "50", "--json"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout)
    assert report["success"], report["message"]
    assert report["episodes"] == 1 and METRICS <= set(report["metrics"])
    assert pathlib.Path(report["bag_path"]).parent.resolve() == pathlib.Path(graph["out"]).resolve()


def test_the_panda_opens_a_cabinets_parts_along_its_articulation_bank(ros, graph):
    """Annotate a generated cabinet with the articulation skill, then collect through the rollout node:
    the rollouts say which joint moved and how far, the VQA asks which part moves and how."""
    from aa_core.assets.procedural import export
    from aa_interfaces.srv import AnnotateAsset

    cabinet = export("cabinet", 0, graph["furniture"])
    client = ros.create_client(AnnotateAsset, "/aa/annotate_asset")
    try:
        assert client.wait_for_service(timeout_sec=60)
        annotated = wait_future(client.call_async(AnnotateAsset.Request(
            asset_uri=str(cabinet), skills=["articulation"], seed=0, candidate_budget=150)), timeout=600)
    finally:
        ros.destroy_client(client)
    assert annotated.success, annotated.message
    answer = _send(ros, 900, bag_path=annotated.bag_path, skill="articulation", episodes=4, seed=0, baseline=True)
    r = answer.result
    assert r.success, r.message
    bank = {m.name: m.value for m in r.metrics}
    assert bank["episodes"] == 4 and bank["successes"] >= 2
    rows = [json.loads(line) for line in pathlib.Path(r.vqa_path).read_text().splitlines() if line.strip()]
    kinds = {row["question_type"] for row in rows if row["policy"] == "bank"}
    assert {"part", "motion", "contact", "extent", "success"} <= kinds
    from aa_ros import qos
    from aa_ros.bag import read_messages, topic_name

    rollouts = [m for topic, _, _, m in read_messages(pathlib.Path(r.bag_path)) if topic == topic_name(qos.ROLLOUT_TOPIC)]
    assert len(rollouts) == 8
    for m in rollouts:
        assert m.skill == "articulation" and m.part_joint and len(m.part_positions) == len(m.joint_samples.points)
        if m.success:
            q = {x.name: x.value for x in m.randomization}
            assert (m.part_positions[-1] - q["q_start"]) / (q["q_goal"] - q["q_start"]) >= 0.95
