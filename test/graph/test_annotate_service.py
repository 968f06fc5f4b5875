"""End to end over DDS: a plain rclpy client calls /aa/annotate_asset on `aa up`."""
import random
import time

import numpy as np
import pytest

from aa_testing import MUG_URDF, fault_row, skill_view, wait_future

pytestmark = pytest.mark.graph
BUDGET = 800


def _originals(bank) -> int:
    metrics = {m.name: m.value for m in bank.metrics}
    return bank.funnel.generated - int(metrics["augmented_generated"])


def _call(ros, uri, skills=("grasp",), budget=BUDGET, seed=0, embodiment=""):
    from aa_interfaces.srv import AnnotateAsset

    client = ros.create_client(AnnotateAsset, "/aa/annotate_asset")
    assert client.wait_for_service(timeout_sec=60), "the graph did not come up"
    req = AnnotateAsset.Request(asset_uri=str(uri), skills=list(skills), embodiment=embodiment,
                                seed=seed, candidate_budget=budget)
    try:
        return wait_future(client.call_async(req), timeout=600)
    finally:
        ros.destroy_client(client)


@pytest.fixture(scope="module")
def mug_response(ros):
    return _call(ros, MUG_URDF)


def test_service_returns_validated_banks(mug_response):
    r = mug_response
    assert r.success, r.message
    assert r.banks and all(b.skill == "grasp" and b.embodiment == "franka_panda" for b in r.banks)
    retained = [c for b in r.banks for c in b.candidates]
    assert len(retained) >= 50
    for b in r.banks:
        assert b.ee_link == "panda_hand"
        assert b.header.frame_id == "asset/mug"
        f = b.funnel
        assert f.generated >= f.geometry_feasible >= f.physics_validated >= f.retained == len(b.candidates)
        for c in b.candidates:
            assert c.validation.simulated and c.validation.passed
            assert c.anchor_id == b.anchor_id
            lift = {m.name: m.value for m in c.validation.metrics}["lift"]
            assert lift >= 0.95
    # The budget bounds the original candidates; augmented ones are counted on top.
    assert sum(_originals(b) for b in r.banks) == BUDGET


def test_bank_topic_is_latched(ros, mug_response):
    from aa_interfaces.msg import CandidateBank
    from aa_ros import qos

    got = []
    sub = ros.create_subscription(CandidateBank, qos.BANK_TOPIC, got.append, qos.BANK_QOS)
    try:
        import time

        deadline = time.monotonic() + 20
        want = {b.bank_id for b in mug_response.banks}
        while time.monotonic() < deadline and not want <= {b.bank_id for b in got}:
            time.sleep(0.1)
    finally:
        ros.destroy_subscription(sub)
    by_id = {b.bank_id: b for b in got}
    assert want <= set(by_id)
    for b in mug_response.banks:
        assert [c.candidate_id for c in by_id[b.bank_id].candidates] == [c.candidate_id for c in b.candidates]


def test_bag_holds_the_same_banks_for_an_independent_reader(mug_response):
    from rosbags.highlevel import AnyReader
    import pathlib

    bag = pathlib.Path(mug_response.bag_path)
    assert bag.is_dir() and (bag / "metadata.yaml").is_file()
    banks = {}
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == "/aa/candidate_banks"]
        assert conns and conns[0].msgtype == "aa_interfaces/msg/CandidateBank"
        # recorded with the QoS it is published with, so that a replay keeps it latched
        from rosbags.interfaces import QosDurability, QosReliability

        for c in reader.connections:
            offered = c.ext.offered_qos_profiles
            assert len(offered) == 1, (c.topic, offered)
            assert offered[0].durability == QosDurability.TRANSIENT_LOCAL, c.topic
            assert offered[0].reliability == QosReliability.RELIABLE, c.topic
        for conn, _, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, conn.msgtype)
            banks[m.bank_id] = m
    assert set(banks) == {b.bank_id for b in mug_response.banks}
    for b in mug_response.banks:
        m = banks[b.bank_id]
        assert m.funnel.retained == b.funnel.retained
        assert [c.candidate_id for c in m.candidates] == [c.candidate_id for c in b.candidates]
        for c_bag, c in zip(m.candidates, b.candidates):
            p = c.params.ee_poses[0].position
            assert (c_bag.params.ee_poses[0].position.x, c_bag.params.ee_poses[0].position.z) == (p.x, p.z)


