"""Messages <-> core types. The only module that knows both aa_interfaces and aa_core."""
from __future__ import annotations

import array
from typing import Iterable, Optional, Sequence

import numpy as np
from geometry_msgs.msg import Point, Pose as PoseMsg, Vector3
from shape_msgs.msg import Mesh, MeshTriangle

from aa_interfaces import msg as M
from aa_core import schema as S


# ---------------------------------------------------------------- primitives

def point_msg(p) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def vector_msg(v) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def xyz(m) -> tuple:
    return (m.x, m.y, m.z)


def pose_msg(p: S.Pose) -> PoseMsg:
    m = PoseMsg()
    m.position = point_msg(p.position)
    m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w = (float(c) for c in p.quat)
    return m


def pose_from_msg(m: PoseMsg) -> S.Pose:
    o = m.orientation
    return S.Pose(xyz(m.position), (o.x, o.y, o.z, o.w))


def metrics_msg(pairs) -> list:
    return [M.Metric(name=str(k), value=float(v)) for k, v in pairs]


def metrics_from_msg(ms) -> tuple:
    return tuple((m.name, m.value) for m in ms)


def mesh_msg(mesh: S.MeshData) -> Mesh:
    out = Mesh()
    out.vertices = [point_msg(v) for v in mesh.vertices]
    out.triangles = [MeshTriangle(vertex_indices=[int(i) for i in f]) for f in mesh.faces]
    return out


def mesh_from_msg(m: Mesh) -> S.MeshData:
    v = np.array([xyz(p) for p in m.vertices], dtype=np.float64).reshape(-1, 3)
    f = np.array([list(t.vertex_indices) for t in m.triangles], dtype=np.int64).reshape(-1, 3)
    return S.MeshData(v, f)


# ---------------------------------------------------------------- asset / anchors

def asset_msg(a: S.Asset) -> M.Asset:
    lo, hi = a.bounds
    return M.Asset(asset_id=a.asset_id, uri=a.uri, name=a.name, source_format=a.source_format,
                   frame_id=a.frame_id, scale=a.scale, mass=a.mass,
                   center_of_mass=point_msg(a.center_of_mass), bbox_min=point_msg(lo),
                   bbox_max=point_msg(hi), surface=mesh_msg(a.surface),
                   collision_parts=[mesh_msg(p) for p in a.collision_parts],
                   warnings=list(a.warnings), joints=[joint_msg(j) for j in a.joints],
                   collision_part_links=list(a.part_links), collision_part_names=list(a.part_names),
                   skipped_joints=list(a.skipped_joints), link_children=[c for c, _ in a.link_parents],
                   link_parents=[q for _, q in a.link_parents])


def asset_from_msg(m: M.Asset) -> S.Asset:
    return S.Asset(asset_id=m.asset_id, uri=m.uri, name=m.name, source_format=m.source_format,
                   frame_id=m.frame_id, scale=m.scale, mass=m.mass,
                   center_of_mass=xyz(m.center_of_mass), surface=mesh_from_msg(m.surface),
                   collision_parts=tuple(mesh_from_msg(p) for p in m.collision_parts),
                   warnings=tuple(m.warnings), joints=tuple(joint_from_msg(j) for j in m.joints),
                   part_links=tuple(m.collision_part_links), part_names=tuple(m.collision_part_names),
                   skipped_joints=tuple(m.skipped_joints),
                   link_parents=tuple(zip(m.link_children, m.link_parents)))


def partner_from_msg(m: M.Asset) -> Optional[S.Asset]:
    """A request's passive partner (pairwise skills), or None when it names none (empty ``asset_id``)."""
    return asset_from_msg(m) if m.asset_id else None


def joint_msg(j: S.JointModel) -> M.ArticulatedJoint:
    return M.ArticulatedJoint(name=j.name, type=j.type, axis=vector_msg(j.axis), pivot=point_msg(j.pivot),
                              lower=j.lower, upper=j.upper, parent=j.parent, child=j.child, q0=j.q0,
                              open_direction=j.open_direction, moving=list(j.moving))


