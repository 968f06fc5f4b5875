"""Tests for aa_ros.bag: rosbag2/mcap recording that other tools can open.

The independent check is ``rosbags``: it is given nothing but the bag, so it
can only decode our custom types from the message definitions embedded in
the mcap schemas.
"""

from __future__ import annotations

import os
import pathlib
import re
import signal
import subprocess
import sys
import textwrap

import pytest
import yaml

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
if str(REPO_ROOT) not in sys.path:  # running the bare `pytest` binary from anywhere
    sys.path.insert(0, str(REPO_ROOT))

from aa_interfaces.msg import (  # noqa: E402
    ActionCandidate,
    CandidateBank,
    Metric,
    StageTiming,
)
from geometry_msgs.msg import Point, Pose  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.interfaces import MessageDefinitionFormat, QosDurability  # noqa: E402
from rosbags.typesys import get_types_from_msg  # noqa: E402
from rosidl_parser import definition as idl  # noqa: E402
from std_msgs.msg import ColorRGBA  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from aa_ros import bag as bagmod  # noqa: E402
from aa_ros.bag import BagWriter, message_definition, read_messages  # noqa: E402

BANK_TOPIC = "/aa/candidate_bank"
MARKER_TOPIC = "/aa/markers"
T0 = 1_700_000_000_000_000_000


# --------------------------------------------------------------------------- #
# Test data
# --------------------------------------------------------------------------- #

def make_bank(i: int) -> CandidateBank:
    bank = CandidateBank()
    bank.header.frame_id = f"asset_frame_{i}"
    bank.header.stamp.sec = 1_700_000_000 + i
    bank.header.stamp.nanosec = 500 + i
    bank.bank_id = f"bank-{i}"
    bank.asset_id = "mug-123"
    bank.skill = "grasp"
    bank.embodiment = "panda"
    bank.ee_link = "panda_hand"
    bank.tcp_offset.position.z = 0.1034
    bank.seed = 42 + i
    bank.funnel.generated = 100 + i
    bank.funnel.geometry_feasible = 60
    bank.funnel.ik_feasible = 40
    bank.funnel.physics_validated = 20
    bank.funnel.retained = 10 + i
    bank.timing = [StageTiming(stage="generate", seconds=0.25 * (i + 1))]
    bank.wall_time = 1.5
    bank.notes = ["unit test", f"bank {i} — ünïcode"]
    for k in range(2):
        cand = ActionCandidate()
        cand.candidate_id = f"c{i}-{k}"
        cand.skill = "grasp"
        cand.stage = ActionCandidate.STAGE_RETAINED
        cand.score = 0.9 - 0.1 * k
        cand.params.end_effectors = ["panda_hand"]
        pose = Pose()
        pose.position.x = 0.01 * i + k
        pose.position.y = -0.5
        pose.position.z = 0.125 * (k + 1)
        pose.orientation.w = 1.0
        cand.params.ee_poses = [pose]
        cand.params.widths = [0.04 + 0.001 * k]
        cand.params.contacts = [Point(x=1.0, y=2.0, z=3.0)]
        cand.validation.simulated = True
        cand.validation.passed = k == 0
        cand.validation.metrics = [Metric(name="lift_height", value=0.1 + k),
                                   Metric(name="slip", value=0.002 * i)]
        cand.diversity.cluster_id = -1
        bank.candidates.append(cand)
    return bank


def make_markers() -> MarkerArray:
    marker = Marker()
    marker.header.frame_id = "asset_frame"
    marker.ns = "candidates"
    marker.id = 7
    marker.type = Marker.ARROW
    marker.pose.position.x = 0.3
    marker.scale.x = 0.05
    marker.color = ColorRGBA(r=1.0, g=0.5, b=0.0, a=1.0)
    marker.points = [Point(x=0.0, y=0.0, z=0.0), Point(x=0.1, y=0.2, z=0.3)]
    marker.text = "best"
    return MarkerArray(markers=[marker, Marker(ns="empty")])


