"""The candidate format of the multi-finger hand skills, and its conversions to the hand's own types.

``dex_grasp`` writes one hand per candidate; a two-hand skill writes two with
the same helpers (``prefix=True`` when both hands are of one kind). Hand ``k``
of a candidate is ``params.end_effectors[k]``.

Candidate (``aa_core.schema.Candidate``)
----------------------------------------
``skill``
    ``"dex_grasp"``.
``sub_skill``, ``diversity.contact_mode``
    The proposal category (:data:`aa_core.hand.proposals.CATEGORIES`):
    ``"top_rim"``, ``"convex_hold"`` ...
``target``
    ``kind = "hand_contacts"``; ``points`` / ``normals``: the proposal's
    contact targets (surface point, outward unit normal, asset frame), hand 0's
    then hand 1's; ``frame``: their centroid, oriented as hand 0's wrist at
    generation. The target stays the proposal's through every stage: it is
    what an optimization starts from (:func:`proposal_of`).
``params``
    - ``end_effectors``: the hand names (the embodiment file's effector name
      for one hand; two hands of one kind need distinct names).
    - ``ee_poses``: pose of each hand's ``ee_link`` (the wrist) in the asset frame.
    - ``widths``: empty.
    - ``joint_names`` / ``joint_positions``: each hand's joints in its
      ``MultiFingerHand.joints`` order (rad), hand 0's then hand 1's; with
      ``prefix`` every name is ``"<end effector>/<joint>"``.
    - ``contacts``: the expected contact points, one per target and in the
      targets' order; ``contact_links`` / ``contact_spheres`` (same length):
      the hand link making each contact and the hand collision sphere it is
      modelled by (prefixed like the joints).
    - ``directions``: the palm normal of each hand in the asset frame (the
      approach; ``diversity.approach_direction`` is hand 0's).
    - ``values``: ``("category", n)``, ``("proposal_score", s)``; after
      optimization also ``("J_<term>", v)`` for every optimizer term
      (:data:`aa_core.hand.optimizer.TERMS`: ``J_clear`` ... ``J_cat``,
      unweighted, last stage), ``("max_penetration", m)``,
      ``("optimizer_converged", 0 or 1)`` and ``("optimizer_time", s)``; a
      two-hand candidate's skill names its own per-hand values.

    At the generated stage ``ee_poses``, ``joint_positions`` and the contacts
    are the proposal's start and targets; after optimization they are the
    optimized hand and its contacts (the surface point nearest each target
    sphere).
``trajectory`` (after optimization; ``trajectory_family`` :data:`FAMILY`)
    Waypoints ``"pregrasp"`` (the hand at the end of the pregrasp stage),
    ``"grasp"`` (the optimized hand), ``"squeeze"`` (the wrist held, joint
    targets past the contacts: :func:`aa_core.hand.validation.squeeze_targets`)
    and ``"lift"`` (the wrist raised ``lift_height`` along +z, squeeze
    targets held). ``ee_poses``: one wrist pose per hand; ``joint_positions``:
    the hands' joint vectors concatenated like ``params.joint_positions``;
    ``gripper_commands`` empty. ``time_from_start`` is the end of the
    validation phase that reaches the waypoint: ``pregrasp_steps``, then
    ``+ grasp_steps``, ``+ squeeze_steps``, ``+ settle_steps + hold_steps +
    lift_steps``, times ``time_step``.

The conversions are exact for poses and joints; a rebuilt
:class:`~aa_core.hand.optimizer.HandGrasp` takes its contact normals from the
targets (the optimizer turns the pads onto them), and :func:`refine_contacts`
recomputes contacts from an object's field exactly as the optimizer does.
"""
from __future__ import annotations

from typing import List, Optional, Sequence, Tuple, Union

import numpy as np

