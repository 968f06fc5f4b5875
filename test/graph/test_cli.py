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
    proc = subprocess.run([str(AA), "annotate", str(MUG_URDF), "--skills", "grasp", "--json", "--budget", "1200",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout)
    (asset,) = report["assets"]
    assert asset["success"], asset["message"]
    fig = asset["skills"]["grasp"]
    assert fig["retained"] >= 200
    assert fig["generated"] >= fig["geometry_feasible"] >= fig["physics_validated"] >= fig["retained"]
    assert 0 < fig["pass_rate"] <= 1 and fig["retained_per_min"] > 0
    ann = asset["annotation"]
    assert {"body", "handle"} <= {p["label"] for p in ann["parts"]} and ann["coverage"] >= 0.95
    assert ann["language_backend"] == "offline" and "material" in ann["uncertain_attributes"]
    assert pathlib.Path(ann["previews"], "grasps.png").is_file()
    grasps = asset["grasps"]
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
