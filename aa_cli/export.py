"""``aa export BAG --format FORMAT --out DIR``: a bag's banks, annotations or rollouts as dataset files.

Formats (the layouts are in the docstrings of the modules named):

- ``acronym``: per (asset, skill, embodiment) ``DIR/grasps/<stem>.h5`` in ACRONYM's layout and
  ``<stem>.json`` in GraspGen's, retained and (where the bag recorded them) rejected candidates,
  and the asset under ``DIR/meshes/<asset>/`` (:mod:`aa_core.export.grasp_files`);
- ``annotation``: ``DIR/<asset>/annotation.json`` beside a copy of the asset
  (:mod:`aa_core.export.annotation_json`, :mod:`aa_core.export.asset_files`);
- ``hdf5``: the rollouts of a rollout bag as ``DIR/<bag>.hdf5`` episodes with rendered frames
  (:mod:`aa_core.export.episodes`);
- ``moveit``: the banks as ``moveit_msgs/Grasp`` messages on ``/aa/moveit_grasps`` in the bag
  ``DIR/<bag>-moveit_grasps/`` (:mod:`aa_ros.moveit`).

The asset a bag names is read again from its file (the bag holds its geometry only as
annotations); a file that has changed since (another content hash) is refused, since the poses
would not fit it.
"""
from __future__ import annotations

import json
import pathlib
import sys
import time
from dataclasses import dataclass, field
from typing import Dict, List

from aa_core.errors import AnnotateError

FORMATS = ("acronym", "annotation", "hdf5", "moveit")
MOVEIT_TOPIC = "/aa/moveit_grasps"
# s between progress lines while frames are drawn
PROGRESS_EVERY = 0.5


class ExportError(Exception):
    """The bag cannot give what the format needs; the message says what is missing."""


def _kinds() -> Dict[str, str]:
    """What an export reads, by kind: the topic as a bag records it (:func:`aa_ros.bag.topic_name`)."""
    from aa_ros import qos
    from aa_ros.bag import topic_name

    return {kind: topic_name(topic) for kind, topic in (
        ("banks", qos.BANK_TOPIC), ("rejected", qos.REJECTED_TOPIC),
        ("annotations", qos.ANNOTATION_TOPIC), ("rollouts", qos.ROLLOUT_TOPIC))}


def topic_of(kind: str) -> str:
    """The topic of ``kind`` as a bag records it."""
    return _kinds()[kind]


@dataclass
class BagContents:
    """The messages of a bag an export reads, by kind, in log-time order."""

    path: pathlib.Path
    banks: List = field(default_factory=list)
    rejected: List = field(default_factory=list)
    annotations: List = field(default_factory=list)
    rollouts: List = field(default_factory=list)
    topics: frozenset = frozenset()          # every topic the bag records

    @property
    def name(self) -> str:
        return self.path.stem if self.path.is_file() else self.path.resolve().name


def _recorded_topics(path: pathlib.Path) -> frozenset:
    """Topics listed in a bag's metadata (they may hold no message)."""
    import yaml

    meta = path / "metadata.yaml"
    if not meta.is_file():
        return frozenset()
    info = yaml.safe_load(meta.read_text(encoding="utf-8")).get("rosbag2_bagfile_information", {})
    return frozenset(t["topic_metadata"]["name"] for t in info.get("topics_with_message_count") or [])


def read_bag(bag: str) -> BagContents:
    """The banks, rejected candidates, annotations and rollouts of ``bag``.

    Raises
    ------
    ExportError
        No such bag, not a bag, or a bag that cannot be read.
    """
    from aa_ros.bag import read_messages

    path = pathlib.Path(bag).expanduser()
    if not path.exists():
        raise ExportError(f"no such bag: {bag}")
    if path.is_dir() and not ((path / "metadata.yaml").is_file() or any(path.glob("*.mcap"))):
        raise ExportError(f"{bag} is not a bag: no metadata.yaml and no .mcap file in it")
    if path.is_file() and path.suffix != ".mcap":
        raise ExportError(f"{bag} is not a bag: give a rosbag2 folder or an .mcap file")
    kind_of = {name: kind for kind, name in _kinds().items()}
    out = BagContents(path=path)
    seen = set()
    try:
        out.topics = _recorded_topics(path) if path.is_dir() else frozenset()
        for topic, _, _, msg in read_messages(path, topics=kind_of):
            seen.add(topic)
            getattr(out, kind_of[topic]).append(msg)
    except Exception as exc:  # mcap, yaml and deserialisation errors all mean: not a usable bag
        raise ExportError(f"cannot read bag {bag}: {type(exc).__name__}: {exc}") from exc
    out.topics = out.topics | frozenset(seen)
    return out