from aa_core.errors import ConfigError
from aa_core.hand.description import MultiFingerHand
from aa_core.hand.kinematics import HandKinematics
from aa_core.hand.optimizer import TERMS, Contact, ContactTarget, HandGrasp, HandProposal
from aa_core.hand.sdf import ObjectSdf
from aa_core.schema import Candidate, Params, Pose, Target, Waypoint
from aa_core.se3 import matrix_to_quat, pose_matrix
from aa_core.skills.dex_grasp.hand_model import approach_in

KIND = "hand_contacts"
FAMILY = "pregrasp-grasp-squeeze-lift"
WAYPOINTS = ("pregrasp", "grasp", "squeeze", "lift")

HandState = Union[HandGrasp, HandProposal]
Part = Tuple[str, HandState, MultiFingerHand]


# -- poses ------------------------------------------------------------------------------------

def wrist_pose(wrist) -> Pose:
    """A (4, 4) transform as a :class:`Pose`."""
    w = np.asarray(wrist, dtype=float)
    return Pose(_t(w[:3, 3]), _t(matrix_to_quat(w[:3, :3])))


def wrist_matrix(pose: Pose) -> np.ndarray:
    """(4, 4) transform of a :class:`Pose`, its rotation re-orthonormalized (poses travel as floats)."""
    m = pose_matrix(pose.position, pose.quat)
    u, _, vt = np.linalg.svd(m[:3, :3])
    m[:3, :3] = u @ vt
    return m


# -- building a candidate's fields --------------------------------------------------------------

def _named(prefix: bool, ee: str, name: str) -> str:
    return f"{ee}/{name}" if prefix else name


def _contacts_of(state: HandState, hand: MultiFingerHand):
    """(points, links, spheres) of a proposal's targets or a grasp's contacts."""
    if isinstance(state, HandGrasp):
        return ([c.point for c in state.contacts], [c.link for c in state.contacts],
                [c.sphere for c in state.contacts])
    link = {s.name: s.link for s in hand.spheres}
    unknown = [t.sphere for t in state.targets if t.sphere not in link]
    if unknown:
        raise ConfigError(f"proposal: targets name spheres {unknown} that hand {hand.name!r} does not have")
    return ([t.point for t in state.targets], [link[t.sphere] for t in state.targets],
            [t.sphere for t in state.targets])


def hand_params(parts: Sequence[Part], prefix: bool, values: Sequence[Tuple[str, float]] = ()) -> Params:
    """The ``params`` of a candidate holding ``parts`` (module docstring).

    Parameters
    ----------
    parts : sequence of (end effector name, HandGrasp or HandProposal, MultiFingerHand)
        One per hand, in end-effector order.
    prefix : bool
        Name joints, contact links and spheres ``"<end effector>/<name>"``
        (two hands of one kind). Without it the hands' names must not collide.
    values : sequence of (str, float)
        ``params.values``.

    Raises
    ------
    ConfigError
        No hand, repeated end-effector names, a joint vector of the wrong
        length, or (``prefix`` False) two hands naming the same joint or sphere.
    """
    if not parts:
        raise ConfigError("hand_params: needs at least one hand")
    ees = [ee for ee, _, _ in parts]
    if len(set(ees)) != len(ees):
        raise ConfigError(f"hand_params: end effectors must be distinct, got {ees}")
    names, q, points, links, spheres, poses, approach = [], [], [], [], [], [], []
    for ee, state, hand in parts:
        joints = np.asarray(state.q, dtype=float).reshape(-1)
        if len(joints) != len(hand.joints):
            raise ConfigError(f"hand_params: {ee}: {len(joints)} joint values for the {len(hand.joints)} "
                              f"joints of {hand.name!r}")
        names += [_named(prefix, ee, j) for j in hand.joints]
        q += [float(x) for x in joints]
        pts, lks, sps = _contacts_of(state, hand)
        points += [_t(x) for x in pts]
        links += [_named(prefix, ee, x) for x in lks]
        spheres += [_named(prefix, ee, x) for x in sps]
        poses.append(wrist_pose(state.wrist))
        approach.append(_t(approach_in(hand, state.wrist)))
    if not prefix and (len(set(names)) != len(names) or len(set(spheres)) != len(spheres)):
        raise ConfigError("hand_params: the hands name the same joints or spheres; use prefix=True")
    return Params(end_effectors=tuple(ees), ee_poses=tuple(poses), widths=(), joint_names=tuple(names),
                  joint_positions=tuple(q), contacts=tuple(points), directions=tuple(approach),
                  values=tuple((str(k), float(v)) for k, v in values), contact_links=tuple(links),
                  contact_spheres=tuple(spheres))