def test_bag_keeps_the_rejected_candidates_the_asset_frame_and_the_mesh_marker(ros, mug_response):
    import pathlib

    from tf2_msgs.msg import TFMessage

    from aa_ros import qos
    from aa_ros.bag import read_messages, topic_name
    from aa_testing import viewer_topics

    bag = pathlib.Path(mug_response.bag_path)
    got = {}
    for topic, _, _, msg in read_messages(bag):
        got.setdefault(topic, []).append(msg)
    # one bank of rejected candidates per skill, named like the skill's banks, holding only failures
    rejected = got[topic_name(qos.REJECTED_TOPIC)]
    assert [b.skill for b in rejected] == ["grasp"]
    r, banks = rejected[0], mug_response.banks
    assert (r.header.frame_id, r.asset_id, r.embodiment, r.seed) == (
        banks[0].header.frame_id, banks[0].asset_id, banks[0].embodiment, banks[0].seed)
    assert r.candidates and all(not c.validation.passed and c.validation.failure_reason for c in r.candidates)
    retained = {c.candidate_id for b in banks for c in b.candidates}
    rejected_ids = [c.candidate_id for c in r.candidates]
    assert len(set(rejected_ids)) == len(rejected_ids) and not retained & set(rejected_ids)
    # every generated candidate either passed or is in the rejected bank
    assert len(rejected_ids) == sum(b.funnel.generated - b.funnel.physics_validated for b in banks)
    # the asset frame hangs off world, in the bag and on the latched /tf_static
    (frames,) = got["/tf_static"]
    mug = [t for t in frames.transforms if t.child_frame_id == "asset/mug"]
    assert len(mug) == 1 and mug[0].header.frame_id == "world" and mug[0].transform.rotation.w == 1.0
    live = []
    sub = ros.create_subscription(TFMessage, qos.TF_STATIC_TOPIC, live.append, qos.TF_STATIC_QOS)
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not live:
            time.sleep(0.1)
    finally:
        ros.destroy_subscription(sub)
    assert live and "asset/mug" in {t.child_frame_id for t in live[-1].transforms}
    # the object marker is the mug's mesh file, not its triangles
    (markers,) = got[topic_name(qos.MARKER_TOPIC)]
    obj = next(m for m in markers.markers if m.ns == "object")
    assert obj.type == obj.MESH_RESOURCE and pathlib.Path(obj.mesh_resource[len("file://"):]).is_file()
    # the RViz config and Foxglove layout find their annotation topics in the bag
    rollout_only = {topic_name(qos.ROBOT_DESCRIPTION_TOPIC), topic_name(qos.JOINT_STATES_TOPIC)}
    assert viewer_topics() - rollout_only <= set(got)


def test_language_and_visual_annotations_come_with_the_banks(mug_response):
    import pathlib

    from rosbags.highlevel import AnyReader

    from aa_core.grounding.language import check_annotation
    from aa_ros.conversions import cloud_from_msg, language_from_msg, part_from_msg

    a = mug_response.annotation
    parts = [part_from_msg(p) for p in a.parts]
    assert {"body", "handle"} <= {p.label for p in parts}
    assert a.coverage >= 0.95 and a.views >= 8 and a.header.frame_id == "asset/mug"
    assert check_annotation(language_from_msg(a.language), parts) == []
    points, normals, labels = cloud_from_msg(a.cloud)
    assert len(points) == a.cloud.width > 1000 and set(labels.tolist()) == {p.part_id for p in parts}
    assert {r.affordance for r in a.regions} >= {"grasp-for-use", "grasp-for-stability"}
    assert any(k.name == "handle_center" for k in a.keypoints)
    # every retained grasp names its anchor and that anchor's affordance; the handle's bank is full
    anchors = {x.anchor_id: x for x in a.anchors}
    retained = [c for b in mug_response.banks for c in b.candidates]
    assert all(c.anchor_id in anchors and c.affordance == anchors[c.anchor_id].affordance for c in retained)
    handle = next(x for x in a.anchors if x.kind == "part" and x.label == "handle")
    assert sum(c.anchor_id == handle.anchor_id for c in retained) >= 20
    assert {c.affordance for c in retained if c.anchor_id == handle.anchor_id} == {"grasp-for-use"}
    # the bag holds the same annotation, readable by an independent reader
    bag = pathlib.Path(mug_response.bag_path)
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == "/aa/annotations"]
        msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
    assert len(msgs) == 1 and msgs[0].language.phrase == a.language.phrase
    assert [p.label for p in msgs[0].parts] == [p.label for p in a.parts]
    previews = bag.with_name(bag.name + "-previews")
    assert sorted(p.name for p in previews.glob("*.png")) == ["affordances.png", "candidates.png", "parts.png",
                                                              "views.png"]


