import pytest

from aa_cli.main import expand_assets
from aa_core.banks.metrics import PairFigures, skill_rows, stopped_at


def test_paper_metrics_from_pairs():
    pairs = [
        PairFigures("a", "grasp", True, 100, 60, 60, 30, 20, wall_time=10.0, clusters=12),
        PairFigures("b", "grasp", True, 100, 40, 40, 10, 0, wall_time=10.0, clusters=0),
        PairFigures("c", "grasp", False),                       # failed asset: attempted, not ready
        PairFigures("a", "bi_grasp", True, 50, 10, 10, 5, 4, wall_time=10.0),
    ]
    rows = skill_rows(pairs, wall_seconds=30.0)
    g = rows["grasp"]
    assert (g.pairs, g.ready_pairs, g.generated, g.retained) == (3, 1, 200, 20)
    # Pass is the paper's: validated over generated; sim-pass over simulated (IK-feasible)
    assert g.pass_rate == pytest.approx(40 / 200)
    assert g.sim_pass_rate == pytest.approx(40 / 100)
    assert g.ready_rate == pytest.approx(1 / 3)
    assert g.accept_per_ready == pytest.approx(20.0)
    assert g.ann_per_min == pytest.approx(60 * 20 / 30)
    assert g.median_clusters == 12            # only ready pairs count
    b = rows["bi_grasp"]
    assert b.pass_rate == pytest.approx(0.1) and b.sim_pass_rate == pytest.approx(0.5)
    assert b.median_clusters is None
    # Without a batch wall clock, the pairs' own times add up.
    assert skill_rows(pairs)["grasp"].ann_per_min == pytest.approx(60 * 20 / 20)


def test_the_bench_names_where_an_asset_retained_nothing():
    def pair(**kw):
        return PairFigures(asset="a", skill="dex_grasp", succeeded=kw.pop("ok", True), **kw)

    assert stopped_at(pair(generated=0)) == "no proposal"
    assert stopped_at(pair(generated=9, geometry_feasible=9, ik_feasible=0)) == "optimizer"
    assert stopped_at(pair(generated=9, geometry_feasible=9, ik_feasible=8, physics_validated=0)) == "validation"
    assert stopped_at(pair(generated=9, geometry_feasible=9, ik_feasible=8, physics_validated=3, retained=2)) == ""
    assert stopped_at(pair(ok=False)) == "request failed"


def test_asset_lists_globs_and_files(tmp_path):
    (tmp_path / "a.obj").write_text("")
    (tmp_path / "b.obj").write_text("")
    listing = tmp_path / "assets.txt"
    listing.write_text("# my assets\na.obj\n\n/abs/c.urdf\n")
    got = expand_assets([str(tmp_path / "*.obj"), f"@{listing}", str(listing), "plain.stl"])
    assert got == [str(tmp_path / "a.obj"), str(tmp_path / "b.obj"),
                   str(tmp_path / "a.obj"), "/abs/c.urdf",
                   str(tmp_path / "a.obj"), "/abs/c.urdf", "plain.stl"]