def hand_target(proposals: Sequence[HandProposal]) -> Target:
    """The ``target`` of a candidate started from ``proposals`` (one per hand, in end-effector order)."""
    targets = [t for p in proposals for t in p.targets]
    if not targets:
        raise ConfigError("hand_target: the proposals have no contact targets")
    points = np.array([t.point for t in targets], dtype=float)
    quat = matrix_to_quat(np.asarray(proposals[0].wrist, dtype=float)[:3, :3])
    return Target(kind=KIND, points=tuple(_t(x) for x in points),
                  normals=tuple(_t(np.asarray(t.normal, float) / np.linalg.norm(t.normal)) for t in targets),
                  frame=Pose(_t(points.mean(axis=0)), _t(quat)))


def category_values(category: int, score: float) -> Tuple[Tuple[str, float], ...]:
    """``params.values`` of a generated candidate."""
    return (("category", float(category)), ("proposal_score", float(score)))


def optimizer_values(grasp: HandGrasp) -> Tuple[Tuple[str, float], ...]:
    """What an optimization adds to ``params.values`` (module docstring)."""
    return (tuple((f"J_{t}", float(grasp.terms.get(t, 0.0))) for t in TERMS)
            + (("max_penetration", float(grasp.max_penetration)),
               ("optimizer_converged", 1.0 if grasp.converged else 0.0),
               ("optimizer_time", float(grasp.wall_time))))


def hand_trajectory(parts: Sequence[Tuple[HandGrasp, np.ndarray]], validation) -> Tuple[Waypoint, ...]:
    """The four waypoints of optimized hands (module docstring).

    Parameters
    ----------
    parts : sequence of (HandGrasp, squeeze joint targets (m,))
        One per hand, in end-effector order.
    validation : aa_core.hand.validation.HandValidationParams
        Phase lengths, time step and lift height.
    """
    v = validation
    dt = float(v.time_step)
    times = np.cumsum([v.pregrasp_steps, v.grasp_steps, v.squeeze_steps,
                       v.settle_steps + v.hold_steps + v.lift_steps]) * dt
    lifted = []
    for g, _ in parts:
        w = np.array(g.wrist, dtype=float)
        w[2, 3] += v.lift_height
        lifted.append(w)

    def joints(qs) -> Tuple[float, ...]:
        return tuple(float(x) for q in qs for x in np.asarray(q, dtype=float))

    squeeze = [s for _, s in parts]
    rows = (
        ([g.pregrasp_wrist for g, _ in parts], joints(g.pregrasp_q for g, _ in parts)),
        ([g.wrist for g, _ in parts], joints(g.q for g, _ in parts)),
        ([g.wrist for g, _ in parts], joints(squeeze)),
        (lifted, joints(squeeze)),
    )
    return tuple(Waypoint(label=label, time_from_start=float(t), ee_poses=tuple(wrist_pose(w) for w in wrists),
                          joint_positions=q)
                 for label, t, (wrists, q) in zip(WAYPOINTS, times, rows))


# -- reading a candidate back -------------------------------------------------------------------