def joint_from_msg(m: M.ArticulatedJoint) -> S.JointModel:
    return S.JointModel(name=m.name, type=m.type, axis=xyz(m.axis), pivot=xyz(m.pivot), lower=m.lower,
                        upper=m.upper, parent=m.parent, child=m.child, q0=m.q0, open_direction=m.open_direction,
                        moving=tuple(m.moving))


def anchor_msg(a: S.Anchor) -> M.Anchor:
    return M.Anchor(anchor_id=a.anchor_id, kind=a.kind, label=a.label, affordance=a.affordance,
                    skills=list(a.skills), description=a.description, center=point_msg(a.center),
                    axis=vector_msg(a.axis), face_indices=array.array("I", a.face_indices),
                    area=float(a.area), score=float(a.score))


def anchor_from_msg(m: M.Anchor) -> S.Anchor:
    return S.Anchor(anchor_id=m.anchor_id, kind=m.kind, label=m.label, affordance=m.affordance,
                    skills=tuple(m.skills), center=xyz(m.center), axis=xyz(m.axis),
                    face_indices=tuple(m.face_indices), area=m.area, score=m.score,
                    description=m.description)


# ---------------------------------------------------------------- candidates

def candidate_msg(c: S.Candidate) -> M.ActionCandidate:
    t, p, v, d = c.target, c.params, c.validation, c.diversity
    m = M.ActionCandidate()
    m.candidate_id, m.skill, m.sub_skill = c.candidate_id, c.skill, c.sub_skill
    m.object_id, m.anchor_id, m.affordance = c.object_id, c.anchor_id, c.affordance
    m.target = M.CandidateTarget(kind=t.kind, points=[point_msg(x) for x in t.points],
                                 normals=[vector_msg(x) for x in t.normals], frame=pose_msg(t.frame))
    m.params = M.CandidateParams(
        end_effectors=list(p.end_effectors), ee_poses=[pose_msg(x) for x in p.ee_poses],
        widths=[float(x) for x in p.widths], joint_names=list(p.joint_names),
        joint_positions=[float(x) for x in p.joint_positions],
        contacts=[point_msg(x) for x in p.contacts], directions=[vector_msg(x) for x in p.directions],
        joint_range=[float(x) for x in p.joint_range], values=metrics_msg(p.values),
        contact_links=list(p.contact_links), contact_spheres=list(p.contact_spheres))
    m.trajectory = M.Trajectory(family=c.trajectory_family, waypoints=[
        M.Waypoint(label=w.label, time_from_start=float(w.time_from_start),
                   ee_poses=[pose_msg(x) for x in w.ee_poses],
                   gripper_commands=[float(x) for x in w.gripper_commands],
                   joint_positions=[float(x) for x in w.joint_positions])
        for w in c.trajectory])
    m.validation = M.Validation(
        simulated=v.simulated, passed=v.passed, failure_reason=v.failure_reason,
        validator=v.validator, embodiment=v.embodiment, protocol=v.protocol,
        metrics=metrics_msg(v.metrics), perturbations_tried=int(v.perturbations_tried),
        perturbations_passed=int(v.perturbations_passed))
    m.diversity = M.Diversity(approach_direction=vector_msg(d.approach_direction),
                              contact_mode=d.contact_mode, trajectory_family=d.trajectory_family,
                              source=d.source, parent_id=d.parent_id, cluster_id=int(d.cluster_id))
    m.score = float(c.score)
    m.stage = int(c.stage)
    return m


