"""Pairwise requests (an active asset acting on a passive partner): what the coordinator, the workers and
the CLI do with ``partner_uri``.

The pure pieces (request checks, run order, the partner's place in banks, markers, worker requests and the
CLI's batch items) run without a graph against stand-in skills; the refusals, an old-style request and a
whole peg-and-hole annotation run against the module's shared graph (``ros``).
"""
import copy
import json
import logging
import pathlib
import random
import subprocess
import sys
import threading
import types

import numpy as np
import pytest

from aa_core.skills.grasp.skill import Grasp
from aa_testing import DATA, MUG_URDF, skill_view, wait_future

pytestmark = pytest.mark.graph
SMALL = DATA / "cube_small.urdf"
LOG = logging.getLogger("test_pairwise_request")
AA = pathlib.Path(sys.executable).parent / "aa"


# --------------------------------------------------------------------------- stand-ins

def _skill(name, pairwise=False, holding_skill=""):
    """A skill with the grasp family's drawing and ranking, named ``name``."""
    from aa_core import skills

    s = copy.copy(skills.get("grasp"))
    s.name, s.pairwise, s.holding_skill = name, pairwise, holding_skill
    return s


class PairwiseSkill(Grasp):
    """A pairwise skill that records how each stage is called (grasp's ranking, frames and drawing)."""

    name = "insertion"
    pairwise = True
    holding_skill = "grasp"

    def __init__(self):
        self.calls = []

    def generate(self, asset, emb, budget, seed, anchors, logger, pair=None):
        self.calls.append(("generate", anchors, pair))
        # two (active, passive) anchor pairs sharing the passive anchor, named on the candidates; the second
        # one first
        return [_candidate(f"p{k}", ("peg/1>hole/0", "peg/0>hole/0")[k % 2], 0.1 * k, stage=0, skill=self.name)
                for k in range(4)]

    def augment(self, asset, validated, emb, seed, symmetry, partner=None):
        self.calls.append(("augment", partner))
        return []


class SingleSkill(Grasp):
    """A non-pairwise skill whose stages have the old signatures: a new keyword would raise TypeError."""

    name = "grasp"

    def __init__(self):
        self.calls = []

    def generate(self, asset, emb, budget, seed, anchors, logger):
        self.calls.append(("generate", anchors))
        return [_candidate(f"g{k}", anchors.anchor_ids[0], 0.0, stage=0) for k in range(3)]

    def augment(self, asset, validated, emb, seed, symmetry):
        self.calls.append(("augment",))
        return []


def _candidate(cid, anchor, y, stage=4, score=0.0, passed=True, skill="grasp"):
    from aa_core.schema import Candidate, Params, Pose, Validation

    pose = Pose((0.0, y, 0.1), (1.0, 0.0, 0.0, 0.0))
    return Candidate(candidate_id=cid, skill=skill, object_id="peg", anchor_id=anchor, affordance="insert-into",
                     params=Params(end_effectors=("panda_hand",), ee_poses=(pose,), widths=(0.03,)),
                     validation=Validation(simulated=passed, passed=passed), score=score, stage=stage)


def _bank(skill, candidates, anchor="peg/part/0", frame="asset/peg"):
    from aa_core.schema import Bank, Funnel, Pose

    return Bank(bank_id=f"peg/{skill}/{anchor}", asset_id="peg", asset_uri="/peg.urdf", anchor_id=anchor,
                skill=skill, embodiment="franka_panda", ee_link="panda_hand", frame_id=frame, tcp_offset=Pose(),
                seed=0, funnel=Funnel(retained=len(candidates)), timing=(), wall_time=0.0,
                candidates=tuple(candidates))