def _resimulate(bag_path, emb, count, seed_offset=0):
    """Re-run a random sample of the grasps in a bag's banks in a fresh simulator of ``emb``,
    with the full protocol: the lift, the gravity directions, the shake and the weak grip."""
    from rosbags.highlevel import AnyReader
    import pathlib

    from aa_core.assets.loading import load_asset
    from aa_core.skills.grasp.protocol import FloatingGripperSim, GraspTrial
    from aa_core.skills.grasp.validation import trial_seed

    poses = []
    with AnyReader([pathlib.Path(bag_path)]) as reader:
        conns = [c for c in reader.connections if c.topic == "/aa/candidate_banks"]
        for conn, _, raw in reader.messages(connections=conns):
            bank = reader.deserialize(raw, conn.msgtype)
            assert bank.embodiment == emb.name
            for c in bank.candidates:
                p, q = c.params.ee_poses[0].position, c.params.ee_poses[0].orientation
                poses.append(((p.x, p.y, p.z), (q.x, q.y, q.z, q.w), c.params.widths[0],
                              c.candidate_id))
    sample = random.Random(1).sample(poses, min(count, len(poses)))
    sim = FloatingGripperSim(emb)
    try:
        sim.set_object(load_asset(str(MUG_URDF)))
        return [sim.run(GraspTrial(position=p, quat=q, width=w, seed=trial_seed(cid) + seed_offset))
                for p, q, w, cid in sample]
    finally:
        sim.close()


def test_retained_grasps_pass_again_when_resimulated(mug_response, record_property):
    # the validator's gravity directions and shake axes, then new ones
    same = _resimulate(mug_response.bag_path, skill_view("grasp"), 30)
    fresh = _resimulate(mug_response.bag_path, skill_view("grasp"), 15, seed_offset=1)
    same_rate = np.mean([r.passed and r.robust for r in same])
    fresh_rate = np.mean([r.passed and r.robust for r in fresh])
    record_property("resim_same_seed", same_rate)
    record_property("resim_fresh_seed", fresh_rate)
    assert all(r.gravity_tests_tried == 8 for r in same if r.robust)
    assert same_rate >= 0.95, [(r.failure_reason, r.robustness_failure) for r in same]
    assert fresh_rate >= 0.8, [(r.failure_reason, r.robustness_failure) for r in fresh]


@pytest.fixture(scope="module")
def xarm_response(ros, mug_response):
    return _call(ros, MUG_URDF, budget=400, embodiment="xarm_gripper")


def test_a_second_gripper_gets_its_own_bank_validated_with_it(ros, mug_response, xarm_response, record_property):
    """The xArm gripper's mug bank: its own ee_link, its own widths, validated (and re-simulated) with it,
    and both embodiments' banks side by side on the latched topic."""
    from aa_interfaces.msg import CandidateBank
    from aa_ros import qos

    r = xarm_response
    assert r.success, r.message
    xarm = skill_view("grasp", "xarm_gripper")
    assert r.banks and all(b.embodiment == "xarm_gripper" and b.ee_link == "xarm_gripper_base_link"
                           for b in r.banks)
    retained = [c for b in r.banks for c in b.candidates]
    assert len(retained) >= 10
    assert all(c.validation.embodiment == "xarm_gripper" for c in retained)
    assert max(c.params.widths[0] for c in retained) <= xarm.gripper.max_width - 2 * xarm.generation.width_margin
    resim = _resimulate(r.bag_path, xarm, 20)
    rate = np.mean([x.passed for x in resim])
    record_property("xarm_resim_lift", rate)
    assert rate >= 0.95, [x.failure_reason for x in resim]
    # the Panda's bank of the same asset is a different bank, and both stay on the latched topic
    panda_ids = {b.bank_id for b in mug_response.banks}
    xarm_ids = {b.bank_id for b in r.banks}
    assert not panda_ids & xarm_ids
    got = []
    sub = ros.create_subscription(CandidateBank, qos.BANK_TOPIC, got.append, qos.BANK_QOS)
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not (panda_ids | xarm_ids) <= {b.bank_id for b in got}:
            time.sleep(0.1)
    finally:
        ros.destroy_subscription(sub)
    assert (panda_ids | xarm_ids) <= {b.bank_id for b in got}
    assert r.bag_path != mug_response.bag_path


