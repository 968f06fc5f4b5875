"""Rollout <-> aa_interfaces/Rollout, and rollouts in bags other tools can read."""
import dataclasses
import pathlib

import pytest
import yaml

from aa_core.rollout.types import OUTCOMES, Rollout, RolloutAttempt
from aa_core.schema import Pose
from aa_ros import qos
from aa_ros.bag import BagWriter, read_messages
from aa_ros.conversions import duration_from_msg, duration_msg, rollout_from_msg, rollout_msg

ARM = ("panda_joint1", "panda_joint2", "panda_joint3", "panda_joint4", "panda_joint5", "panda_joint6",
       "panda_joint7")
JOINTS = ARM + ("panda_finger_joint1", "panda_finger_joint2")


def make_rollout(times=None, **changes) -> Rollout:
    k = 25
    # times on the nanosecond grid (what a Duration holds) unless the test gives its own
    times = times if times is not None else tuple(round(i / 240 * 1e9) / 1e9 for i in range(k))
    positions = tuple(tuple(0.01 * i + 0.1 * j - 0.33 for j in range(len(JOINTS))) for i in range(k))
    commands = tuple(tuple(0.01 * (i + 1) + 0.1 * j - 0.33 for j in range(len(ARM))) + (0.04 if i < 10 else 0.0,) * 2
                     for i in range(k))
    lifted = tuple(Pose((0.55, -0.05, 0.041 + 0.01 * max(0, i - 12)), (0.0, 0.0, 0.3826834323650898,
                                                                         0.9238795325112867)) for i in range(k))
    r = Rollout(
        asset_id="c55e19a002cdbd51", asset_uri="/data/mug.urdf", asset_name="mug", skill="grasp",
        embodiment="franka_panda", policy="bank", episode=7, seed=2**40 + 7, success=True, attempts=2,
        considered=4, candidate_id="c55e19a0/grasp/000123", anchor_id="c55e19a0/part/handle",
        affordance="grasp-for-use", approach_side="front",
        object_pose=Pose((0.55, -0.05, 0.041), (0.0, 0.0, 0.3826834323650898, 0.9238795325112867)),
        grasp_pose=Pose((0.51, 0.02, 0.12), (1.0, 0.0, 0.0, 0.0)),
        ik_solution=(0.1, -0.5, 0.05, -2.1, 0.02, 1.7, 0.8), joint_names=JOINTS, times=times,
        joint_positions=positions, joint_commands=commands, object_poses=lifted,
        randomization=(("object_x", 0.55), ("object_y", -0.05), ("object_yaw", 0.785398),
                       ("mass_scale", 1.07), ("distractors", 2.0)),
        distractor_poses=(Pose((0.4, 0.2, 0.02)), Pose((0.7, -0.15, 0.025), (0.0, 0.0, 0.5, 0.8660254037844386))),
        attempt_log=(RolloutAttempt("c55e19a0/grasp/000007", "c55e19a0/part/handle", "ik_infeasible",
                                    "no IK solution for 2 goals", False),
                     RolloutAttempt("c55e19a0/grasp/000042", "c55e19a0/part/handle", "failed", "object_not_lifted",
                                    True),
                     RolloutAttempt("c55e19a0/grasp/000099", "c55e19a0/part/body", "dropped", "", False),
                     RolloutAttempt("c55e19a0/grasp/000123", "c55e19a0/part/handle", "succeeded", "", True)),
        wall_time=3.25, physics_steps=4321, message="lifted on the second attempt")
    return dataclasses.replace(r, **changes)


def test_round_trip_is_exact():
    r = make_rollout()
    assert {a.outcome for a in r.attempt_log} <= set(OUTCOMES)
    back = rollout_from_msg(rollout_msg(r))
    assert back == r
    assert back.first_attempt_succeeded == r.first_attempt_succeeded is False
    # defaults (a baseline episode that executed nothing) survive too
    empty = Rollout(asset_id="a", asset_uri="u", asset_name="n", skill="grasp", embodiment="e",
                    policy="baseline", episode=0, seed=0, success=False, attempts=0, considered=0)
    assert rollout_from_msg(rollout_msg(empty)) == empty