class FakePool:
    """Answers like a worker pool: every candidate feasible (optimizers) or passing (validators)."""

    def __init__(self, stage):
        self.stage, self.partners = stage, []

    def workers(self):
        return ["w0"]

    def run(self, asset_msg, embodiment, candidates, batch, progress, cancelled, cost_class="", partner_msg=None):
        from aa_core.schema import Validation
        from aa_ros.conversions import candidates_from_msg, candidates_msg

        self.partners.append(partner_msg)
        out = candidates_from_msg(candidates)
        if self.stage == "validate":
            out = [c.replace(stage=3, validation=Validation(simulated=True, passed=True)) for c in out]
        else:
            out = [c.replace(stage=2) for c in out]
        return candidates_msg(out)


def _coordinator():
    """The coordinator's skill pipeline (its real methods) on fake pools, without ROS."""
    from aa_candidate_node.node import CandidateNode

    class Stub:
        _run_skill = CandidateNode._run_skill
        _optimize_all = CandidateNode._optimize_all
        _validate_all = CandidateNode._validate_all
        _pooled = CandidateNode._pooled

        def __init__(self):
            self._optimizers, self._validators = FakePool("optimize"), FakePool("validate")
            self._core_log = LOG
            self.cfg = types.SimpleNamespace(validator_batch=64)

        def get_logger(self):
            return LOG

    return Stub()


@pytest.fixture(scope="module")
def mug_asset():
    from aa_core.assets.loading import load_asset

    return load_asset(str(MUG_URDF))


@pytest.fixture(scope="module")
def hole_asset():
    from aa_core.assets.loading import load_asset

    return load_asset(str(SMALL))


# --------------------------------------------------------------------------- request checks (pure)

def test_a_partner_needs_a_pairwise_skill_and_a_pairwise_skill_needs_a_partner():
    from aa_candidate_node.node import check_pairing
    from aa_core.errors import ConfigError

    grasp, insertion, hanging = _skill("grasp"), _skill("insertion", True, "grasp"), _skill("hanging", True, "grasp")
    check_pairing([grasp], "/a/peg.urdf", "", ["insertion"])
    check_pairing([grasp, insertion], "/a/peg.urdf", "/a/hole.urdf", ["insertion"])
    with pytest.raises(ConfigError) as e:
        check_pairing([grasp, insertion], "/a/peg.urdf", "", ["insertion"])
    assert str(e.value) == ("skill insertion is pairwise: name the passive object it acts on (partner_uri; "
                            "aa annotate ACTIVE --partner PASSIVE --skills insertion)")
    with pytest.raises(ConfigError, match="skills insertion, hanging are pairwise: name the passive object they"):
        check_pairing([insertion, hanging], "/a/peg.urdf", "", ["insertion", "hanging"])
    with pytest.raises(ConfigError) as e:
        check_pairing([grasp], "/a/peg.urdf", "/a/hole.urdf", ["insertion", "hanging"])
    assert str(e.value) == ("partner_uri '/a/hole.urdf' names a passive object, but no skill of the request (grasp) "
                            "is pairwise; pairwise skills: insertion, hanging")
    with pytest.raises(ConfigError, match="no pairwise skill is implemented yet"):
        check_pairing([grasp], "/a/peg.urdf", "/a/hole.urdf", [])
    # the partner is another object, however the same file is spelt
    for partner in ("/a/peg.urdf", "file:///a/peg.urdf", "/a/../a/peg.urdf"):
        with pytest.raises(ConfigError, match="is the asset itself"):
            check_pairing([insertion], "/a/peg.urdf", partner, ["insertion"])


def test_the_holding_skill_runs_first_once_and_only_when_the_request_lacks_it():
    from aa_candidate_node.node import run_order
    from aa_core.errors import ConfigError

    grasp, articulation = _skill("grasp"), _skill("articulation")
    insertion, hanging = _skill("insertion", True, "grasp"), _skill("hanging", True, "grasp")
    looked_up = []

    def get(name):
        looked_up.append(name)
        return grasp

    assert [s.name for s in run_order([insertion, hanging], get)] == ["grasp", "insertion", "hanging"]
    assert looked_up == ["grasp"]
    # asked for: it keeps its place among the non-pairwise skills, which all run before the pairwise ones
    assert [s.name for s in run_order([insertion, articulation, grasp], get)] == ["articulation", "grasp",
                                                                                "insertion"]
    assert looked_up == ["grasp"]
    assert [s.name for s in run_order([articulation, grasp], get)] == ["articulation", "grasp"]
    with pytest.raises(ConfigError, match="names no holding_skill"):
        run_order([_skill("insertion", True, "")], get)
    with pytest.raises(ConfigError, match="holds the asset by hanging, which is pairwise itself"):
        run_order([_skill("insertion", True, "hanging")], lambda name: hanging)