def _need(contents: BagContents, kind: str, fmt: str, what: str) -> list:
    msgs = getattr(contents, kind)
    if not msgs:
        raise ExportError(f"{contents.path} has no {kind} on {topic_of(kind)}; the {fmt} format needs {what}")
    return msgs


def _rejected_recorded(contents: BagContents) -> bool:
    return _kinds()["rejected"] in contents.topics


def _asset_folder(asset) -> str:
    from aa_core.export.asset_files import safe_name

    return f"{safe_name(asset.name)}-{asset.asset_id[:8]}"


class _Assets:
    """Assets named by a bag, loaded from their files once each and checked against the bag's id."""

    def __init__(self):
        self._loaded: Dict[str, tuple] = {}

    def get(self, uri: str, asset_id: str):
        """(asset, mass_known) of ``uri``.

        Raises
        ------
        ExportError
            The file has changed since the bag was recorded.
        AssetError
            It is gone or cannot be loaded.
        """
        from aa_core.assets.loading import load_asset

        if uri not in self._loaded:
            asset = load_asset(uri)
            if asset_id and asset.asset_id != asset_id:
                raise ExportError(f"asset {uri} has changed since the bag was recorded (its content id is now "
                                  f"{asset.asset_id}, the bag's is {asset_id}): the poses would not fit it")
            # the loader says so when it had to assume a density; otherwise the file states the mass
            self._loaded[uri] = (asset, not any(w.startswith("no mass given") for w in asset.warnings))
        return self._loaded[uri]


def _gripper(gs, config_dir) -> dict:
    """What a grasp file says of the end effector: from the bank, and from the embodiment file when it is here."""
    from aa_core.embodiment import load_embodiment
    from aa_core.errors import ConfigError

    t = gs.tcp_offset
    out = {"ee_link": gs.ee_link, "tcp_offset": list(t.position) + list(t.quat)}
    try:
        name, block = load_embodiment(gs.embodiment, config_dir).end_effector(gs.skill)
    except ConfigError as exc:
        out["embodiment_file"] = f"not read: {exc}"
        return out
    out["end_effector"] = name
    for key in ("kind", "urdf", "approach_axis", "closing_axis", "max_width", "finger_joints", "palm_link",
                "palm_normal", "joints"):
        if key in block:
            out[key] = block[key]
    return out


def export_acronym(contents: BagContents, out: pathlib.Path, config_dir) -> dict:
    from aa_core.export.asset_files import export_asset
    from aa_core.export.grasp_files import grasp_sets, write_acronym, write_graspgen_json
    from aa_ros.conversions import bank_from_msg
    from aa_rollout_node.collection import latest_banks

    if not contents.banks and not contents.rejected:
        _need(contents, "banks", "acronym", "candidate banks")
    banks = [bank_from_msg(m) for m in latest_banks(contents.banks)]
    rejected = [bank_from_msg(m) for m in latest_banks(contents.rejected)]
    recorded = _rejected_recorded(contents)
    assets, copies = _Assets(), {}
    files, grasp_files = [], []
    for gs in grasp_sets(banks, rejected, recorded):
        asset, mass_known = assets.get(gs.asset_uri, gs.asset_id)
        if gs.asset_uri not in copies:
            copies[gs.asset_uri] = export_asset(asset, out, f"meshes/{_asset_folder(asset)}")
            files += copies[gs.asset_uri].files
        copied = copies[gs.asset_uri]
        h5 = write_acronym(out / "grasps" / f"{gs.stem}.h5", gs, asset, copied, mass_known, _gripper(gs, config_dir))
        js = write_graspgen_json(out / "grasps" / f"{gs.stem}.json", gs, asset, copied)
        written = [h5] + ([js] if js is not None else [])
        files += [str(p.relative_to(out)) for p in written]
        passed = sum(c.validation.passed for c in gs.candidates)
        grasp_files.append({"file": str(h5.relative_to(out)), "graspgen_json": str(js.relative_to(out)) if js else None,
                            "asset": asset.name, "skill": gs.skill, "embodiment": gs.embodiment,
                            "grasps": len(gs.candidates), "retained": sum(gs.retained),
                            "physics_validated": passed, "not_validated": len(gs.candidates) - passed,
                            "rejected_recorded": recorded, "object_file": copied.mesh_file})
    return {"files": files, "grasp_files": grasp_files, "rejected_recorded": recorded}


