"""The README's acceptance command: `aa annotate mug.urdf --skills grasp --json`."""
import json
import subprocess
import sys
import pathlib

import pytest

from aa_testing import MUG_URDF

pytestmark = pytest.mark.graph
AA = pathlib.Path(sys.executable).parent / "aa"


def test_aa_annotate_json_on_the_mug(tmp_path):
    proc = subprocess.run([str(AA), "annotate", str(MUG_URDF), "--skills", "grasp", "--json",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout)
    (asset,) = report["assets"]
    assert asset["success"], asset["message"]
    fig = asset["skills"]["grasp"]
    assert fig["retained"] >= 200
    assert fig["generated"] >= fig["geometry_feasible"] >= fig["physics_validated"] >= fig["retained"]
    assert 0 < fig["pass_rate"] <= 1 and fig["retained_per_min"] > 0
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