def test_default_skills_take_the_pairwise_ones_only_with_a_partner():
    from aa_candidate_node.node import default_skill_names

    registry = {s.name: s for s in (_skill("grasp"), _skill("insertion", True, "grasp"), _skill("articulation"),
                                    _skill("hanging", True, "grasp"))}
    served = ["grasp", "insertion", "articulation"]
    assert default_skill_names(served, False, registry) == ["grasp", "articulation"]
    assert default_skill_names(served, True, registry) == ["grasp", "insertion", "articulation"]


def test_the_pair_holds_the_asset_by_its_retained_grasps_best_first(mug_asset, hole_asset):
    from aa_candidate_node.node import pair_for

    insertion = _skill("insertion", True, "grasp")
    banks = [_bank("grasp", [_candidate("a", "peg/part/0", 0.0, score=0.4)]),
             _bank("grasp", [_candidate("b", "peg/part/1", 0.01, score=0.9),
                             _candidate("c", "peg/part/1", 0.02, score=0.1)], "peg/part/1"),
             _bank("dex_grasp", [_candidate("d", "peg/part/0", 0.0, score=1.0)])]
    pair, why = pair_for(insertion, banks, mug_asset, hole_asset)
    assert why is None and pair.partner is hole_asset
    assert [c.candidate_id for c in pair.grasps] == ["b", "a", "c"]
    pair, why = pair_for(insertion, [_bank("grasp", [])], mug_asset, hole_asset)
    assert pair is None and why == "insertion: no retained grasp of mug to hold it by"


def test_an_unloadable_partner_is_named_in_the_error():
    from aa_candidate_node.node import CandidateNode, StageError

    class Stub:
        _ground = object()
        asked = []

        def _call(self, client, request, what, cancelled):
            self.asked.append((request.asset_uri, what))
            raise StageError(f"asset file not found: {request.asset_uri}")

    stub = Stub()
    with pytest.raises(StageError) as e:
        CandidateNode._ground_partner(stub, "/x/hole.urdf", 0, lambda: False)
    assert str(e.value) == "partner /x/hole.urdf: asset file not found: /x/hole.urdf"
    assert stub.asked == [("/x/hole.urdf", "ground partner")]


# --------------------------------------------------------------------------- the skill pipeline (fake pools)

def test_a_pairwise_skill_gets_the_pair_and_its_banks_are_in_the_partners_frame(mug_asset, hole_asset):
    from aa_core.skills.skill import Pair
    from aa_ros.conversions import asset_msg

    node, skill, view = _coordinator(), PairwiseSkill(), skill_view("grasp")
    grounded = types.SimpleNamespace(asset=asset_msg(mug_asset))
    partner_msg = asset_msg(hole_asset)
    pair = Pair(partner=hole_asset, grasps=(_candidate("g0", "mug/part/0", 0.0),))
    banks, rejected, timing = node._run_skill(skill, grounded, mug_asset, None, None, view, 10, 0, (0.0, 1.0),
                                              lambda **_: None, lambda: False, ("a note",), pair=pair,
                                              partner_msg=partner_msg)
    # generated with the pair even with no anchor labels; augmented with the partner
    assert skill.calls[0] == ("generate", None, pair) and skill.calls[1] == ("augment", hole_asset)
    # both pools got the partner with every request
    assert node._optimizers.partners == [partner_msg] and node._validators.partners == [partner_msg]
    # one bank per (active, passive) anchor pair, first seen first, in the partner's frame, naming it
    assert [b.anchor_id for b in banks] == ["peg/1>hole/0", "peg/0>hole/0"]
    # named by the whole pair: pairs sharing a passive anchor must not share a bank id
    assert [b.bank_id for b in banks] == [f"{mug_asset.asset_id[:8]}/insertion/peg_{k}>hole_0/franka_panda/0"
                                          for k in (1, 0)]
    assert all(b.frame_id == hole_asset.frame_id and b.asset_id == mug_asset.asset_id for b in banks)
    assert sum(len(b.candidates) for b in banks) == 4 and not rejected
    for b in banks:
        assert b.notes[0] == "a note" and len(b.notes) == 2
        assert hole_asset.name in b.notes[1] and hole_asset.uri in b.notes[1] and hole_asset.asset_id in b.notes[1]