def export_annotation(contents: BagContents, out: pathlib.Path, config_dir) -> dict:
    from aa_core.export.annotation_json import annotation_document
    from aa_core.export.asset_files import export_asset
    from aa_ros import conversions as C
    from aa_rollout_node.collection import latest_banks

    from .summary import figures_json, pair_figures

    annotations = _need(contents, "annotations", "annotation", "the asset's annotation (an annotation bag)")
    latest = {}
    for a in annotations:  # a re-annotated asset: the last annotation wins
        latest[a.asset_id] = a
    banks = latest_banks(contents.banks)
    recorded = _rejected_recorded(contents)
    assets = _Assets()
    files, documents = [], []
    for a in latest.values():
        asset, mass_known = assets.get(a.asset_uri, a.asset_id)
        folder = out / _asset_folder(asset)
        copied = export_asset(asset, folder, "")
        mine = [b for b in banks if b.asset_id == a.asset_id]
        skills = list(dict.fromkeys(b.skill for b in mine))
        rejected = None
        if recorded:
            rejected = {s: 0 for s in skills}
            for b in contents.rejected:
                if b.asset_id == a.asset_id:
                    rejected[b.skill] = rejected.get(b.skill, 0) + len(b.candidates)
        grounding = {"coverage": a.coverage, "coverage_eps": a.coverage_eps, "voxel_iou": a.voxel_iou,
                     "views": int(a.views), "extra_views": int(a.extra_views),
                     "cloud_points": int(a.cloud.width) * int(a.cloud.height)}
        doc = annotation_document(
            asset, copied, mass_known, C.language_from_msg(a.language), [C.part_from_msg(p) for p in a.parts],
            [C.keypoint_from_msg(k) for k in a.keypoints], [C.region_from_msg(r) for r in a.regions],
            [C.symmetry_from_msg(s) for s in a.symmetries], [C.anchor_from_msg(x) for x in a.anchors], grounding,
            [C.bank_from_msg(b) for b in mine], figures_json(pair_figures(asset.name, skills, True, mine)), rejected)
        path = folder / "annotation.json"
        path.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
        files += [str(path.relative_to(out))] + [str((folder / f).relative_to(out)) for f in copied.files]
        documents.append({"file": str(path.relative_to(out)), "asset": asset.name, "asset_id": asset.asset_id,
                          "banks": len(mine), "parts": len(a.parts), "keypoints": len(a.keypoints),
                          "affordance_regions": len(a.regions)})
    return {"files": files, "annotations": documents, "rejected_recorded": recorded}


def _renderer_for(rollout, assets: _Assets, config_dir, camera):
    """A KinematicRenderer of the rollout's embodiment (its arm and table) and asset."""
    from aa_core.arm.composition import robot_urdf
    from aa_core.embodiment import load_embodiment, resolve_data_uri
    from aa_core.errors import ConfigError
    from aa_core.export.episodes import KinematicRenderer

    emb = load_embodiment(rollout.embodiment, config_dir)
    if emb.arm is None:
        raise ConfigError(f"embodiment {emb.name!r} ({emb.source}) has no arm: block to draw its rollouts with")
    try:
        asset, _ = assets.get(rollout.asset_uri, rollout.asset_id)
    except AnnotateError as exc:
        raise ExportError(f"{exc}; the frames draw the asset: --no-rgb exports the episodes without them") from exc
    return KinematicRenderer(resolve_data_uri(robot_urdf(emb.arm)), emb.arm.base_position, emb.arm.base_quat,
                             rollout.joint_names, emb.scene.table_size, emb.scene.table_center, asset.surface,
                             camera)


def export_hdf5(contents: BagContents, out: pathlib.Path, config_dir, fps: float = 10.0, size: int = 128,
                render: bool = True) -> dict:
    from aa_core.export.episodes import Camera, EpisodeFile, render_episode
    from aa_ros.conversions import rollout_from_msg

    from .session import log_line, progress

    msgs = _need(contents, "rollouts", "hdf5", "rollouts (a bag written by `aa rollout`)")
    if render and not fps > 0:
        raise ExportError(f"--fps must be > 0, got {fps}")
    if render and not 16 <= size <= 1024:
        raise ExportError(f"--size must be in [16, 1024] pixels, got {size}")
    camera = Camera(width=size, height=size)
    rollouts = [(rollout_from_msg(m), m.collection_id) for m in msgs]
    path = out / f"{contents.name}.hdf5"
    renderers, assets = {}, _Assets()
    last = [0.0]
    episodes = []

    def shown(k):
        def show(done, total):
            now = time.monotonic()
            if now - last[0] >= PROGRESS_EVERY or done == total:
                last[0] = now
                progress(f"export: episode {k + 1}/{len(rollouts)}, frame {done}/{total}")
        return show

    actions_recorded = False
    try:
        with EpisodeFile(path, str(contents.path.resolve()), camera if render else None, fps) as f:
            for k, (r, collection) in enumerate(rollouts):
                frames = None
                if render:
                    key = (r.embodiment, r.skill, r.asset_uri, r.joint_names)
                    if key not in renderers:
                        renderers[key] = _renderer_for(r, assets, config_dir, camera)
                        f.set_camera_matrices(renderers[key].view, renderers[key].projection)
                    frames = render_episode(renderers[key], r, fps, shown(k))
                f.add(r, collection, frames)
                episodes.append({"group": f"data/episode_{k}", "policy": r.policy, "episode": int(r.episode),
                                 "success": bool(r.success), "samples": len(r.times),
                                 "frames": int(len(frames["rgb"])) if frames else 0})
            actions_recorded = f.actions_recorded
    finally:
        for renderer in renderers.values():
            renderer.close()
    if render and sys.stderr.isatty():
        log_line("")
    return {"files": [str(path.relative_to(out))], "episodes": episodes, "rgb_fps": fps if render else None,
            "rgb_size": [size, size] if render else None, "actions_recorded": actions_recorded}