DEX_BUDGET = 24


def _dex_asset():
    from aa_testing import DATA

    # not the mug: pybullet_data gives it 1 kg, more than the hand's fingertip grasps hold
    return DATA / "jenga" / "jenga.urdf"


@pytest.fixture(scope="module")
def dex_response(ros):
    return _call(ros, _dex_asset(), skills=("dex_grasp",), budget=DEX_BUDGET, embodiment="allegro_right")


def test_the_allegro_hand_gets_dex_grasp_banks_with_joints_and_contact_links(dex_response, record_property):
    """One floating Allegro hand on a Jenga block: banks of the hand skill, every candidate in the hand
    format, the failures in the bag's rejected bank, and the hand drawn in the markers."""
    import pathlib

    from rosbags.highlevel import AnyReader

    from aa_ros import qos
    from aa_ros.bag import read_messages, topic_name

    r = dex_response
    assert r.success, r.message
    assert r.banks and all(b.skill == "dex_grasp" and b.embodiment == "allegro_right" and b.ee_link == "wrist"
                           for b in r.banks)
    assert sum(_originals(b) for b in r.banks) <= DEX_BUDGET
    got = {}
    for topic, _, _, msg in read_messages(pathlib.Path(r.bag_path)):
        got.setdefault(topic, []).append(msg)
    (rejected,) = got[topic_name(qos.REJECTED_TOPIC)]
    assert rejected.skill == "dex_grasp"
    retained = [c for b in r.banks for c in b.candidates]
    everything = retained + list(rejected.candidates)
    funnel = [b.funnel for b in r.banks]
    generated, validated = sum(f.generated for f in funnel), sum(f.physics_validated for f in funnel)
    record_property("dex_mug_funnel", [generated, sum(f.geometry_feasible for f in funnel), validated,
                                       len(retained)])
    for f in funnel:
        assert f.generated >= f.geometry_feasible == f.ik_feasible >= f.physics_validated >= f.retained
    assert len(rejected.candidates) == generated - validated
    simulated = [c for c in everything if c.validation.simulated]
    assert simulated, [c.validation.failure_reason for c in everything]
    for c in everything:
        p = c.params
        assert c.skill == "dex_grasp" and c.target.kind == "hand_contacts" and list(p.end_effectors) == ["allegro_right"]
        assert len(p.joint_names) == len(p.joint_positions) == 16
        assert p.contact_links and len(p.contact_links) == len(p.contact_spheres) == len(p.contacts)
        assert "thumb_tip" in p.contact_spheres and all(link.startswith("link_") for link in p.contact_links)
    for c in simulated:
        assert [w.label for w in c.trajectory.waypoints] == ["pregrasp", "grasp", "squeeze", "lift"]
        assert c.validation.embodiment == "allegro_right" and c.validation.protocol == "floating_hand_lift+robustness"
    for c in retained:
        m = {x.name: x.value for x in c.validation.metrics}
        assert c.validation.passed and m["gravity_tests_passed"] == m["gravity_tests_tried"] == 8
    # an independent reader decodes the new fields from the bag's own schema
    with AnyReader([pathlib.Path(r.bag_path)]) as reader:
        conns = [c for c in reader.connections if c.topic == topic_name(qos.REJECTED_TOPIC)]
        (bank,) = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
    assert [list(c.params.contact_links) for c in bank.candidates] == \
        [list(c.params.contact_links) for c in rejected.candidates]
    # the markers draw hands (spheres and finger chains), not parallel-jaw outlines
    (markers,) = got[topic_name(qos.MARKER_TOPIC)]
    drawn = [m for m in markers.markers if m.ns.startswith("dex_grasp/")]
    assert drawn and all(len(m.points) >= 2 * 100 for m in drawn)