def test_a_non_pairwise_skill_is_called_as_before(mug_asset):
    from aa_core.grounding.anchoring import AnchorLabels
    from aa_ros.conversions import asset_msg

    node, skill, view = _coordinator(), SingleSkill(), skill_view("grasp")
    labels = AnchorLabels(("mug/part/0",), ("grasp-for-use",), piece_labels=[0])
    banks, _, _ = node._run_skill(skill, types.SimpleNamespace(asset=asset_msg(mug_asset)), mug_asset, labels, None,
                                  view, 10, 0, (0.0, 1.0), lambda **_: None, lambda: False, ("a note",))
    assert [c[0] for c in skill.calls] == ["generate", "augment"]
    assert node._optimizers.partners == [None] and node._validators.partners == [None]
    assert [(b.anchor_id, b.frame_id, b.notes) for b in banks] == [("mug/part/0", mug_asset.frame_id, ("a note",))]


def test_an_incompatible_pair_is_the_skills_answer_not_a_crash(mug_asset, hole_asset):
    from aa_candidate_node.node import Unpaired
    from aa_core.errors import AnnotateError
    from aa_core.skills.skill import Pair
    from aa_ros.conversions import asset_msg

    class Incompatible(PairwiseSkill):
        def generate(self, *args, **kwargs):
            raise AnnotateError("no peg tip fits a rim of hole")

    with pytest.raises(Unpaired, match="^insertion: no peg tip fits a rim of hole$"):
        _coordinator()._run_skill(Incompatible(), types.SimpleNamespace(asset=asset_msg(mug_asset)), mug_asset, None,
                                  None, skill_view("grasp"), 10, 0, (0.0, 1.0), lambda **_: None, lambda: False, (),
                                  pair=Pair(partner=hole_asset), partner_msg=asset_msg(hole_asset))


def test_markers_draw_pairwise_banks_in_the_partners_frame(mug_asset, hole_asset):
    from aa_candidate_node.markers import bank_markers

    grasp, insertion = _skill("grasp"), _skill("insertion", True, "grasp")
    view = skill_view("grasp")
    drawn = [(grasp, view, [_bank("grasp", [_candidate("g", "mug/part/0", 0.0)])], []),
             (insertion, view, [_bank("insertion", [_candidate("i", "peg|hole", 0.0)], frame=hole_asset.frame_id)],
              [_candidate("r", "peg|hole", 0.0, passed=False, stage=1)])]
    markers = bank_markers(mug_asset, drawn, None, partner=hole_asset).markers
    frames = {m.ns: m.header.frame_id for m in markers[1:]}
    assert frames == {"object": mug_asset.frame_id, "partner": hole_asset.frame_id,
                      "grasp/validated": mug_asset.frame_id, "insertion/validated": hole_asset.frame_id,
                      "insertion/rejected": hole_asset.frame_id}
    with pytest.raises(ValueError, match="pairwise skill insertion need the partner"):
        bank_markers(mug_asset, drawn, None)


# --------------------------------------------------------------------------- the workers (stand-in nodes)