def export_moveit(contents: BagContents, out: pathlib.Path, config_dir) -> dict:
    from aa_core.embodiment import load_embodiment
    from aa_ros import qos
    from aa_ros.bag import BagWriter
    from aa_rollout_node.collection import latest_banks

    banks = latest_banks(_need(contents, "banks", "moveit", "candidate banks"))
    try:
        from aa_ros.moveit import bank_grasps
    except ImportError as exc:
        raise ExportError(f"the moveit format needs aa_ros.moveit and moveit_msgs: {exc}") from exc
    bag_dir = out / f"{contents.name}-moveit_grasps"
    if bag_dir.exists() and any(bag_dir.iterdir()):
        raise ExportError(f"{bag_dir} exists and is not empty; remove it or choose another --out")
    embodiments, grasps = {}, []
    for b in banks:
        if b.embodiment not in embodiments:
            embodiments[b.embodiment] = load_embodiment(b.embodiment, config_dir)
        try:
            grasps += bank_grasps(b, embodiments[b.embodiment])
        except ValueError as exc:  # a bank with no moveit_msgs/Grasp form, or another embodiment's
            raise ExportError(str(exc)) from exc
    # every grasp is made before the bag is: a refused bank leaves no half-written bag
    with BagWriter(bag_dir, qos_of=qos.topic_qos) as bag:
        for g in grasps:
            bag.write(MOVEIT_TOPIC, g, offered_qos_profiles=qos.BANK_QOS)
    return {"files": [str(bag_dir.relative_to(out))], "topic": MOVEIT_TOPIC, "grasps": len(grasps),
            "banks": len(banks)}


EXPORTERS = {"acronym": export_acronym, "annotation": export_annotation, "hdf5": export_hdf5,
             "moveit": export_moveit}


def run_export(bag: str, fmt: str, out, config_dir=None, **options) -> dict:
    """Export ``bag`` in ``fmt`` under ``out`` (created); the report ``aa export --json`` prints.

    Raises
    ------
    ExportError, AnnotateError
        With a message naming what is missing or wrong.
    """
    from aa_core.embodiment import CONFIG_DIR

    if fmt not in EXPORTERS:
        raise ExportError(f"unknown format {fmt!r}; formats: {', '.join(FORMATS)}")
    contents = read_bag(bag)
    out = pathlib.Path(out).expanduser().resolve()
    out.mkdir(parents=True, exist_ok=True)
    report = EXPORTERS[fmt](contents, out, config_dir or CONFIG_DIR, **options)
    return {"format": fmt, "bag": str(contents.path.resolve()), "out": str(out), **report}


def cmd_export(args) -> int:
    from aa_core.export.episodes import stdout_to_stderr

    options = {"fps": args.fps, "size": args.size, "render": not args.no_rgb} if args.format == "hdf5" else {}
    try:
        # PyBullet's loaders print on stdout, and this command's stdout may be JSON
        with stdout_to_stderr():
            report = run_export(args.bag, args.format, args.out, **options)
    except (ExportError, AnnotateError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        json.dump(report, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        print(f"{args.format}: {len(report['files'])} files under {report['out']}")
        for item in report.get("grasp_files", []):
            print(f"  {item['file']}: {item['grasps']} grasps ({item['physics_validated']} physics-validated, "
                  f"{item['not_validated']} not), object {item['object_file']}")
        for item in report.get("annotations", []):
            print(f"  {item['file']}: {item['asset']}, {item['parts']} parts, {item['banks']} banks")
        for item in report.get("episodes", []):
            print(f"  {item['group']}: {item['policy']} episode {item['episode']}, "
                  f"{'success' if item['success'] else 'failure'}, {item['samples']} samples, {item['frames']} frames")
        if "grasps" in report:
            print(f"  {report['files'][0]}: {report['grasps']} moveit_msgs/Grasp on {report['topic']}")
        if report.get("rejected_recorded") is False and args.format == "acronym":
            print(f"  (the bag recorded no rejected candidates on {topic_of('rejected')}: retained ones only)")
    return 0