@pytest.fixture()
def recorded(tmp_path):
    """A closed bag with 3 candidate banks and one marker array."""
    bag_dir = tmp_path / "session"
    written = []
    with BagWriter(bag_dir) as writer:
        for i in range(3):
            msg = make_bank(i)
            writer.write(BANK_TOPIC, msg, T0 + i * 1_000_000)
            written.append((BANK_TOPIC, "aa_interfaces/msg/CandidateBank", T0 + i * 1_000_000, msg))
        markers = make_markers()
        qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        writer.write(MARKER_TOPIC, markers, T0 + 5_000_000, offered_qos_profiles=qos)
        written.append((MARKER_TOPIC, "visualization_msgs/msg/MarkerArray", T0 + 5_000_000,
                        markers))
    return bag_dir, written


# --------------------------------------------------------------------------- #
# Layout and metadata
# --------------------------------------------------------------------------- #

def test_layout_metadata_and_mcap_header(recorded):
    bag_dir, written = recorded
    assert sorted(p.name for p in bag_dir.iterdir()) == ["metadata.yaml", "session_0.mcap"]

    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["ros_distro"] == "jazzy"
    assert info["storage_identifier"] == "mcap"
    assert info["message_count"] == 4
    assert info["starting_time"]["nanoseconds_since_epoch"] == T0
    assert info["duration"]["nanoseconds"] == 5_000_000
    assert info["relative_file_paths"] == ["session_0.mcap"]
    assert info["files"] == [{
        "path": "session_0.mcap",
        "starting_time": {"nanoseconds_since_epoch": T0},
        "duration": {"nanoseconds": 5_000_000},
        "message_count": 4,
    }]
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert topics[BANK_TOPIC]["message_count"] == 3
    assert topics[MARKER_TOPIC]["message_count"] == 1
    for topic in topics.values():
        meta = topic["topic_metadata"]
        assert meta["serialization_format"] == "cdr"
        assert isinstance(meta["offered_qos_profiles"], list)   # v9: maps, not a string
        assert meta["type_description_hash"].startswith("RIHS01_")
    assert topics[BANK_TOPIC]["topic_metadata"]["offered_qos_profiles"] == []
    marker_qos = topics[MARKER_TOPIC]["topic_metadata"]["offered_qos_profiles"]
    assert [(q["durability"], q["depth"]) for q in marker_qos] == [("transient_local", 1)]
    assert topics[BANK_TOPIC]["topic_metadata"]["type"] == "aa_interfaces/msg/CandidateBank"

    with open(bag_dir / "session_0.mcap", "rb") as handle:
        reader = make_reader(handle)
        header = reader.get_header()
        assert header.profile == "ros2"
        assert "aa_ros" in header.library
        summary = reader.get_summary()
        assert summary is not None
        # One chunk per message: what makes a killed recording recoverable.
        assert len(summary.chunk_indexes) == 4
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {"aa_interfaces/msg/CandidateBank",
                                "visualization_msgs/msg/MarkerArray"}
        for schema in schemas.values():
            assert schema.encoding == "ros2msg"
            assert schema.data.decode() == message_definition(schema.name)
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert "offered_qos_profiles" in channel.metadata


def test_refuses_to_overwrite(tmp_path):
    occupied = tmp_path / "occupied"
    occupied.mkdir()
    (occupied / "something").write_text("x")
    with pytest.raises(FileExistsError):
        BagWriter(occupied)
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    with pytest.raises(FileExistsError):
        BagWriter(a_file)

    empty = tmp_path / "empty"
    empty.mkdir()
    with BagWriter(empty) as writer:  # an existing empty directory is fine
        assert writer.path == empty
        assert writer.mcap_path == empty / "empty_0.mcap"
    with pytest.raises(FileExistsError):
        BagWriter(empty)  # ...but not twice


def test_write_errors(tmp_path):
    writer = BagWriter(tmp_path / "errors")
    writer.write(BANK_TOPIC, make_bank(0), T0)
    with pytest.raises(TypeError):
        writer.write(BANK_TOPIC, make_markers(), T0)  # one type per topic
    with pytest.raises(TypeError):
        writer.write("/not_a_message", object(), T0)
    writer.close()
    writer.close()  # idempotent
    with pytest.raises(ValueError):
        writer.write(BANK_TOPIC, make_bank(1), T0)