def test_retained_dex_grasps_hold_again_in_a_fresh_world(dex_response, record_property):
    """The bag's retained hand grasps, re-run in a new hand world: the lift, then gravity along new directions."""
    import logging
    import pathlib

    from aa_core.assets.loading import load_asset
    from aa_core.skills.dex_grasp.candidates import hand_grasp_of, refine_contacts
    from aa_core.skills.dex_grasp.validation import DexGraspWorld
    from aa_core.skills.grasp.validation import trial_seed
    from aa_ros import conversions, qos
    from aa_ros.bag import read_messages, topic_name

    view = skill_view("dex_grasp", "allegro_right")
    retained = [c for topic, _, _, msg in read_messages(pathlib.Path(dex_response.bag_path))
                if topic == topic_name(qos.BANK_TOPIC) for c in conversions.candidates_from_msg(msg.candidates)]
    assert len(retained) >= 5, dex_response.message
    sample = random.Random(2).sample(retained, min(20, len(retained)))
    held = []
    with DexGraspWorld(view, logging.getLogger("resim")) as world:
        world.set_object(load_asset(str(_dex_asset())))
        for c in sample:
            verdict = world.sim.validate(refine_contacts(hand_grasp_of(c, view.hand), world.kin, world.sdf), world.sdf)
            # new directions: the validator drew its own from trial_seed(candidate_id)
            held.append(verdict.passed and world.sim.robustness(view.robustness, trial_seed(c.candidate_id) + 1).passed)
    rate = float(np.mean(held))
    record_property("dex_resim_fresh_directions", rate)
    assert rate >= 0.9, (rate, len(sample))


def test_cancelling_annotate_stops_the_work(ros):
    from action_msgs.msg import GoalStatus
    from aa_testing import ActionClient

    from aa_interfaces.action import Annotate
    from aa_testing import DATA

    client = ActionClient(ros, Annotate, "/aa/annotate")
    try:
        assert client.wait_for_server(timeout_sec=60)
        stages = []
        goal = Annotate.Goal(asset_uri=str(DATA / "random_urdfs" / "000" / "000.urdf"),
                             skills=["grasp"], candidate_budget=20000)
        handle = wait_future(client.send_goal_async(goal, feedback_callback=lambda f: stages.append(
            (f.feedback.stage, f.feedback.fraction))), timeout=60)
        assert handle.accepted
        deadline = time.monotonic() + 300
        while not any(s == "validate" for s, _ in stages):
            assert time.monotonic() < deadline, stages
            time.sleep(0.1)
        t_cancel = time.monotonic()
        wait_future(handle.cancel_goal_async(), timeout=30)
        result = wait_future(handle.get_result_async(), timeout=120)
        stopped_after = time.monotonic() - t_cancel
    finally:
        client.destroy()
    assert result.status == GoalStatus.STATUS_CANCELED
    assert not result.result.success and result.result.message == "cancelled"
    assert not result.result.banks and not result.result.bag_path
    # a 20000-candidate budget takes many minutes; the validators only finish their batch
    assert stopped_after < 60, stopped_after
    assert max(f for _, f in stages) < 0.7
    fault_row("fault", "cancel /aa/annotate mid-validation (20000-candidate budget)", result.result.message,
              f"goal cancelled {stopped_after:.1f} s after the request; no bag")


def test_the_request_budget_bounds_the_original_candidates(ros):
    # bad assets and requests are tried in test_hostile_inputs.py
    r = _call(ros, MUG_URDF, budget=200, seed=5)
    assert r.success, r.message
    assert sum(_originals(b) for b in r.banks) == 200


ART_BUDGET = 150


@pytest.fixture(scope="module")
def cabinet_path(graph):
    from aa_core.assets.procedural import export

    return export("cabinet", 0, graph["furniture"])


@pytest.fixture(scope="module")
def cabinet_response(ros, cabinet_path):
    return _call(ros, cabinet_path, skills=("articulation",), budget=ART_BUDGET)


