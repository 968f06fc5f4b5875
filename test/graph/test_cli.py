"""The README's acceptance command: `aa annotate mug.urdf --skills grasp --json`."""
import json
import subprocess
import sys
import pathlib

import pytest

from aa_testing import MUG_URDF, spun_node

pytestmark = pytest.mark.graph
AA = pathlib.Path(sys.executable).parent / "aa"


def test_aa_annotate_json_on_the_mug(tmp_path):
    # The README command plus a budget, to keep the suite short on 2 cores.
    proc = subprocess.run([str(AA), "annotate", str(MUG_URDF), "--skills", "grasp", "--json", "--budget", "500",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout)
    (asset,) = report["assets"]
    assert asset["success"], asset["message"]
    fig = asset["skills"]["grasp"]
    assert fig["retained"] >= 100
    assert fig["generated"] >= fig["geometry_feasible"] >= fig["physics_validated"] >= fig["retained"]
    assert 0 < fig["pass_rate"] <= 1 and fig["retained_per_min"] > 0
    ann = asset["annotation"]
    assert {"body", "handle"} <= {p["label"] for p in ann["parts"]} and ann["coverage"] >= 0.95
    assert ann["language_backend"] == "offline" and "material" in ann["uncertain_attributes"]
    assert pathlib.Path(ann["previews"], "candidates.png").is_file()
    grasps = asset["candidates"]
    assert len(grasps) == fig["retained"]
    for g in grasps:
        assert g["validated"] and g["lift"] >= 0.95
        assert g["link"] == "panda_hand" and g["frame"] == "asset/mug"
        assert len(g["position"]) == 3 and len(g["quat_xyzw"]) == 4 and 0 < g["width"] <= 0.08
    bag = pathlib.Path(asset["bag_path"])
    assert bag.parent == tmp_path and bag.is_dir()
    # `aa bank` reads the bag back.
    summary = subprocess.run([str(AA), "bank", str(bag)], capture_output=True, text=True, timeout=120)
    assert summary.returncode == 0, summary.stderr
    for bank_id in {g["bank_id"] for g in grasps}:
        assert bank_id in summary.stdout
    retained = [int(line.split("retained ")[1]) for line in summary.stdout.splitlines() if "funnel:" in line]
    assert sum(retained) == fig["retained"]


def test_aa_replay_republishes_a_bag(tmp_path):
    """Bank written by a core-only writer, replayed by `aa replay`, received over DDS."""
    import random
    import time

    from aa_interfaces.msg import ActionCandidate, CandidateBank
    from aa_ros import qos
    from aa_ros.bag import BagWriter

    bag = tmp_path / "replay_me"
    with BagWriter(bag) as writer:
        for k in range(3):
            m = CandidateBank(bank_id=f"bank-{k}", skill="grasp",
                              candidates=[ActionCandidate(candidate_id=f"c{k}-{i}") for i in range(k + 1)])
            writer.write(qos.BANK_TOPIC, m)
    domain = random.SystemRandom().randint(1, 101)
    replay = subprocess.Popen([str(AA), "replay", str(bag), "--domain", str(domain), "--hold", "30"],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    got = {}
    try:
        with spun_node(domain, "replay_listener") as node:
            node.create_subscription(CandidateBank, qos.BANK_TOPIC,
                                     lambda m: got.setdefault(m.bank_id, m), qos.BANK_QOS)
            deadline = time.monotonic() + 30
            while len(got) < 3 and time.monotonic() < deadline:
                time.sleep(0.1)
    finally:
        replay.terminate()
        out = replay.communicate(timeout=30)[0]
    assert sorted(got) == ["bank-0", "bank-1", "bank-2"], out
    assert [c.candidate_id for c in got["bank-2"].candidates] == ["c2-0", "c2-1", "c2-2"]


# --- asset roots: the flags and the command lines the graph is started with (no DDS) ---

ODD_ROOTS = ["a b", "c,d", "it's", "e: #f", "[g]"]  # folder names YAML would misread unquoted
PARAM_PROBE = """
import sys, rclpy
from rclpy.parameter import Parameter
rclpy.init(args=sys.argv)
node = rclpy.create_node("probe")
node.declare_parameter("asset_roots", Parameter.Type.STRING_ARRAY)
print("\\n".join(node.get_parameter("asset_roots").value))
"""


def test_graph_passes_asset_roots_to_the_nodes_that_read_assets(tmp_path):
    from aa_cli.graph import Graph

    roots = []
    for name in ODD_ROOTS:
        (tmp_path / name).mkdir()
        roots.append(str(tmp_path / name))
    graph = Graph(0, 2, tmp_path / "bags", asset_roots=roots)
    by_name = {m.name: m.cmd for m in graph.members}
    values = {}
    for name, cmd in by_name.items():
        values[name] = [a.split(":=", 1)[1] for a in cmd if a.startswith("asset_roots:=")]
    assert {n for n, v in values.items() if v} == {"aa_vl_node", "aa_candidate_node", "aa_rollout_node"}
    # the value as a node parses it: the ROS arguments of the coordinator's command line
    cmd = by_name["aa_candidate_node"]
    ros_args = cmd[cmd.index("--ros-args"):]
    probe = subprocess.run([sys.executable, "-c", PARAM_PROBE, *ros_args], capture_output=True, text=True,
                           timeout=60)
    assert probe.returncode == 0, probe.stderr
    assert probe.stdout.splitlines() == roots
    # no roots: the parameter keeps its default (any readable path)
    assert not any(a.startswith("asset_roots:=") for m in Graph(0, 1, tmp_path / "bags").members for a in m.cmd)


def test_asset_root_flags_and_defaults(tmp_path, monkeypatch):
    from aa_cli.main import build_parser, up_asset_roots
    from aa_cli.session import private_asset_roots
    from aa_testing import DATA

    ap = build_parser()
    for argv in (["up"], ["annotate", "x.urdf"], ["bench"], ["rollout", "x.urdf"]):
        args = ap.parse_args(argv + ["--asset-root", "A", "--asset-root", "B"])
        assert args.asset_root == ["A", "B"], argv
    monkeypatch.chdir(tmp_path)
    assert up_asset_roots(ap.parse_args(["up"])) == [str(tmp_path), str(DATA)]
    assert up_asset_roots(ap.parse_args(["up", "--asset-root", "A"])) == ["A"]
    # a private graph: the inputs' folders, pybullet_data's, --out and every --asset-root (existing ones)
    (tmp_path / "meshes").mkdir()
    (tmp_path / "extra").mkdir()
    (tmp_path / "out").mkdir()
    args = ap.parse_args(["annotate", "meshes/a.obj", "--out", "out", "--asset-root", "extra"])
    roots = private_asset_roots(args, ["meshes/a.obj", "meshes/b.obj", "missing/c.obj", str(MUG_URDF)])
    assert roots == [str(tmp_path / "meshes"), str(DATA / "objects"), str(DATA), str(tmp_path / "out"),
                     str(tmp_path / "extra")]


def test_asset_root_that_is_not_a_folder_is_refused(tmp_path, capsys):
    from aa_cli.main import main

    assert main(["annotate", str(MUG_URDF), "--asset-root", str(tmp_path / "nope")]) == 2
    assert f"--asset-root {tmp_path / 'nope'}: not a folder" in capsys.readouterr().err