# --------------------------------------------------------------------------- #
# (a) rosbags decodes from the embedded schemas alone
# --------------------------------------------------------------------------- #

def test_rosbags_reads_custom_types_from_schemas(recorded):
    bag_dir, written = recorded
    # No default_typestore: rosbags must build every type from the mcap schemas,
    # and it checks the RIHS01 hashes in metadata.yaml against what it built.
    with AnyReader([bag_dir]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == {
            BANK_TOPIC: "aa_interfaces/msg/CandidateBank",
            MARKER_TOPIC: "visualization_msgs/msg/MarkerArray",
        }
        for connection in reader.connections:
            assert connection.msgdef.format == MessageDefinitionFormat.MSG
        marker_conn = next(c for c in reader.connections if c.topic == MARKER_TOPIC)
        qos = marker_conn.ext.offered_qos_profiles
        assert len(qos) == 1 and qos[0].durability == QosDurability.TRANSIENT_LOCAL
        decoded = [(c.topic, t, reader.deserialize(raw, c.msgtype))
                   for c, t, raw in reader.messages()]

    assert [(topic, stamp) for topic, stamp, _ in decoded] == [(w[0], w[2]) for w in written]
    for i, (_, _, bank) in enumerate(decoded[:3]):
        source = written[i][3]
        assert bank.header.frame_id == source.header.frame_id
        assert bank.header.stamp.sec == source.header.stamp.sec
        assert bank.funnel.retained == 10 + i
        assert bank.funnel.generated == 100 + i
        assert bank.seed == 42 + i
        assert list(bank.notes) == list(source.notes)
        assert bank.tcp_offset.position.z == pytest.approx(0.1034)
        assert len(bank.candidates) == 2
        for cand, src in zip(bank.candidates, source.candidates):
            assert cand.candidate_id == src.candidate_id
            assert cand.stage == ActionCandidate.STAGE_RETAINED
            pose = cand.params.ee_poses[0]
            assert (pose.position.x, pose.position.y, pose.position.z) == (
                src.params.ee_poses[0].position.x, -0.5, src.params.ee_poses[0].position.z)
            assert [(m.name, m.value) for m in cand.validation.metrics] == [
                (m.name, m.value) for m in src.validation.metrics]
            assert cand.diversity.cluster_id == -1
    markers = decoded[3][2]
    assert [m.ns for m in markers.markers] == ["candidates", "empty"]
    assert markers.markers[0].text == "best"
    assert markers.markers[0].points[1].z == pytest.approx(0.3)
    assert markers.markers[0].color.g == pytest.approx(0.5)


# --------------------------------------------------------------------------- #
# (b) our reader
# --------------------------------------------------------------------------- #

def test_read_messages_round_trips(recorded):
    bag_dir, written = recorded
    from_dir = list(read_messages(bag_dir))
    assert from_dir == written  # rclpy messages compare field by field
    assert list(read_messages(bag_dir / "session_0.mcap")) == written
    assert list(read_messages(bag_dir, topics=[MARKER_TOPIC])) == written[3:]


def test_read_messages_in_log_time_order(tmp_path):
    with BagWriter(tmp_path / "order") as writer:
        for stamp in (30, 10, 20):
            writer.write(BANK_TOPIC, make_bank(stamp), stamp)
    assert [s for _, _, s, _ in read_messages(tmp_path / "order")] == [10, 20, 30]
    assert [s for _, _, s, _ in read_messages(tmp_path / "order", log_time_order=False)] == [
        30, 10, 20]


def test_serialized_bytes_are_exact_cdr():
    # rmw_serialize pads with uninitialised bytes; strict readers need the exact length.
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.EMPTY)
    for msg, type_name in [(make_bank(1), "aa_interfaces/msg/CandidateBank"),
                           (make_markers(), "visualization_msgs/msg/MarkerArray"),
                           (ActionCandidate(), "aa_interfaces/msg/ActionCandidate")]:
        store.register(get_types_from_msg(message_definition(type_name), type_name))
        data = bagmod._serialize(msg)
        store.deserialize_cdr(data, type_name)  # raises on trailing bytes
        # Same length as an independent serializer (padding byte values may differ).
        assert len(store.serialize_cdr(store.deserialize_cdr(data, type_name), type_name)) == len(
            data)