def entries_of(c: Candidate, names: Sequence[str], index: int, hand_names: Sequence[str]) -> List[int]:
    """Indices of the entries of ``names`` that belong to hand ``index`` of ``c``."""
    ees = c.params.end_effectors
    if not 0 <= index < len(ees):
        raise ConfigError(f"{c.candidate_id}: no end effector {index}; it has {list(ees)}")
    mine = f"{ees[index]}/"
    if any(n.startswith(mine) for n in names):
        return [i for i, n in enumerate(names) if n.startswith(mine)]
    if len(ees) == 1:
        return list(range(len(names)))
    # unprefixed hands of different kinds: each entry is named as its own hand names it
    known = set(hand_names)
    return [i for i, n in enumerate(names) if n in known]


def own_name(name: str, c: Candidate, index: int) -> str:
    """``name`` without the ``"<end effector>/"`` prefix of hand ``index`` of ``c``."""
    mine = f"{c.params.end_effectors[index]}/"
    return name[len(mine):] if name.startswith(mine) else name


def joint_indices(c: Candidate, hand: MultiFingerHand, index: int) -> List[int]:
    """Indices into ``params.joint_names`` (and every joint vector) of hand ``index``'s joints, in ``hand.joints`` order.

    Raises
    ------
    ConfigError
        The candidate names other joints for that hand, or its joint vector has another length.
    """
    idx = entries_of(c, c.params.joint_names, index, hand.joints)
    got = [own_name(c.params.joint_names[i], c, index) for i in idx]
    if got != list(hand.joints):
        raise ConfigError(f"{c.candidate_id}: end effector {index} names joints {got}, hand {hand.name!r} "
                          f"has {list(hand.joints)}")
    if len(c.params.joint_positions) != len(c.params.joint_names):
        raise ConfigError(f"{c.candidate_id}: {len(c.params.joint_positions)} joint positions for "
                          f"{len(c.params.joint_names)} joint names")
    return idx


def _pose(c: Candidate, poses: Sequence[Pose], index: int, what: str) -> np.ndarray:
    if len(poses) != len(c.params.end_effectors):
        raise ConfigError(f"{c.candidate_id}: {what} has {len(poses)} poses for end effectors "
                          f"{list(c.params.end_effectors)}")
    return wrist_matrix(poses[index])


def proposal_of(c: Candidate, hand: MultiFingerHand, index: int = 0) -> HandProposal:
    """The optimizer start of hand ``index`` of ``c``: its wrist, joints and contact targets.

    Raises
    ------
    ConfigError
        ``c`` is not in the hand format (module docstring) for ``hand``.
    """
    p = c.params
    joints = joint_indices(c, hand, index)
    if len(p.contact_spheres) != len(c.target.points) or len(c.target.normals) != len(c.target.points):
        raise ConfigError(f"{c.candidate_id}: {len(c.target.points)} target points, {len(c.target.normals)} "
                          f"normals and {len(p.contact_spheres)} contact spheres: expected one of each per contact")
    own = entries_of(c, p.contact_spheres, index, [s.name for s in hand.spheres])
    targets = tuple(ContactTarget(own_name(p.contact_spheres[i], c, index), _t(c.target.points[i]),
                                  _t(c.target.normals[i])) for i in own)
    return HandProposal(wrist=_pose(c, p.ee_poses, index, "params.ee_poses"),
                        q=np.array([p.joint_positions[i] for i in joints], dtype=float), targets=targets)