def candidate_from_msg(m: M.ActionCandidate) -> S.Candidate:
    t, p, v, d = m.target, m.params, m.validation, m.diversity
    return S.Candidate(
        candidate_id=m.candidate_id, skill=m.skill, sub_skill=m.sub_skill, object_id=m.object_id,
        anchor_id=m.anchor_id, affordance=m.affordance,
        target=S.Target(kind=t.kind, points=tuple(xyz(x) for x in t.points),
                        normals=tuple(xyz(x) for x in t.normals), frame=pose_from_msg(t.frame)),
        params=S.Params(end_effectors=tuple(p.end_effectors),
                        ee_poses=tuple(pose_from_msg(x) for x in p.ee_poses),
                        widths=tuple(p.widths), joint_names=tuple(p.joint_names),
                        joint_positions=tuple(p.joint_positions),
                        contacts=tuple(xyz(x) for x in p.contacts),
                        directions=tuple(xyz(x) for x in p.directions),
                        joint_range=tuple(p.joint_range), values=metrics_from_msg(p.values),
                        contact_links=tuple(p.contact_links), contact_spheres=tuple(p.contact_spheres)),
        trajectory_family=m.trajectory.family,
        trajectory=tuple(S.Waypoint(w.label, w.time_from_start,
                                    tuple(pose_from_msg(x) for x in w.ee_poses),
                                    tuple(w.gripper_commands), tuple(w.joint_positions))
                         for w in m.trajectory.waypoints),
        validation=S.Validation(simulated=v.simulated, passed=v.passed,
                                failure_reason=v.failure_reason, validator=v.validator,
                                embodiment=v.embodiment, protocol=v.protocol,
                                metrics=metrics_from_msg(v.metrics),
                                perturbations_tried=v.perturbations_tried,
                                perturbations_passed=v.perturbations_passed),
        diversity=S.Diversity(approach_direction=xyz(d.approach_direction),
                              contact_mode=d.contact_mode, trajectory_family=d.trajectory_family,
                              source=d.source, parent_id=d.parent_id, cluster_id=d.cluster_id),
        score=m.score, stage=m.stage)


def candidates_msg(cs: Iterable[S.Candidate]) -> list:
    return [candidate_msg(c) for c in cs]


def candidates_from_msg(ms: Sequence[M.ActionCandidate]) -> list:
    return [candidate_from_msg(m) for m in ms]


# ---------------------------------------------------------------- banks

def funnel_msg(f: S.Funnel) -> M.FunnelCounts:
    return M.FunnelCounts(generated=f.generated, geometry_feasible=f.geometry_feasible,
                          ik_feasible=f.ik_feasible, physics_validated=f.physics_validated,
                          retained=f.retained)


def funnel_from_msg(m: M.FunnelCounts) -> S.Funnel:
    return S.Funnel(m.generated, m.geometry_feasible, m.ik_feasible, m.physics_validated, m.retained)


def bank_msg(b: S.Bank, stamp=None) -> M.CandidateBank:
    m = M.CandidateBank()
    if stamp is not None:
        m.header.stamp = stamp
    m.header.frame_id = b.frame_id
    m.bank_id, m.asset_id, m.asset_uri, m.anchor_id = b.bank_id, b.asset_id, b.asset_uri, b.anchor_id
    m.skill, m.embodiment, m.ee_link = b.skill, b.embodiment, b.ee_link
    m.tcp_offset = pose_msg(b.tcp_offset)
    m.seed = int(b.seed)
    m.funnel = funnel_msg(b.funnel)
    m.metrics = metrics_msg(b.metrics)
    m.timing = [M.StageTiming(stage=k, seconds=float(v)) for k, v in b.timing]
    m.wall_time = float(b.wall_time)
    m.candidates = candidates_msg(b.candidates)
    m.notes = list(b.notes)
    return m


def bank_from_msg(m: M.CandidateBank) -> S.Bank:
    return S.Bank(bank_id=m.bank_id, asset_id=m.asset_id, asset_uri=m.asset_uri,
                  anchor_id=m.anchor_id, skill=m.skill, embodiment=m.embodiment,
                  ee_link=m.ee_link, frame_id=m.header.frame_id,
                  tcp_offset=pose_from_msg(m.tcp_offset), seed=m.seed,
                  funnel=funnel_from_msg(m.funnel),
                  timing=tuple((t.stage, t.seconds) for t in m.timing), wall_time=m.wall_time,
                  candidates=tuple(candidates_from_msg(m.candidates)), notes=tuple(m.notes),
                  metrics=metrics_from_msg(m.metrics))