# --------------------------------------------------------------------------- #
# (c) message definitions
# --------------------------------------------------------------------------- #

def _rclpy_closure(cls, seen=None):
    """Transitive nested types of a message class, from rclpy's own SLOT_TYPES."""
    seen = set() if seen is None else seen
    for slot in cls.SLOT_TYPES:
        while isinstance(slot, idl.AbstractNestedType):
            slot = slot.value_type
        if isinstance(slot, idl.NamespacedType):
            name = "/".join(slot.namespaced_name())
            if name not in seen:
                seen.add(name)
                module = __import__(f"{slot.namespaces[0]}.msg", fromlist=[slot.name])
                _rclpy_closure(getattr(module, slot.name), seen)
    return seen


@pytest.mark.parametrize("cls", [CandidateBank, MarkerArray])
def test_message_definition(cls):
    type_name = f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"
    text = message_definition(type_name)
    main_msg = pathlib.Path(sys.prefix, "share", type_name.split("/")[0], "msg",
                            f"{cls.__name__}.msg")
    if main_msg.is_file():
        assert text.startswith(main_msg.read_text())

    headers = re.findall(r"^MSG: (\S+)$", text, flags=re.M)
    assert len(headers) == len(set(headers)), "each dependency exactly once"
    # Every delimiter is a line of exactly 80 '=' directly followed by "MSG: ".
    assert text.count("=" * 80) == len(headers)
    assert len(re.findall(r"^={80}\nMSG: ", text, flags=re.M)) == len(headers)
    assert not re.search(r"={81}", text)
    # The dependency set matches what the generated Python class nests.
    expected = {n.replace("/msg/", "/") for n in _rclpy_closure(cls)}
    assert set(headers) == expected
    # And an independent parser turns it into all types.
    parsed = get_types_from_msg(text, type_name)
    assert set(parsed) == {type_name} | {n.replace("/", "/msg/") for n in expected}


def test_candidate_bank_definition_has_required_dependencies():
    text = message_definition("aa_interfaces/msg/CandidateBank")
    for needed in ("MSG: geometry_msgs/Pose", "MSG: std_msgs/Header",
                   "MSG: builtin_interfaces/Time", "MSG: aa_interfaces/ActionCandidate",
                   "MSG: aa_interfaces/Metric"):
        assert re.search(rf"^{re.escape(needed)}$", text, flags=re.M), needed
    assert message_definition("aa_interfaces/CandidateBank") == text  # short form too
    with pytest.raises(LookupError):
        message_definition("aa_interfaces/msg/NoSuchType")
    with pytest.raises(ValueError):
        message_definition("not a type")


def test_dependency_parsing_rules():
    text = textwrap.dedent("""\
        # comment line: geometry_msgs/Pose is not a field
        uint8 MODE_A=1          # constant
        string NAME_X=hello # string constant
        string<=10 bounded_string
        string<=5[<=3] bounded_strings
        int32 with_default 5
        float64[9] fixed_array
        Header header
          geometry_msgs/Point[] points     # unbounded array, indented
        geometry_msgs/msg/Vector3[<=4] bounded
        Sibling[3] relative_fixed
        Other relative
        builtin_interfaces/Time stamp
        wstring wide
    """)
    assert bagmod._msg_dependencies(text, "my_pkg") == {
        "std_msgs/Header", "geometry_msgs/Point", "geometry_msgs/Vector3",
        "my_pkg/Sibling", "my_pkg/Other", "builtin_interfaces/Time",
    }


# --------------------------------------------------------------------------- #
# (d) crash safety
# --------------------------------------------------------------------------- #