def test_workers_hand_the_partner_to_pairwise_skills_only(monkeypatch, mug_asset, hole_asset):
    from aa_core import skills
    from aa_core.embodiment import load_embodiment
    from aa_core.errors import ConfigError
    from aa_interfaces.msg import Asset as AssetMsg
    from aa_interfaces.srv import OptimizeCandidates, ValidateCandidates
    from aa_optimizer_node.node import OptimizerNode
    from aa_ros.conversions import asset_msg, candidates_msg
    from aa_validator_node.node import ValidatorNode

    calls = []

    class World:
        def set_object(self, asset):
            calls.append(("set_object", asset.name))

        def set_partner(self, partner):
            calls.append(("set_partner", partner.name))

    class Fake:
        configure = staticmethod(lambda emb: types.SimpleNamespace(name=emb.name))
        optimizer_model = staticmethod(lambda emb: None)

        def __init__(self, name, pairwise):
            self.name, self.pairwise = name, pairwise

        def world(self, emb, logger):
            return World()

        def validate(self, world, candidates, validator, emb):
            calls.append(("validate", self.name, len(candidates)))
            return list(candidates)

    class Pairwise(Fake):
        def optimize(self, candidates, asset, emb, model, logger, partner=None):
            calls.append(("optimize", self.name, partner.name))
            return list(candidates)

    class Single(Fake):
        def optimize(self, candidates, asset, emb, model, logger):  # no partner keyword
            calls.append(("optimize", self.name))
            return list(candidates)

    monkeypatch.setitem(skills.REGISTRY, "insertion", Pairwise("insertion", True))
    monkeypatch.setitem(skills.REGISTRY, "grasp", Single("grasp", False))
    emb_file = load_embodiment("franka_panda")
    cands = candidates_msg([_candidate("g", "mug/part/0", 0.0, skill="grasp"),
                            _candidate("i", "peg|hole", 0.0, skill="insertion")])
    validator = types.SimpleNamespace(embodiment=lambda name: emb_file, _lock=threading.Lock(), worker_id="w",
                                      _worlds={})
    validator._world = lambda skill, emb: ValidatorNode._world(validator, skill, emb)
    validator.get_name = lambda: "w"
    optimizer = types.SimpleNamespace(embodiment=lambda name: emb_file, _models={}, _lock=threading.Lock(),
                                      _log=LOG)
    optimizer._model = lambda skill, emb: OptimizerNode._model(optimizer, skill, emb)
    for srv, handler, node in ((ValidateCandidates, ValidatorNode._validate, validator),
                               (OptimizeCandidates, OptimizerNode._optimize, optimizer)):
        req = srv.Request(asset=asset_msg(mug_asset), embodiment="franka_panda", candidates=cands,
                          partner=asset_msg(hole_asset))
        assert handler(node, req, srv.Response()).success
        with pytest.raises(ConfigError, match="^skill insertion is pairwise: the request carries no partner$"):
            handler(node, srv.Request(asset=asset_msg(mug_asset), embodiment="franka_panda", candidates=cands,
                                      partner=AssetMsg()), srv.Response())
    assert calls == [("set_object", "mug"), ("validate", "grasp", 1), ("set_object", "mug"),
                     ("set_partner", hole_asset.name), ("validate", "insertion", 1),
                     ("optimize", "grasp"), ("optimize", "insertion", hole_asset.name)]


def test_an_empty_partner_message_is_no_partner(hole_asset):
    from aa_interfaces.msg import Asset as AssetMsg
    from aa_ros.conversions import asset_msg, partner_from_msg

    assert partner_from_msg(AssetMsg()) is None
    back = partner_from_msg(asset_msg(hole_asset))
    assert (back.asset_id, back.frame_id, back.name) == (hole_asset.asset_id, hole_asset.frame_id, hole_asset.name)


# --------------------------------------------------------------------------- the CLI (no graph)