def hand_grasp_of(c: Candidate, hand: MultiFingerHand, index: int = 0) -> HandGrasp:
    """The optimized hand ``index`` of ``c``: wrist, joints, the pregrasp waypoint's hand, its contacts.

    Contact normals are the targets'; ``terms``, ``converged``,
    ``max_penetration`` and ``wall_time`` come from ``params.values``; no
    stage results. Use :func:`refine_contacts` for the field's own contacts.

    Raises
    ------
    ConfigError
        ``c`` is not in the hand format for ``hand``, or has no
        ``"pregrasp"`` waypoint (it was never optimized).
    """
    p = c.params
    joints = joint_indices(c, hand, index)
    pre = next((w for w in c.trajectory if w.label == "pregrasp"), None)
    if pre is None:
        raise ConfigError(f"{c.candidate_id}: no pregrasp waypoint; the candidate was not optimized")
    if len(pre.joint_positions) != len(p.joint_names):
        raise ConfigError(f"{c.candidate_id}: the pregrasp waypoint has {len(pre.joint_positions)} joint "
                          f"positions for {len(p.joint_names)} joints")
    n = len(p.contacts)
    if not (len(p.contact_links) == len(p.contact_spheres) == n == len(c.target.normals)):
        raise ConfigError(f"{c.candidate_id}: {n} contacts, {len(p.contact_links)} contact links, "
                          f"{len(p.contact_spheres)} contact spheres and {len(c.target.normals)} target "
                          "normals: expected one of each per contact")
    label = {s.name: s.label for s in hand.spheres}
    own = entries_of(c, p.contact_spheres, index, list(label))
    contacts = []
    for i in own:
        sphere = own_name(p.contact_spheres[i], c, index)
        if sphere not in label:
            raise ConfigError(f"{c.candidate_id}: contact sphere {sphere!r} is not a sphere of {hand.name!r}")
        contacts.append(Contact(sphere=sphere, label=label[sphere], link=own_name(p.contact_links[i], c, index),
                                point=_t(p.contacts[i]), normal=_t(c.target.normals[i]), gap=0.0))
    values = dict(p.values)
    return HandGrasp(wrist=_pose(c, p.ee_poses, index, "params.ee_poses"),
                     q=np.array([p.joint_positions[i] for i in joints], dtype=float),
                     pregrasp_wrist=_pose(c, pre.ee_poses, index, "the pregrasp waypoint"),
                     pregrasp_q=np.array([pre.joint_positions[i] for i in joints], dtype=float),
                     contacts=tuple(contacts), terms={t: float(values.get(f"J_{t}", 0.0)) for t in TERMS},
                     stages=(), converged=bool(values.get("optimizer_converged", 0.0)),
                     max_penetration=float(values.get("max_penetration", 0.0)),
                     wall_time=float(values.get("optimizer_time", 0.0)))


def refine_contacts(grasp: HandGrasp, kin: HandKinematics, sdf: ObjectSdf) -> HandGrasp:
    """``grasp`` with each contact recomputed from the field as the optimizer does.

    The point is the field's nearest surface point to the sphere's centre,
    the normal the field's unit gradient there, the gap distance minus radius.
    """
    if not grasp.contacts:
        return grasp
    index = {n: i for i, n in enumerate(kin.sphere_names)}
    unknown = [c.sphere for c in grasp.contacts if c.sphere not in index]
    if unknown:
        raise ConfigError(f"contacts name spheres {unknown} that hand {kin.hand.name!r} does not have")
    idx = np.array([index[c.sphere] for c in grasp.contacts])
    centers = kin.sphere_centers(grasp.wrist, grasp.q)[idx]
    d, g = sdf.evaluate(centers)
    unit = g / np.maximum(np.linalg.norm(g, axis=1), 1e-12)[:, None]
    surface = centers - d[:, None] * unit
    contacts = tuple(Contact(sphere=c.sphere, label=c.label, link=c.link, point=_t(s), normal=_t(n),
                             gap=float(di - kin.sphere_radii[i]))
                     for c, s, n, di, i in zip(grasp.contacts, surface, unit, d, idx))
    return HandGrasp(wrist=grasp.wrist, q=grasp.q, pregrasp_wrist=grasp.pregrasp_wrist, pregrasp_q=grasp.pregrasp_q,
                     contacts=contacts, terms=grasp.terms, stages=grasp.stages, converged=grasp.converged,
                     max_penetration=grasp.max_penetration, wall_time=grasp.wall_time)


def category_of(c: Candidate) -> Optional[int]:
    """The proposal category number of ``c``, or None."""
    v = dict(c.params.values).get("category")
    return None if v is None else int(round(v))


def _t(v) -> tuple:
    return tuple(float(x) for x in v)