def test_an_articulated_cabinet_gets_a_bank_of_joint_trajectories_per_movable_part(cabinet_response, cabinet_path):
    """Over DDS: the annotation carries the joints and a movable-part anchor each, every movable part a
    bank, every candidate its joint, primitive and waypoints; the bag and the previews hold them."""
    import pathlib

    from aa_core.assets.loading import load_asset
    from aa_ros import qos
    from aa_ros.bag import read_messages, topic_name

    r = cabinet_response
    assert r.success, r.message
    joints = load_asset(str(cabinet_path)).joints
    a = r.annotation
    assert [(j.name, j.type, j.lower, j.upper) for j in a.joints] == [(j.name, j.type, j.lower, j.upper)
                                                                      for j in joints]
    moving = {x.anchor_id: x for x in a.anchors if x.kind == "movable_part"}
    assert len(moving) == len(joints) and all("range [" in x.description for x in moving.values())
    assert {p.label for p in a.parts} == {"cabinet_corpus", *(j.child for j in joints)}
    banks = [b for b in r.banks if b.candidates]
    assert {b.anchor_id for b in banks} == set(moving) and all(b.skill == "articulation" for b in banks)
    primitives = set()
    for b in banks:
        joint = moving[b.anchor_id].label
        for c in b.candidates:
            m = {x.name: x.value for x in c.validation.metrics}
            assert c.validation.passed and m["progress"] >= 0.95 and m["margin_progress"] >= 0.95
            assert next(j for j in joints if j.name == c.params.joint_names[0]).child == joint
            labels = [w.label for w in c.trajectory.waypoints]
            assert labels[0] == "pregrasp" and labels[-1] == "release" and sum(x.startswith("motion_")
                                                                                for x in labels) == 20
            primitives.add(c.sub_skill)
    assert primitives == {"open_by_handle", "open_on_edge", "close_by_push"}
    got = {}
    for topic, _, _, msg in read_messages(pathlib.Path(r.bag_path)):
        got.setdefault(topic, []).append(msg)
    assert sorted(b.anchor_id for b in got[topic_name(qos.BANK_TOPIC)]) == sorted(b.anchor_id for b in r.banks)
    (annotation,) = got[topic_name(qos.ANNOTATION_TOPIC)]
    assert [j.name for j in annotation.joints] == [j.name for j in joints]
    bag = pathlib.Path(r.bag_path)
    assert (bag.with_name(bag.name + "-previews") / "joints.png").stat().st_size > 0


def test_retained_trajectories_open_their_parts_again_from_the_bag(cabinet_response, cabinet_path, record_property):
    """The bag's trajectories, re-run from their stored waypoints in fresh worlds: the same protocol, and
    parts 1.2x heavier and stiffer with a 0.9x slipperier grip."""
    import pathlib

    from aa_core.assets.loading import load_asset
    from aa_core.skills.articulation.validation import resimulate
    from aa_ros import conversions, qos
    from aa_ros.bag import read_messages, topic_name

    retained = [c for topic, _, _, msg in read_messages(pathlib.Path(cabinet_response.bag_path))
                if topic == topic_name(qos.BANK_TOPIC) for c in conversions.candidates_from_msg(msg.candidates)]
    sample = random.Random(3).sample(retained, min(16, len(retained)))
    asset, view = load_asset(str(cabinet_path)), skill_view("articulation", "franka_panda")
    same = np.mean([c.validation.passed for c in resimulate(sample, asset, view)])
    stressed = np.mean([c.validation.passed for c in resimulate(sample, asset, view, 1.2, 0.9)])
    record_property("articulation_resim", [same, stressed])
    assert same >= 0.95 and stressed >= 0.8, (same, stressed)