def test_list_files_and_the_partner_flag_make_active_partner_items(tmp_path):
    from aa_cli.main import build_parser, expand_assets

    (tmp_path / "sub dir").mkdir()
    listing = tmp_path / "pairs.txt"
    listing.write_text("# pegs and holes\npeg.urdf --partner hole.urdf\nsub dir/mug a.obj --partner /abs/rack.urdf\n"
                       "\nalone.urdf\n")
    assert expand_assets([f"@{listing}"]) == [(str(tmp_path / "peg.urdf"), str(tmp_path / "hole.urdf")),
                                              (str(tmp_path / "sub dir" / "mug a.obj"), "/abs/rack.urdf"),
                                              str(tmp_path / "alone.urdf")]
    # --partner pairs the items that name none; a line's own partner wins
    assert expand_assets([f"@{listing}", "x.obj"], "rack.urdf") == [
        (str(tmp_path / "peg.urdf"), str(tmp_path / "hole.urdf")),
        (str(tmp_path / "sub dir" / "mug a.obj"), "/abs/rack.urdf"),
        (str(tmp_path / "alone.urdf"), "rack.urdf"), ("x.obj", "rack.urdf")]
    for bad in ("peg.urdf --partner", "--partner hole.urdf"):
        listing.write_text(bad + "\n")
        with pytest.raises(ValueError, match=f"pairs.txt:1: '{bad}': write ACTIVE --partner PASSIVE"):
            expand_assets([f"@{listing}"])
    args = build_parser().parse_args(["annotate", "peg.urdf", "--partner", "hole.urdf", "--skills", "insertion"])
    assert (args.partner, args.skills) == ("hole.urdf", ["insertion"])
    assert build_parser().parse_args(["annotate", "peg.urdf"]).partner is None


def test_batch_items_send_the_partner_and_reports_name_it(tmp_path):
    from aa_cli.session import BatchRunner, asset_folders, item_skills
    from aa_core import skills
    from aa_interfaces.action import Annotate
    from aa_interfaces.msg import CandidateBank

    (tmp_path / "pegs").mkdir()
    (tmp_path / "holes").mkdir()
    peg, hole = tmp_path / "pegs" / "peg.urdf", tmp_path / "holes" / "hole.urdf"
    peg.write_text("<robot/>")
    hole.write_text("<robot/>")
    session = types.SimpleNamespace(client=None, annotate_watch=None)
    args = types.SimpleNamespace(skills=["insertion"], embodiment="", seed=3, budget=50, json=True, parallel=1)
    runner = BatchRunner(session, args, [(str(peg), str(hole)), str(peg)])
    goal, name = runner.goal((str(peg), str(hole)))
    assert (goal.asset_uri, goal.partner_uri, list(goal.skills), goal.seed, goal.candidate_budget, name) == (
        str(peg), str(hole), ["insertion"], 3, 50, "peg.urdf+hole.urdf")
    goal, name = runner.goal(str(peg))
    assert goal.partner_uri == "" and name == "peg.urdf"
    # the private graph may read both objects' folders
    assert asset_folders([(str(peg), str(hole))]) == [(tmp_path / "pegs").resolve(), (tmp_path / "holes").resolve()]
    # a report names the partner and shows the holding skill the coordinator ran for the pairwise one
    result = Annotate.Result(success=True, message="ok", bag_path="",
                             banks=[CandidateBank(skill="grasp"), CandidateBank(skill="insertion")])
    report = runner._report((str(peg), str(hole)), True, "ok", result)
    assert report["asset"] == str(peg) and report["partner"] == str(hole)
    assert list(report["skills"]) == ["insertion", "grasp"] and [p.skill for p in report["_pairs"]] == list(
        report["skills"])
    assert runner._report(str(peg), False, "no", None)["partner"] is None
    # no --skills: the first skill, or the pairwise ones for an item with a partner (the first while none is)
    pairwise = [n for n, s in skills.REGISTRY.items() if s.pairwise]
    assert item_skills(None, None) == [skills.implemented()[0]]
    assert item_skills(None, str(hole)) == (pairwise or [skills.implemented()[0]])
    assert item_skills(["grasp"], str(hole)) == ["grasp"]