def test_metadata_tracks_every_write(tmp_path):
    writer = BagWriter(tmp_path / "live")
    meta_path = tmp_path / "live" / "metadata.yaml"
    info = yaml.safe_load(meta_path.read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == 0 and info["topics_with_message_count"] == []
    for i in range(3):
        writer.write(BANK_TOPIC, make_bank(i), T0 + i)
        info = yaml.safe_load(meta_path.read_text())["rosbag2_bagfile_information"]
        assert info["message_count"] == i + 1
        assert info["topics_with_message_count"][0]["message_count"] == i + 1
        assert info["duration"]["nanoseconds"] == i
    writer.close()


def _write_unclosed(bag_dir, count):
    """Write ``count`` banks, never close.

    Returns the writer, the written tuples and, per message, the file size
    before and after its write (the write is flushed, so that is on disk).
    """
    writer = BagWriter(bag_dir)
    written, before, after = [], [], []
    for i in range(count):
        msg = make_bank(i)
        before.append(writer.mcap_path.stat().st_size)
        writer.write(BANK_TOPIC, msg, T0 + i)
        after.append(writer.mcap_path.stat().st_size)
        written.append((BANK_TOPIC, "aa_interfaces/msg/CandidateBank", T0 + i, msg))
    return writer, written, before, after


def test_unclosed_and_truncated_file_is_readable(tmp_path):
    bag_dir = tmp_path / "unclosed"
    writer, written, before, after = _write_unclosed(bag_dir, 5)
    mcap_bytes = writer.mcap_path.read_bytes()
    assert len(mcap_bytes) == after[-1]

    # Never closed: no footer, yet everything is there.
    assert list(read_messages(bag_dir)) == written
    assert list(read_messages(writer.mcap_path)) == written

    # Cut the last third (as a kill mid-write would), then a spread of other
    # points: inside the header, inside chunks, at and around record edges.
    third = len(mcap_bytes) * 2 // 3
    cuts = {third, 0, 4, 8, 20, len(mcap_bytes) - 1}
    cuts |= {s + d for s in before + after for d in (-9, -1, 0, 1, 9, 50)}
    for cut in sorted(c for c in cuts if 0 <= c <= len(mcap_bytes)):
        writer.mcap_path.write_bytes(mcap_bytes[:cut])
        got = list(read_messages(bag_dir))
        # A message is back once its chunk is whole (its trailing MessageIndex
        # record is not needed), and never while its write had not started.
        at_least = sum(1 for s in after if s <= cut)
        at_most = sum(1 for s in before if s < cut)
        assert at_least <= len(got) <= at_most, f"cut at {cut} bytes"
        assert got == written[:len(got)], f"cut at {cut} bytes"
        if cut == third:
            assert len(got) >= 1  # the first chunk also carries the schema text


def test_closed_file_with_footer_cut_off(recorded):
    bag_dir, written = recorded
    mcap_path = bag_dir / "session_0.mcap"
    data = mcap_path.read_bytes()
    for cut in (len(data) - 1, len(data) - 40, len(data) * 9 // 10):
        mcap_path.write_bytes(data[:cut])
        # Whatever remains of the summary is ignored; messages come from the data section.
        got = list(read_messages(bag_dir))
        assert got == written[:len(got)]
        assert len(got) >= 3


CHILD = textwrap.dedent("""\
    import os, signal, sys
    sys.path.insert(0, sys.argv[2])
    sys.path.insert(0, sys.argv[3])
    from aa_ros.bag import BagWriter
    from test_bag import BANK_TOPIC, T0, make_bank
    writer = BagWriter(sys.argv[1])
    for i in range(5):
        writer.write(BANK_TOPIC, make_bank(i), T0 + i)
    print("written", flush=True)
    os.kill(os.getpid(), signal.SIGKILL)  # no close(), no atexit, no buffers flushed
""")


def test_killed_process_leaves_readable_bag(tmp_path):
    bag_dir = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(bag_dir), str(REPO_ROOT),
         str(pathlib.Path(__file__).parent)],
        capture_output=True, text=True, timeout=60, env=env, check=False)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert "written" in proc.stdout

    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == 5
    got = list(read_messages(bag_dir))
    assert got == [(BANK_TOPIC, "aa_interfaces/msg/CandidateBank", T0 + i, make_bank(i))
                   for i in range(5)]