def test_message_layout():
    from builtin_interfaces.msg import Time

    r = make_rollout()
    m = rollout_msg(r, Time(sec=12, nanosec=5), collection_id="mug-rollouts-seed0-x")
    assert m.header.frame_id == "world" and m.header.stamp.sec == 12
    assert m.collection_id == "mug-rollouts-seed0-x" and m.policy == m.POLICY_BANK
    assert list(m.joint_samples.joint_names) == list(JOINTS)
    assert len(m.joint_samples.points) == len(r.times)
    p = m.joint_samples.points[24]
    assert list(p.positions) == list(r.joint_positions[24])
    assert (p.time_from_start.sec, p.time_from_start.nanosec) == (0, 100_000_000)  # 24 / 240 s
    assert [x.name for x in m.randomization][:2] == ["object_x", "object_y"]
    assert [a.outcome for a in m.attempt_log] == ["ik_infeasible", "failed", "dropped", "succeeded"]
    assert m.attempt_log[1].executed and not m.attempt_log[0].executed
    assert m.seed == 2**40 + 7 and m.physics_steps == 4321
    # the commands are a second trajectory on the samples' joints and times
    cmd = m.joint_commands
    assert list(cmd.joint_names) == list(JOINTS) and len(cmd.points) == len(r.times)
    assert cmd.header.stamp.sec == 12
    assert [q.time_from_start for q in cmd.points] == [q.time_from_start for q in m.joint_samples.points]
    assert list(cmd.points[24].positions) == list(r.joint_commands[24]) != list(p.positions)
    assert len(m.object_poses) == len(r.times) and m.object_poses[24].position.z == r.object_poses[24].position[2]


def test_times_keep_nanoseconds():
    # 1/240 s is not on the nanosecond grid: it comes back within half a nanosecond, and a
    # second round trip is exact
    times = tuple(i / 240 for i in range(10)) + (1.5, 61.000000001, 3600.25)
    r = make_rollout(times=times, joint_positions=tuple((0.0,) * len(JOINTS) for _ in times), joint_commands=(),
                     object_poses=())
    back = rollout_from_msg(rollout_msg(r))
    assert max(abs(a - b) for a, b in zip(back.times, times)) <= 0.5e-9
    assert rollout_from_msg(rollout_msg(back)) == back
    for t in (0.0, 1e-9, 2.5, 59.999999999, -1.7):
        d = duration_msg(t)
        assert 0 <= d.nanosec < 1_000_000_000
        assert duration_from_msg(d) == pytest.approx(t, abs=1e-9)
    assert (duration_msg(-1.7).sec, duration_msg(-1.7).nanosec) == (-2, 300_000_000)


def test_inconsistent_joint_samples_are_refused():
    r = make_rollout()
    with pytest.raises(ValueError, match="joint samples"):
        rollout_msg(dataclasses.replace(r, times=r.times[:-1]))
    with pytest.raises(ValueError, match="joint_names"):
        rollout_msg(dataclasses.replace(r, joint_names=ARM, joint_positions=tuple(q[:7] for q in r.joint_positions)))
    with pytest.raises(ValueError, match="25 times for 24 joint commands"):
        rollout_msg(dataclasses.replace(r, joint_commands=r.joint_commands[:-1]))
    with pytest.raises(ValueError, match="joint commands must have 9 values"):
        rollout_msg(dataclasses.replace(r, joint_commands=tuple(q[:7] for q in r.joint_commands)))
    with pytest.raises(ValueError, match="25 times for 3 object poses"):
        rollout_msg(dataclasses.replace(r, object_poses=r.object_poses[:3]))
    # not recorded (older rollouts) is fine: both empty
    bare = dataclasses.replace(r, joint_commands=(), object_poses=())
    assert rollout_from_msg(rollout_msg(bare)) == bare
    # a message whose commands or poses do not fit its samples is refused on the way in too
    m = rollout_msg(r)
    m.object_poses = m.object_poses[:2]
    with pytest.raises(ValueError, match="2 object poses for 25 joint samples"):
        rollout_from_msg(m)
    m = rollout_msg(r)
    m.joint_commands.joint_names = list(reversed(JOINTS))
    with pytest.raises(ValueError, match="joint commands"):
        rollout_from_msg(m)