# ---------------------------------------------------------------- language and visual annotations

# x y z, normal_x/y/z as float32, part as int32: 28 bytes per point
_CLOUD_FIELDS = (("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("normal_x", 12, 7), ("normal_y", 16, 7),
                 ("normal_z", 20, 7), ("part", 24, 5))
_CLOUD_DTYPE = np.dtype({"names": [f[0] for f in _CLOUD_FIELDS],
                         "formats": ["<f4"] * 6 + ["<i4"], "offsets": [f[1] for f in _CLOUD_FIELDS],
                         "itemsize": 28})


def cloud_msg(points, normals, parts, frame_id: str, stamp=None):
    """sensor_msgs/PointCloud2 of an (n, 3) cloud with normals and an int32 ``part`` label per point."""
    from sensor_msgs.msg import PointCloud2, PointField

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    data = np.zeros(len(pts), dtype=_CLOUD_DTYPE)
    for k, name in enumerate(("x", "y", "z")):
        data[name] = pts[:, k]
    nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    for k, name in enumerate(("normal_x", "normal_y", "normal_z")):
        data[name] = nrm[:, k]
    data["part"] = np.asarray(parts, dtype=np.int64).reshape(-1)
    m = PointCloud2(height=1, width=len(pts), is_bigendian=False, point_step=28,
                    row_step=28 * len(pts), is_dense=True)
    m.header.frame_id = frame_id
    if stamp is not None:
        m.header.stamp = stamp
    m.fields = [PointField(name=n, offset=o, datatype=t, count=1) for n, o, t in _CLOUD_FIELDS]
    m.data = data.tobytes()
    return m


def cloud_from_msg(m):
    """(points (n, 3), normals (n, 3), parts (n,)) of a cloud written by :func:`cloud_msg`."""
    names = [f.name for f in m.fields]
    if names != [f[0] for f in _CLOUD_FIELDS] or m.point_step != 28:
        raise ValueError(f"not an annotation cloud: fields {names}, point step {m.point_step}")
    data = np.frombuffer(bytes(m.data), dtype=_CLOUD_DTYPE, count=m.width * m.height)
    points = np.column_stack([data["x"], data["y"], data["z"]]).astype(np.float64)
    normals = np.column_stack([data["normal_x"], data["normal_y"], data["normal_z"]]).astype(np.float64)
    return points, normals, data["part"].astype(np.int64)


def part_msg(p: S.Part) -> M.Part:
    return M.Part(part_id=int(p.part_id), label=p.label, center=point_msg(p.center), axis=vector_msg(p.axis),
                  extent=vector_msg(p.extent), point_count=int(p.point_count),
                  face_indices=array.array("I", p.face_indices), area=float(p.area))


def part_from_msg(m: M.Part) -> S.Part:
    return S.Part(part_id=m.part_id, label=m.label, center=xyz(m.center), axis=xyz(m.axis),
                  extent=xyz(m.extent), point_count=m.point_count, face_indices=tuple(m.face_indices),
                  area=m.area)


def keypoint_msg(k: S.Keypoint) -> M.Keypoint:
    return M.Keypoint(keypoint_id=k.keypoint_id, name=k.name, position=point_msg(k.position),
                      normal=vector_msg(k.normal), part_id=int(k.part_id))


def keypoint_from_msg(m: M.Keypoint) -> S.Keypoint:
    return S.Keypoint(keypoint_id=m.keypoint_id, name=m.name, position=xyz(m.position),
                      normal=xyz(m.normal), part_id=m.part_id)


def region_msg(r: S.AffordanceRegion) -> M.AffordanceRegion:
    return M.AffordanceRegion(region_id=r.region_id, affordance=r.affordance, part_id=int(r.part_id),
                              skills=list(r.skills), center=point_msg(r.center), normal=vector_msg(r.normal),
                              face_indices=array.array("I", r.face_indices), area=float(r.area),
                              score=float(r.score))


def region_from_msg(m: M.AffordanceRegion) -> S.AffordanceRegion:
    return S.AffordanceRegion(region_id=m.region_id, affordance=m.affordance, part_id=m.part_id,
                              skills=tuple(m.skills), center=xyz(m.center), normal=xyz(m.normal),
                              face_indices=tuple(m.face_indices), area=m.area, score=m.score)


def symmetry_msg(s: S.Symmetry) -> M.Symmetry:
    return M.Symmetry(kind=s.kind, point=point_msg(s.point), axis=vector_msg(s.axis), order=int(s.order),
                      residual=float(s.residual), part_id=int(s.part_id))


def symmetry_from_msg(m: M.Symmetry) -> S.Symmetry:
    return S.Symmetry(kind=m.kind, point=xyz(m.point), axis=xyz(m.axis), order=m.order,
                      residual=m.residual, part_id=m.part_id)


def language_msg(a: S.LanguageAnnotation) -> M.LanguageAnnotation:
    return M.LanguageAnnotation(
        phrase=a.phrase, sentence=a.sentence, paragraph=a.paragraph, major_parts=list(a.major_parts),
        described_part_ids=array.array("i", [int(i) for i, _ in a.part_descriptions]),
        part_descriptions=[d for _, d in a.part_descriptions],
        attribute_names=[n for n, _ in a.attributes], attribute_values=[v for _, v in a.attributes],
        uncertain_attributes=list(a.uncertain_attributes), backend=a.backend, rejected=int(a.rejected),
        rejection_reasons=list(a.rejection_reasons))


def language_from_msg(m: M.LanguageAnnotation) -> S.LanguageAnnotation:
    return S.LanguageAnnotation(
        phrase=m.phrase, sentence=m.sentence, paragraph=m.paragraph, major_parts=tuple(m.major_parts),
        part_descriptions=tuple(zip(m.described_part_ids, m.part_descriptions)),
        attributes=tuple(zip(m.attribute_names, m.attribute_values)),
        uncertain_attributes=tuple(m.uncertain_attributes), backend=m.backend, rejected=m.rejected,
        rejection_reasons=tuple(m.rejection_reasons))


def scene_language_msg(a: S.SceneLanguage) -> M.SceneLanguage:
    return M.SceneLanguage(
        room_type=a.room_type, zones=[M.SceneZone(name=n, objects=list(o)) for n, o in a.zones],
        relation_subjects=[r[0] for r in a.relations], relations=[r[1] for r in a.relations],
        relation_objects=[r[2] for r in a.relations], navigation=a.navigation,
        region_objects=[o for o, _ in a.interaction_regions],
        region_descriptions=[d for _, d in a.interaction_regions], backend=a.backend, rejected=int(a.rejected),
        rejection_reasons=list(a.rejection_reasons))


def scene_language_from_msg(m: M.SceneLanguage) -> S.SceneLanguage:
    return S.SceneLanguage(
        room_type=m.room_type, zones=tuple((z.name, tuple(z.objects)) for z in m.zones),
        relations=tuple(zip(m.relation_subjects, m.relations, m.relation_objects)), navigation=m.navigation,
        interaction_regions=tuple(zip(m.region_objects, m.region_descriptions)), backend=m.backend,
        rejected=m.rejected, rejection_reasons=tuple(m.rejection_reasons))


# ---------------------------------------------------------------- rollouts

ROLLOUT_FRAME = "world"
_NS = 1_000_000_000


def duration_msg(seconds: float):
    """builtin_interfaces/Duration of ``seconds``, rounded to the nanosecond (sec may be negative)."""
    from builtin_interfaces.msg import Duration

    ns = round(float(seconds) * _NS)
    return Duration(sec=ns // _NS, nanosec=ns % _NS)


def duration_from_msg(m) -> float:
    # One correctly rounded division of the integer nanoseconds, so a time that came from a
    # value on the nanosecond grid (n / 1e9) comes back bit for bit.
    return (m.sec * _NS + m.nanosec) / _NS


def rollout_msg(r, stamp=None, collection_id: str = "") -> M.Rollout:
    """``aa_interfaces/Rollout`` of an :class:`aa_core.rollout.types.Rollout`.

    Parameters
    ----------
    r : Rollout
    stamp : builtin_interfaces/Time, optional
        Header stamp (also the joint trajectory's start).
    collection_id : str, optional
        The collection (bag name) the episode belongs to; not part of the core type.

    Notes
    -----
    Joint sample times become ``Duration``s, so they are kept to the nanosecond;
    everything else round-trips exactly through :func:`rollout_from_msg`. The
    joint commands are a second trajectory with the samples' names and times.

    Raises
    ------
    ValueError
        The joint samples, joint commands or object poses do not match ``times``
        (commands and poses may be empty: not recorded) or a row is not
        ``len(joint_names)`` long.
    """
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    width = len(r.joint_names)
    what = f"rollout {r.policy}/{r.episode}"
    if len(r.times) != len(r.joint_positions):
        raise ValueError(f"{what}: {len(r.times)} times for {len(r.joint_positions)} joint samples")
    if any(len(row) != width for row in r.joint_positions):
        raise ValueError(f"{what}: joint samples must have {width} values (joint_names)")
    if r.joint_commands and len(r.joint_commands) != len(r.times):
        raise ValueError(f"{what}: {len(r.times)} times for {len(r.joint_commands)} joint commands")
    if any(len(row) != width for row in r.joint_commands):
        raise ValueError(f"{what}: joint commands must have {width} values (joint_names)")
    if r.object_poses and len(r.object_poses) != len(r.times):
        raise ValueError(f"{what}: {len(r.times)} times for {len(r.object_poses)} object poses")
    if r.part_positions and len(r.part_positions) != len(r.times):
        raise ValueError(f"{what}: {len(r.times)} times for {len(r.part_positions)} part positions")
    m = M.Rollout()
    if stamp is not None:
        m.header.stamp = stamp
    m.header.frame_id = ROLLOUT_FRAME
    m.collection_id = collection_id
    m.asset_id, m.asset_uri, m.asset_name = r.asset_id, r.asset_uri, r.asset_name
    m.skill, m.embodiment, m.policy = r.skill, r.embodiment, r.policy
    m.episode, m.seed = int(r.episode), int(r.seed)
    m.success = bool(r.success)
    m.attempts, m.considered = int(r.attempts), int(r.considered)
    m.candidate_id, m.anchor_id, m.affordance = r.candidate_id, r.anchor_id, r.affordance
    m.approach_side = r.approach_side
    m.object_pose, m.grasp_pose = pose_msg(r.object_pose), pose_msg(r.grasp_pose)
    m.ik_solution = [float(x) for x in r.ik_solution]

    def trajectory(rows) -> JointTrajectory:
        traj = JointTrajectory(joint_names=list(r.joint_names))
        if stamp is not None:
            traj.header.stamp = stamp
        traj.points = [JointTrajectoryPoint(positions=[float(x) for x in row], time_from_start=duration_msg(t))
                       for t, row in zip(r.times, rows)]
        return traj

    m.joint_samples = trajectory(r.joint_positions)
    # the samples' joint names also without commands: the message promises the same joints for both
    m.joint_commands = trajectory(r.joint_commands)
    m.randomization = metrics_msg(r.randomization)
    m.distractor_poses = [pose_msg(p) for p in r.distractor_poses]
    m.attempt_log = [M.RolloutAttempt(candidate_id=a.candidate_id, anchor_id=a.anchor_id, outcome=a.outcome,
                                      detail=a.detail, executed=bool(a.executed)) for a in r.attempt_log]
    m.wall_time = float(r.wall_time)
    m.physics_steps = int(r.physics_steps)
    m.message = r.message
    m.object_poses = [pose_msg(p) for p in r.object_poses]
    m.part_joint = r.part_joint
    m.part_positions = [float(x) for x in r.part_positions]
    return m


def rollout_from_msg(m: M.Rollout):
    """The :class:`aa_core.rollout.types.Rollout` of an ``aa_interfaces/Rollout`` (see :func:`rollout_msg`).

    Raises
    ------
    ValueError
        Joint commands or object poses are recorded but do not match the joint
        samples (their count, or the commands' joint names).
    """
    from aa_core.rollout.types import Rollout, RolloutAttempt

    points, commands = m.joint_samples.points, m.joint_commands.points
    what = f"rollout {m.policy}/{m.episode}"
    if commands and (len(commands) != len(points)
                     or list(m.joint_commands.joint_names) != list(m.joint_samples.joint_names)):
        raise ValueError(f"{what}: {len(commands)} joint commands of {list(m.joint_commands.joint_names)} "
                         f"for {len(points)} joint samples of {list(m.joint_samples.joint_names)}")
    if m.object_poses and len(m.object_poses) != len(points):
        raise ValueError(f"{what}: {len(m.object_poses)} object poses for {len(points)} joint samples")
    if len(m.part_positions) and len(m.part_positions) != len(points):
        raise ValueError(f"{what}: {len(m.part_positions)} part positions for {len(points)} joint samples")
    return Rollout(
        asset_id=m.asset_id, asset_uri=m.asset_uri, asset_name=m.asset_name, skill=m.skill,
        embodiment=m.embodiment, policy=m.policy, episode=m.episode, seed=m.seed, success=m.success,
        attempts=m.attempts, considered=m.considered, candidate_id=m.candidate_id, anchor_id=m.anchor_id,
        affordance=m.affordance, approach_side=m.approach_side, object_pose=pose_from_msg(m.object_pose),
        grasp_pose=pose_from_msg(m.grasp_pose), ik_solution=tuple(m.ik_solution),
        joint_names=tuple(m.joint_samples.joint_names),
        times=tuple(duration_from_msg(p.time_from_start) for p in points),
        joint_positions=tuple(tuple(p.positions) for p in points),
        joint_commands=tuple(tuple(p.positions) for p in commands),
        object_poses=tuple(pose_from_msg(p) for p in m.object_poses),
        part_joint=m.part_joint, part_positions=tuple(m.part_positions),
        randomization=metrics_from_msg(m.randomization),
        distractor_poses=tuple(pose_from_msg(p) for p in m.distractor_poses),
        attempt_log=tuple(RolloutAttempt(candidate_id=a.candidate_id, anchor_id=a.anchor_id, outcome=a.outcome,
                                         detail=a.detail, executed=a.executed) for a in m.attempt_log),
        wall_time=m.wall_time, physics_steps=m.physics_steps, message=m.message)


# ---------------------------------------------------------------- what a skill publishes beyond its banks

def published_msg(item, frame_id: str, stamp):
    """The ROS message of one item a skill publishes (:meth:`aa_core.skills.skill.Skill.published`):
    a GridMap as ``nav_msgs/OccupancyGrid``, a Pose as ``geometry_msgs/PoseStamped``, a tuple of Poses as
    ``nav_msgs/Path``; each in ``frame_id`` at ``stamp``."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import OccupancyGrid, Path
    from std_msgs.msg import Header

    from aa_core.skills.navigation.types import GridMap

    header = Header(frame_id=frame_id, stamp=stamp)
    if isinstance(item, GridMap):
        rows, cols = item.shape
        m = OccupancyGrid(header=header)
        m.info.map_load_time = stamp
        m.info.resolution = float(item.resolution)
        m.info.width, m.info.height = int(cols), int(rows)
        m.info.origin = pose_msg(S.Pose(position=(float(item.origin[0]), float(item.origin[1]), 0.0)))
        # OccupancyGrid's data is row-major from the origin cell, int8: a layout map's instance indices fit
        m.data = array.array("b", np.clip(np.asarray(item.data), -1, 127).astype(np.int8).ravel().tobytes())
        return m
    if isinstance(item, S.Pose):
        return PoseStamped(header=header, pose=pose_msg(item))
    if isinstance(item, tuple) and all(isinstance(p, S.Pose) for p in item):
        return Path(header=header, poses=[PoseStamped(header=header, pose=pose_msg(p)) for p in item])
    raise TypeError(f"published_msg: no message for {type(item).__name__}")