def test_a_writer_records_each_topics_offered_qos_when_the_caller_names_none(tmp_path):
    from aa_interfaces.msg import Rollout as RolloutMsg
    from aa_ros import qos as graph_qos

    bag_dir = tmp_path / "with_qos"
    with BagWriter(bag_dir, fsync=False, qos_of=graph_qos.topic_qos) as writer:
        writer.write(BANK_TOPIC, CandidateBank(), T0)
        writer.write(graph_qos.ROLLOUT_TOPIC, RolloutMsg(), T0 + 1)
    with AnyReader([bag_dir]) as reader:
        offered = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert offered[BANK_TOPIC][0].durability == QosDurability.TRANSIENT_LOCAL
    assert offered[BANK_TOPIC][0].depth == graph_qos.BANK_QOS.depth
    assert offered[bagmod.topic_name(graph_qos.ROLLOUT_TOPIC)][0].depth == graph_qos.ROLLOUT_QOS.depth


def _rosbags_store(type_name: str, definition: str):
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(definition, type_name))
    return store


def _retyped(value, store):
    """A rosbags message (or value) rebuilt with the classes of ``store``: fields it lacks are dropped."""
    import dataclasses

    if isinstance(value, (list, tuple)):
        return [_retyped(v, store) for v in value]
    if not dataclasses.is_dataclass(value):
        return value
    cls = store.types[value.__msgtype__]
    return cls(**{f.name: _retyped(getattr(value, f.name), store) for f in dataclasses.fields(cls)})


def test_banks_from_before_contact_links_and_spheres_still_read(tmp_path):
    """A CandidateBank recorded when CandidateParams had no contact_links / contact_spheres.

    The fields were appended to a type nested two levels down, so every candidate's later
    fields (trajectory, validation, diversity) and every later candidate sit 8 bytes earlier
    in the old CDR than the installed type expects."""
    from mcap.writer import Writer

    from aa_interfaces.msg import Waypoint

    bank = make_bank(1)
    for k, cand in enumerate(bank.candidates):
        cand.params.joint_names = ["joint_0.0", "joint_1.0"]
        cand.params.joint_positions = [0.1 * k, 0.2]
        cand.trajectory.family = "pregrasp-grasp-squeeze-lift"
        cand.trajectory.waypoints = [Waypoint(label="grasp", time_from_start=0.5, joint_positions=[0.3, 0.4])]
        cand.diversity.contact_mode = "convex_hold"
    name = "aa_interfaces/msg/CandidateBank"
    now = message_definition(name)
    assert "string[] contact_links" in now and "string[] contact_spheres" in now
    old = "\n".join(line for line in now.splitlines()
                    if not line.startswith(("string[] contact_links", "string[] contact_spheres")))
    # the old payload, made by an independent encoder from the old definition
    data = _rosbags_store(name, old).serialize_cdr(
        _retyped(_rosbags_store(name, now).deserialize_cdr(bagmod._serialize(bank), name), _rosbags_store(name, old)),
        name)
    assert len(data) == len(bagmod._serialize(bank)) - 8 * len(bank.candidates)
    path = tmp_path / "old.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        channel = w.register_channel(BANK_TOPIC, "cdr", w.register_schema(name, "ros2msg", old.encode()))
        w.add_message(channel, log_time=5, data=bytes(data), publish_time=5)
        w.finish()
    # the installed type cannot take the old bytes as they are
    from rclpy.serialization import deserialize_message
    try:
        as_is = deserialize_message(bytes(data), CandidateBank)
    except Exception:  # noqa: BLE001 - any failure to decode shows the same
        as_is = None
    assert as_is != bank
    ((topic, type_name, stamp, back),) = list(read_messages(path))
    assert (topic, type_name, stamp) == (BANK_TOPIC, name, 5)
    assert back == bank
    assert [list(c.params.contact_links) for c in back.candidates] == [[], []]
    assert back.candidates[1].trajectory.waypoints[0].joint_positions.tolist() == [0.3, 0.4]

    from aa_ros.conversions import candidates_from_msg

    core = candidates_from_msg(back.candidates)
    assert [c.params.contact_spheres for c in core] == [(), ()]
    assert core[1].params.joint_positions == (0.1, 0.2) and core[0].diversity.contact_mode == "convex_hold"