# --------------------------------------------------------------------------- over DDS (the shared graph)

def _call(ros, uri, skills=("grasp",), budget=60, partner=None, seed=0):
    """/aa/annotate_asset; ``partner=None`` leaves the new field unset, as an old client does."""
    from aa_interfaces.srv import AnnotateAsset

    client = ros.create_client(AnnotateAsset, "/aa/annotate_asset")
    assert client.wait_for_service(timeout_sec=60), "the graph did not come up"
    req = AnnotateAsset.Request(asset_uri=str(uri), skills=list(skills), seed=seed, candidate_budget=budget)
    if partner is not None:
        req.partner_uri = str(partner)
    try:
        return wait_future(client.call_async(req), timeout=600)
    finally:
        ros.destroy_client(client)


def _bags(graph):
    return sorted(p.name for p in graph["out"].iterdir() if p.is_dir() and p.name != "logs")


def test_a_partner_without_a_pairwise_skill_is_refused(graph, ros):
    before = _bags(graph)
    r = _call(ros, MUG_URDF, skills=("grasp",), partner=SMALL)
    assert not r.success and not r.banks and not r.bag_path and _bags(graph) == before
    assert f"partner_uri '{SMALL}' names a passive object, but no skill of the request (grasp) is pairwise" \
        in r.message, r.message


def test_a_pairwise_skill_without_a_partner_is_refused(graph, ros):
    before = _bags(graph)
    r = _call(ros, MUG_URDF, skills=("insertion",))
    assert not r.success and not r.banks and not r.bag_path and _bags(graph) == before
    assert r.message.startswith("skill insertion is pairwise: name the passive object it acts on "
                                "(partner_uri; aa annotate ACTIVE --partner PASSIVE --skills insertion)"), r.message


def test_an_unloadable_partner_answers_an_error_naming_it(graph, ros, tmp_path):
    missing = tmp_path / "no_such_hole.urdf"
    before = _bags(graph)
    r = _call(ros, MUG_URDF, skills=("insertion",), partner=missing)
    assert not r.success and not r.banks and not r.bag_path and _bags(graph) == before
    # grounded after the asset, through the same service: its error names the partner
    assert r.message.startswith(f"partner {missing}: "), r.message
    assert "not found" in r.message, r.message


def test_an_old_style_request_still_annotates_without_a_partner(graph, ros):
    """A client built before partner_uri (the field left unset): banks, one annotation, no partner anywhere."""
    from aa_ros import qos
    from aa_ros.bag import read_messages, topic_name

    r = _call(ros, MUG_URDF, budget=60)
    assert r.success, r.message
    assert r.banks and all(b.skill == "grasp" and b.header.frame_id == "asset/mug" for b in r.banks)
    assert all(not any("partner" in n for n in b.notes) for b in r.banks)
    assert r.message.startswith("mug: ") and "partner" not in r.message
    got = {}
    for topic, _, _, msg in read_messages(pathlib.Path(r.bag_path)):
        got.setdefault(topic, []).append(msg)
    (annotation,) = got[topic_name(qos.ANNOTATION_TOPIC)]
    assert annotation.asset_uri == r.annotation.asset_uri
    (markers,) = got[topic_name(qos.MARKER_TOPIC)]
    assert "partner" not in {m.ns for m in markers.markers}
    bag = pathlib.Path(r.bag_path)
    previews = bag.with_name(bag.name + "-previews")
    assert (previews / "candidates.png").is_file() and not (previews / "partner").exists()