def test_a_kitchen_room_annotates_for_the_fetch_and_its_poses_drive_again(graph, ros):
    import logging
    import pathlib

    from aa_core.assets.loading import load_asset
    from aa_core.assets.scenes import room_scene
    from aa_core.embodiment import load_embodiment
    from aa_core.export.episodes import stdout_to_stderr
    from aa_core.skills import REGISTRY
    from aa_core.skills.navigation.generation import path_poses
    from aa_core.skills.navigation.validation import NavSkillWorld
    from aa_interfaces.srv import AnnotateAsset
    from aa_ros import qos
    from aa_ros.bag import read_messages, topic_name
    from aa_ros.conversions import candidates_from_msg

    with stdout_to_stderr():
        truth = room_scene("single_wall", 0, graph["furniture"])
    client = ros.create_client(AnnotateAsset, "/aa/annotate_asset")
    assert client.wait_for_service(timeout_sec=60), "the graph did not come up"
    req = AnnotateAsset.Request(asset_uri=str(truth.urdf), skills=["navigation"], seed=0, candidate_budget=48,
                                embodiment="fetch")
    try:
        r = wait_future(client.call_async(req), timeout=900)
    finally:
        ros.destroy_client(client)
    assert r.success, r.message
    assert r.banks and all(b.skill == "navigation" and "/scene/" in b.anchor_id for b in r.banks)
    retained = [c for b in r.banks for c in candidates_from_msg(b.candidates)]
    assert retained and all(c.validation.passed for c in retained)
    frame = r.banks[0].header.frame_id

    got = {}
    for topic, _, _, msg in read_messages(pathlib.Path(r.bag_path)):
        got.setdefault(topic, []).append(msg)
    for name in ("base", "arm", "head", "layout", "floor_plan", "walls"):
        grid = got[topic_name(f"{qos.MAP_PREFIX}/{name}")][0]
        assert grid.header.frame_id == frame and grid.info.resolution == pytest.approx(0.05)
        assert len(grid.data) == grid.info.width * grid.info.height > 0
    base = np.asarray(got[topic_name(f"{qos.MAP_PREFIX}/base")][0].data)
    assert (base == 100).any() and (base == 0).any()
    # the scene language (offline): a kitchen by its objects' names, every object it names an anchor's label
    (annotation,) = got[topic_name(qos.ANNOTATION_TOPIC)]
    scene = annotation.scene
    assert scene.room_type == "kitchen" and scene.backend == "offline" and scene.zones, scene
    labels = {a.label for a in annotation.anchors if a.kind == "scene_object"}
    assert {o for z in scene.zones for o in z.objects} <= labels
    assert set(scene.relation_subjects) | set(scene.relation_objects) <= labels
    assert "connected region" in scene.navigation
    poses = got[topic_name(qos.APPROACH_POSES_TOPIC)]
    paths = got[topic_name(qos.APPROACH_PATHS_TOPIC)]
    assert len(poses) == len(paths) == len(retained)
    goals = sorted((round(c.params.ee_poses[0].position[0], 6), round(c.params.ee_poses[0].position[1], 6))
                   for c in retained)
    assert sorted((round(p.pose.position.x, 6), round(p.pose.position.y, 6)) for p in poses) == goals
    assert all(p.header.frame_id == frame and len(p.poses) >= 2 for p in paths)

    # physics claims are checked by physics: a sample of the bag's poses driven again, every pose of the path
    view = REGISTRY["navigation"].configure(load_embodiment("fetch"))
    world = NavSkillWorld(view, logging.getLogger("test_annotate_service"))
    try:
        world.set_object(load_asset(str(truth.urdf)))
        from_bag = [c for m in got[topic_name(qos.BANK_TOPIC)] for c in candidates_from_msg(m.candidates)]
        for c in random.Random(0).sample(from_bag, min(10, len(from_bag))):
            again = world.world.drive(path_poses(c), view.validation.clearance, 1)
            assert not again.collided and again.clearance_ok, c.candidate_id
    finally:
        world.close()

    # the bag's banks rolled out: the Fetch drives to their poses (dynamics) and reaches their targets
    from aa_interfaces.action import CollectRollouts
    from aa_ros.conversions import rollout_from_msg
    from aa_testing import ActionClient

    client = ActionClient(ros, CollectRollouts, "/aa/collect_rollouts")
    try:
        assert client.wait_for_server(timeout_sec=60), "no /aa/collect_rollouts server"
        handle = wait_future(client.send_goal_async(CollectRollouts.Goal(
            bag_path=r.bag_path, skill="navigation", embodiment="fetch", episodes=2, seed=0, baseline=True)), 60)
        assert handle.accepted
        answer = wait_future(handle.get_result_async(), 600).result
    finally:
        client.destroy()
    assert answer.success, answer.message
    metrics = {m.name: m.value for m in answer.metrics}
    assert metrics["episodes"] == 2 and metrics["successes"] >= 1, answer.message
    rolled = {}
    for topic, _, _, msg in read_messages(pathlib.Path(answer.bag_path)):
        rolled.setdefault(topic, []).append(msg)
    episodes = [rollout_from_msg(m) for m in rolled[topic_name(qos.ROLLOUT_TOPIC)]]
    assert sorted(e.policy for e in episodes) == ["bank", "bank", "baseline", "baseline"]
    assert all(e.skill == "navigation" and e.joint_names[:3] == ("root_x_axis_joint", "root_y_axis_joint",
                                                                 "root_z_rotation_joint") for e in episodes)
    assert "fetch" in rolled[topic_name(qos.ROBOT_DESCRIPTION_TOPIC)][0].data