def test_rollout_qos_is_reliable_and_latched():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    assert qos.ROLLOUT_QOS.reliability == ReliabilityPolicy.RELIABLE
    assert qos.ROLLOUT_QOS.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.ROLLOUT_QOS.depth >= 1000
    assert qos.topic_qos(qos.ROLLOUT_TOPIC) is qos.ROLLOUT_QOS
    assert qos.topic_qos(qos.ANNOTATION_TOPIC) is qos.ANNOTATION_QOS
    assert qos.topic_qos(qos.MARKER_TOPIC) is qos.MARKER_QOS
    assert qos.topic_qos("/elsewhere") is qos.BANK_QOS
    assert qos.COLLECT_ROLLOUTS_ACTION == "aa/collect_rollouts"  # relative: resolved per namespace
    assert qos.topic_qos("/aa/rollouts") is qos.ROLLOUT_QOS  # as a bag records it


def test_bag_round_trip_and_independent_readers(tmp_path):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    from aa_interfaces.msg import CandidateBank

    rollouts = [make_rollout(), make_rollout(policy="baseline", success=False, attempts=1, episode=8,
                                             candidate_id="", anchor_id="")]
    bag = tmp_path / "mug-rollouts-seed0-test"
    with BagWriter(bag) as writer:
        writer.write(qos.BANK_TOPIC, CandidateBank(bank_id="b0", skill="grasp"), offered_qos_profiles=qos.BANK_QOS)
        for r in rollouts:
            writer.write(qos.ROLLOUT_TOPIC, rollout_msg(r, collection_id=bag.name),
                         offered_qos_profiles=qos.ROLLOUT_QOS)

    from aa_ros.bag import topic_name

    bank_topic, rollout_topic = topic_name(qos.BANK_TOPIC), topic_name(qos.ROLLOUT_TOPIC)  # as recorded
    read = [(t, ty, m) for t, ty, _, m in read_messages(bag)]
    assert [t for t, _, _ in read] == [bank_topic, rollout_topic, rollout_topic]
    assert read[1][1] == "aa_interfaces/msg/Rollout"
    assert [rollout_from_msg(m) for _, _, m in read[1:]] == rollouts
    assert all(m.collection_id == bag.name for _, _, m in read[1:])

    # mcap's own reader: the channel, its CDR encoding and the full ros2msg schema
    mcap_file = bag / f"{bag.name}_0.mcap"
    with open(mcap_file, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == {bank_topic, rollout_topic}
        ch = channels[rollout_topic]
        assert ch.message_encoding == "cdr"
        schema = summary.schemas[ch.schema_id]
        assert schema.name == "aa_interfaces/msg/Rollout" and schema.encoding == "ros2msg"
        text = schema.data.decode()
        for dep in ("MSG: aa_interfaces/RolloutAttempt", "MSG: trajectory_msgs/JointTrajectory",
                    "MSG: trajectory_msgs/JointTrajectoryPoint", "MSG: builtin_interfaces/Duration",
                    "MSG: geometry_msgs/Pose", "MSG: aa_interfaces/Metric"):
            assert dep in text
        # policy names, as Jazzy's mcap plugin writes them (serialize_rclcpp_qos_vector, version 9)
        offered = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        assert offered[0]["durability"] == "transient_local" and offered[0]["reliability"] == "reliable"
        assert offered[0]["depth"] >= 1000
        n = sum(1 for _, c, _ in reader.iter_messages() if c.topic == rollout_topic)
        assert n == 2

    # rosbags decodes the custom type from the schema alone
    with AnyReader([pathlib.Path(bag)]) as reader:
        conns = [c for c in reader.connections if c.topic == rollout_topic]
        msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
    assert [m.policy for m in msgs] == ["bank", "baseline"]
    m = msgs[0]
    assert list(m.joint_samples.joint_names) == list(JOINTS)
    assert list(m.joint_samples.points[3].positions) == list(rollouts[0].joint_positions[3])
    assert [a.outcome for a in m.attempt_log] == [a.outcome for a in rollouts[0].attempt_log]
    assert m.object_pose.orientation.z == rollouts[0].object_pose.quat[2]
    assert list(m.joint_commands.points[3].positions) == list(rollouts[0].joint_commands[3])
    assert [p.position.z for p in m.object_poses] == [p.position[2] for p in rollouts[0].object_poses]


# fields appended to Rollout after bags were first recorded, and the line each has in the definition
APPENDED = (("joint_commands", "trajectory_msgs/JointTrajectory joint_commands"),
            ("object_poses", "geometry_msgs/Pose[] object_poses"),
            ("part_joint", "string part_joint"), ("part_positions", "float64[] part_positions"))


@pytest.mark.parametrize("first", [0, 2], ids=["before_commands_and_object_poses", "before_part_positions"])
def test_bags_from_before_the_appended_fields_still_read(tmp_path, first):
    """A Rollout recorded with the type as it was before the fields from ``APPENDED[first]`` on were appended."""
    from mcap.writer import Writer
    from rosbags.highlevel import AnyReader

    from aa_interfaces.msg import Rollout as RolloutMsg
    from aa_ros import bag as B

    later = APPENDED[first:]
    r = dataclasses.replace(make_rollout(), **{name: () if name != "part_joint" else "" for name, _ in later})
    m = rollout_msg(r, collection_id="old")
    definition = B.message_definition("aa_interfaces/msg/Rollout")
    own, deps = definition.split("\n" + "=" * 80 + "\n", 1)
    old_own = "\n".join(line for line in own.splitlines() if not line.startswith(tuple(d for _, d in later)))
    assert old_own.count("\n") < own.count("\n")
    # the CDR of the fields before the appended ones: what the old type wrote
    names = list(RolloutMsg.get_fields_and_field_types())
    assert names[-len(APPENDED):] == [name for name, _ in APPENDED]
    end = 0
    for name, slot in zip(names[:-len(later)], RolloutMsg.SLOT_TYPES[:-len(later)]):
        end = B._cdr_field_end(slot, getattr(m, name), end)
    data = B._serialize(m)[:B._CDR_HEADER + end]
    path = tmp_path / "old.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        schema = w.register_schema("aa_interfaces/msg/Rollout", "ros2msg",
                                   (old_own + "\n" + "=" * 80 + "\n" + deps).encode())
        channel = w.register_channel("/aa/rollouts", "cdr", schema)
        w.add_message(channel, log_time=5, data=data, publish_time=5)
        w.finish()
    # the bag is a valid one of the old type: rosbags decodes it from its own schema
    with AnyReader([path]) as reader:
        (old,) = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()]
    assert old.message == r.message and not hasattr(old, later[0][0])
    ((topic, type_name, stamp, back),) = list(read_messages(path))
    assert (topic, type_name, stamp) == ("/aa/rollouts", "aa_interfaces/msg/Rollout", 5)
    assert back.collection_id == "old" and back.part_joint == "" and len(back.part_positions) == 0
    if first == 0:
        assert len(back.joint_commands.points) == 0 and len(back.object_poses) == 0
    assert rollout_from_msg(back) == r