def test_a_peg_and_its_hole_annotate_over_dds_and_the_bag_resimulates(graph, ros):
    """The whole pairwise path: the peg's grasp bank first, then insertion banks per (peg, hole) frame pair
    in the hole's frame, both annotations in the bag, and the retained insertions pass again when the bag's
    candidates are simulated in a fresh world."""
    from aa_core.assets.loading import load_asset
    from aa_core.assets.pairwise_kinds import peg_hole
    from aa_core.skills import REGISTRY
    from aa_core.skills.pairwise.inprocess import simulate_pairs
    from aa_ros import qos
    from aa_ros.bag import read_messages, topic_name
    from aa_ros.conversions import candidates_from_msg

    truth = peg_hole("round", 0.003, graph["furniture"], seed=1)
    r = _call(ros, truth.peg_urdf, skills=("insertion",), partner=truth.hole_urdf, budget=200)
    assert r.success, r.message
    by_skill = {}
    for b in r.banks:
        by_skill.setdefault(b.skill, []).append(b)
    assert set(by_skill) == {"grasp", "insertion"}
    hole_frame = by_skill["insertion"][0].header.frame_id
    assert hole_frame != by_skill["grasp"][0].header.frame_id
    assert all(b.header.frame_id == hole_frame and ">" in b.anchor_id for b in by_skill["insertion"])
    grasp_ids = {c.candidate_id for b in by_skill["grasp"] for c in b.candidates}
    retained = [c for b in by_skill["insertion"] for c in candidates_from_msg(b.candidates)]
    assert retained and all(c.validation.passed for c in retained)
    assert all(c.diversity.contact_mode[len("grasp:"):] in grasp_ids for c in retained)
    got = {}
    for topic, _, _, msg in read_messages(pathlib.Path(r.bag_path)):
        got.setdefault(topic, []).append(msg)
    assert [a.asset_uri for a in got[topic_name(qos.ANNOTATION_TOPIC)]] == [str(truth.peg_urdf),
                                                                            str(truth.hole_urdf)]
    from_bag = [c for m in got[topic_name(qos.BANK_TOPIC)] if m.skill == "insertion"
                for c in candidates_from_msg(m.candidates)]
    assert sorted(c.candidate_id for c in from_bag) == sorted(c.candidate_id for c in retained)
    sample = random.Random(0).sample(from_bag, min(20, len(from_bag)))
    again = simulate_pairs(REGISTRY["insertion"], skill_view("insertion"), load_asset(str(truth.peg_urdf)),
                           load_asset(str(truth.hole_urdf)), sample, "resim", LOG)
    assert np.mean([c.validation.passed for c in again]) >= 0.95, [c.validation.failure_reason for c in again]

    # `aa rollout` on the bag: the rollout node finds the peg's annotation among the bag's two, loads the hole
    # its banks name, and the arm inserts the peg
    proc = subprocess.run([str(AA), "rollout", r.bag_path, "--domain", str(graph["domain"]), "--skill",
                           "insertion", "--episodes", "2", "--seed", "0", "--json"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:] + proc.stdout[-3000:]
    report = json.loads(proc.stdout)
    assert report["success"], report["message"]
    assert report["episodes"] == 2 and report["metrics"]["successes"] >= 1
    rollouts = [m for topic, _, _, m in read_messages(pathlib.Path(report["bag_path"]))
                if topic == topic_name(qos.ROLLOUT_TOPIC)]
    assert len(rollouts) == 2
    for m in rollouts:
        assert m.skill == "insertion" and m.asset_name == "peg_round_s1"
        names = {x.name for x in m.randomization}
        assert {"passive_x", "passive_y", "passive_yaw", "object_x", "object_y"} <= names
    # the pairwise executor has no baseline: asked for one, the collection runs the bank and says so
    proc = subprocess.run([str(AA), "rollout", r.bag_path, "--domain", str(graph["domain"]), "--skill",
                           "insertion", "--episodes", "1", "--seed", "7", "--baseline", "--json"],
                          capture_output=True, text=True, timeout=300)
    report = json.loads(proc.stdout)
    assert report["episodes"] == 1 and "no baseline" in report["message"], report["message"]
    assert not report["baseline_metrics"] or not report["baseline_metrics"].get("episodes")
