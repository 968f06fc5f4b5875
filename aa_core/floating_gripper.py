"""Floating-gripper lift test (protocol ``floating_gripper_lift``) in PyBullet DIRECT.

The embodiment's hand (the URDF subtree rooted at ``emb.gripper.ee_link``,
without the arm) is held by a world-fixed constraint whose target frame is
moved each step, so the hand follows a prescribed path but its contacts with
the object are solved as forces, not teleports. The object is one free rigid
body made of the asset's convex collision parts, placed with its asset frame
at the world origin, so poses given in the asset frame are world poses.

Protocol (numbers from ``emb.validation``):

1. friction coefficient ``lateral_friction`` between object and fingers;
2. gravity off; fingers open at ``finger_open``; the hand starts at the
   pre-grasp pose, ``pregrasp_distance`` back along ``R_hand @ approach_axis``
   (an open hand overlapping the object there or at the grasp pose fails the
   trial before any step);
3. approach to the grasp pose in ``approach_steps`` steps (minimum-jerk timing
   along the straight line);
4. close both prismatic finger joints (the URDF mimic is ignored by PyBullet,
   so both are driven) with force ``finger_force`` over ``close_steps`` steps;
5. gravity on (-9.81 z), hold ``hold_steps`` steps with the fingers squeezing;
6. lift the hand ``lift_height`` in +z over ``lift_steps`` steps (minimum-jerk
   timing), gravity on;
7. pass when ``z_obj(lift end) - z_obj(close end) >= pass_lift``.

Robustness re-tests (numbers from :class:`RobustnessProtocol`), run on a grasp
that passed, with the hand kept at its lifted pose and the object still held;
the first failure ends them and skips the rest:

8. the two fingers are coupled (the URDF mimic, as a gear constraint) so that a
   sideways load cannot slide both fingers together onto a joint limit, and the
   solver makes ``non_contact_iterations`` passes over the hand's joint
   constraints per iteration (see there why);
9. the world's gravity goes off and the object's weight becomes an external
   force (gravity is world-global, each trial's directions are its own): for
   each of ``gravity_directions`` directions, uniform on the sphere and drawn
   from ``np.random.default_rng(trial.seed)``, the load turns from the previous
   one (1 g down for the first) to ``gravity_scale`` g along it over
   ``gravity_ramp_steps`` steps and stays there to ``gravity_steps``; then it
   turns back to 1 g down;
10. a shake of the hand about the grasp centre (``shake_translation`` along and
    ``shake_rotation`` about random axes, one smooth cycle in ``shake_steps``);
11. the finger force times ``grip_factor`` for ``grip_steps``.

A sub-test fails when the object's centre of mass has moved more than
``slip_tol`` in the hand frame since the robustness tests began (looked at
every :data:`CHECK_EVERY` steps and at the end), or, at its end, when either
finger no longer touches the object or the two interpenetrate deeper than
``penetration_tol``. Near its limit a held grasp either sticks or slides, and
which one is decided by rounding: moving 200 mug-handle grasps by 1 um changed
the robust verdict of 15 of them (the lift verdict of none), so ``robust``
is best read together with its margins (``max_gravity_slip``).

:meth:`FloatingGripperSim.run_many` runs several trials in one PyBullet world
at once: one hand and object copy per trial, all at the same coordinates but
in different collision groups, stepped together (:mod:`aa_core.sim_batching`).
"""
from __future__ import annotations

import dataclasses
import logging
import os
import pathlib
import shutil
import tempfile
import time
import weakref
import xml.etree.ElementTree as ET
from collections import OrderedDict
from dataclasses import dataclass
from typing import Dict, Generator, List, Optional, Sequence, Tuple

import numpy as np
import pybullet as p
import trimesh

from .embodiment import Embodiment, resolve_data_uri
from .errors import AssetError, ConfigError, SimulationError
from .schema import Asset
from .se3 import matrix_to_quat, quat_to_matrix
from .sim_batching import StepSettings, WorldSettings, run_lockstep

_LOG = logging.getLogger(__name__)

FAILURE_REASONS = ("penetration_at_start", "object_moved_on_approach",
                   "no_contact_after_close", "dropped", "slipped")
# ``TrialResult.robustness_failure`` is "<test>:<reason>" with these parts.
ROBUSTNESS_TESTS = ("gravity", "shake", "reduced_grip")
ROBUSTNESS_REASONS = ("dropped", "slipped", "lost_contact", "penetration")

GRAVITY = -9.81
# Deeper than this (m) at the pre-grasp or the open grasp pose is a collision,
# not contact noise (PyBullet convex hulls carry a ~1 mm margin).
PENETRATION_TOL = 0.002
# The hand may brush the free-floating object on the way in; beyond this the
# approach itself has pushed it and the grasp is not the one that was asked for.
APPROACH_MOVE_TOL = 0.005          # m
APPROACH_TURN_TOL = np.deg2rad(5.0)  # rad
# A finger within this distance (m) of the object counts as touching it.
CONTACT_TOL = 0.001
# Constraint force (N) holding the hand on its path: far above any finger or
# contact force in the protocol, so the hand is not pushed around by the object.
HAND_CONSTRAINT_FORCE = 5000.0
# Error reduction of non-contact constraints (the hand constraint); see _World.
HAND_ERP = 0.8
# Fingers reach the closed target in this fraction of close_steps at most, so
# even a thin part is squeezed (not still being approached) when closing ends.
CLOSE_SPEED_FRACTION = 0.75
# How often (steps) the approach, lift and robustness phases look for an early exit.
CHECK_EVERY = 10
# Where the hand waits between trials: far enough that no pair overlaps, which
# makes the broadphase drop every hand-object contact manifold.
PARK_POSITION = (0.0, 0.0, 100.0)
# Peak acceleration of the minimum-jerk profile is this times distance / duration^2.
_MIN_JERK_PEAK_ACC = 10.0 / np.sqrt(3.0)
# Collision groups are bits of a C int; slot k of a batch world uses bit k.
MAX_PARALLEL = 30
# world settings of the lift protocol's phases: PyBullet's defaults but gravity
_NO_GRAVITY = StepSettings((0.0, 0.0, 0.0))
_GRAVITY_DOWN = StepSettings((0.0, 0.0, GRAVITY))


_SHAKE_GRID = np.linspace(0.0, 1.0, 100001)
_SHAKE_PEAK = float(np.max(np.abs(np.sin(2.0 * np.pi * _SHAKE_GRID) * np.sin(np.pi * _SHAKE_GRID))))


def _shake_profile(s: float) -> float:
    """One smooth cycle in [-1, 1] for ``s`` in [0, 1], at rest (zero velocity) at both ends."""
    return float(np.sin(2.0 * np.pi * s) * np.sin(np.pi * s)) / _SHAKE_PEAK


@dataclass(frozen=True)
class RobustnessProtocol:
    """Robustness re-tests of a grasp that passed the lift (see the module docstring).

    Attributes
    ----------
    gravity_directions : int
        Random gravity directions tried (K).
    gravity_scale : float
        Gravity magnitude during those tests, in g (9.81 m/s^2).
    gravity_steps : int
        Steps each direction is held, the ramp included.
    gravity_ramp_steps : int
        Steps over which the load turns from the previous direction (the
        first from 1 g down, as during the lift) to the next one; the last
        direction's test then turns it back to 1 g down in as many steps.
    slip_tol : float
        Largest displacement (m) of the object's centre of mass in the hand
        frame, counted from the start of the robustness tests.
    penetration_tol : float
        Deepest hand-object interpenetration (m) accepted at the end of a
        sub-test. The Panda finger contacts are soft (30 kN/m in the URDF), so
        the 70 N grip alone presses ~2.3 mm in.
    shake_steps : int
        Duration of the shake (one cycle; its peak acceleration is about
        61 amplitude / duration^2, ~5 m/s^2 for the defaults).
    shake_translation : float
        Peak hand displacement of the shake (m).
    shake_rotation : float
        Peak hand rotation of the shake (rad), about an axis through the grasp
        centre (the embodiment's TCP).
    grip_factor : float
        Finger force multiplier for the reduced-grip hold.
    grip_steps : int
        Steps of the reduced-grip hold.
    coupling_force : float
        Maximum force (N) of the finger coupling; far above any load the
        fingers can hold by friction, so the coupling acts as a rigid rack.
    coupling_erp : float
        Fraction of the coupling's position error corrected per step.
    non_contact_iterations : int
        PyBullet ``numNonContactInnerIterations`` during these tests (the lift
        keeps PyBullet's 1). With one pass, the outcome depends on the order in
        which Bullet happens to list the hand's motors, limits and couplings
        (adding one inert constraint to the world moved the robust count of
        200 mug grasps from 153 to 172); from 2 passes on it no longer does.
    """

    gravity_directions: int = 8
    gravity_scale: float = 1.5
    gravity_steps: int = 60
    gravity_ramp_steps: int = 20
    slip_tol: float = 0.02
    penetration_tol: float = 0.005
    shake_steps: int = 60
    shake_translation: float = 0.005
    shake_rotation: float = float(np.deg2rad(5.0))
    grip_factor: float = 0.5
    grip_steps: int = 60
    coupling_force: float = 1000.0
    coupling_erp: float = 0.2
    non_contact_iterations: int = 4

    def __post_init__(self):
        counts = {"gravity_directions": self.gravity_directions, "gravity_steps": self.gravity_steps,
                  "shake_steps": self.shake_steps, "grip_steps": self.grip_steps,
                  "non_contact_iterations": self.non_contact_iterations,
                  "gravity_ramp_steps": self.gravity_ramp_steps}
        for name, value in counts.items():
            if not (float(value) == int(value) and value >= (0 if name == "gravity_directions" else 1)):
                raise ConfigError(f"robustness.{name} must be a count (>= 1, directions >= 0), got {value}")
        positive = {"gravity_scale": self.gravity_scale, "slip_tol": self.slip_tol,
                    "penetration_tol": self.penetration_tol, "grip_factor": self.grip_factor,
                    "coupling_force": self.coupling_force, "coupling_erp": self.coupling_erp}
        for name, value in positive.items():
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"robustness.{name} must be > 0, got {value}")
        for name in ("shake_translation", "shake_rotation"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"robustness.{name} must be >= 0, got {value}")

    @property
    def max_steps(self) -> int:
        """Steps of a grasp that passes every sub-test."""
        back = self.gravity_ramp_steps if self.gravity_directions else 0
        return self.gravity_directions * self.gravity_steps + back + self.shake_steps + self.grip_steps


@dataclass(frozen=True)
class GraspTrial:
    """One parallel-jaw grasp to test.

    Attributes
    ----------
    position : tuple
        (3,) ee_link position in the asset frame, metres.
    quat : tuple
        (4,) ee_link orientation x, y, z, w in the asset frame.
    width : float
        Expected opening at contact (m); informational only.
    seed : int
        Seeds ``np.random.default_rng`` for the robustness tests' random
        gravity directions and shake axes: same seed, same tests.
    """

    position: tuple
    quat: tuple
    width: float
    seed: int = 0


@dataclass(frozen=True)
class TrialResult:
    """Outcome of one :class:`GraspTrial`.

    The first six fields are the lift verdict; the rest the robustness
    re-tests, left at their defaults when those did not run (lift failed or
    ``robustness=False``).

    Attributes
    ----------
    passed : bool
        ``lift >= pass_lift``. Not affected by the robustness tests.
    failure_reason : str
        ``""`` if passed, else one of :data:`FAILURE_REASONS`. ``"dropped"``:
        the object left the hand; ``"slipped"``: still touching the hand at the
        end but lifted less than ``pass_lift``.
    lift : float
        z of the object's centre of mass at lift end minus at close end (m);
        for a lift stopped early (object fallen clear of the hand) the value
        when stopping, which only overestimates the final one.
    slip : float
        Displacement of the object's centre of mass in the hand frame between
        close end and lift end (m).
    final_width : float
        Finger gap (sum of both finger joint positions) at close end (m); for
        trials that end before closing, the open gap.
    steps : int
        Physics steps of the lift protocol (trials stop early once the outcome
        is fixed); robustness steps are counted in ``robustness_steps``.
    gravity_tests_passed : int
        Gravity directions the grasp held.
    gravity_tests_tried : int
        Gravity directions started (the failing one included; 0 if not tested).
    max_gravity_slip : float
        Largest in-hand displacement (m) of the object's centre of mass seen
        during the gravity tests, from the start of the robustness tests.
    disturbance_passed : bool
        Shake and reduced-grip hold both passed (False if not reached).
    max_disturbance_slip : float
        As ``max_gravity_slip``, during the shake and reduced-grip hold.
    robust : bool
        The robustness tests ran and every sub-test passed.
    robustness_failure : str
        ``""`` unless a sub-test failed, else ``"<test>:<reason>"`` with
        ``<test>`` in :data:`ROBUSTNESS_TESTS` and ``<reason>`` in
        :data:`ROBUSTNESS_REASONS`.
    robustness_steps : int
        Physics steps of the robustness tests.
    """

    passed: bool
    failure_reason: str
    lift: float
    slip: float
    final_width: float
    steps: int
    gravity_tests_passed: int = 0
    gravity_tests_tried: int = 0
    max_gravity_slip: float = 0.0
    disturbance_passed: bool = False
    max_disturbance_slip: float = 0.0
    robust: bool = False
    robustness_failure: str = ""
    robustness_steps: int = 0


# ----------------------------------------------------------------------------
# URDF subtree extraction


def _resolve_mesh_filename(filename: str, urdf_dir: pathlib.Path) -> pathlib.Path:
    """Absolute path of a URDF mesh reference.

    ``package://rest`` is tried relative to the URDF's folder (the pybullet_data
    convention) and, ROS style, as ``<pkg>/<path>`` with ``<pkg>`` one of the
    URDF folder's ancestors.

    Raises
    ------
    ConfigError
        No candidate file exists.
    """
    if filename.startswith("file://"):
        candidates = [pathlib.Path(filename[len("file://"):])]
    elif filename.startswith("package://"):
        rest = filename[len("package://"):]
        pkg, _, tail = rest.partition("/")
        candidates = [urdf_dir / rest]
        for ancestor in (urdf_dir, *urdf_dir.parents):
            if ancestor.name == pkg and tail:
                candidates.append(ancestor / tail)
            candidates.append(ancestor / rest)
    else:
        path = pathlib.Path(filename)
        candidates = [path if path.is_absolute() else urdf_dir / path]
    for cand in candidates:
        if cand.is_file():
            return cand.resolve()
    raise ConfigError(f"mesh {filename!r} referenced by the URDF in {urdf_dir} not found "
                      f"(tried {', '.join(str(c) for c in candidates[:4])})")


def extract_urdf_subtree(urdf_path: pathlib.Path, root_link: str, keep_visual: bool = False) -> str:
    """URDF text of the kinematic subtree rooted at ``root_link``.

    The subtree's links and joints are copied unchanged except that mesh
    filenames become absolute paths and, unless ``keep_visual``, visual
    elements are dropped (nothing is rendered in DIRECT mode). Materials that
    kept visuals reference by name but that were defined inside dropped links
    are re-declared at the top level.

    Parameters
    ----------
    urdf_path : pathlib.Path
        The full robot URDF.
    root_link : str
        Name of the link that becomes the new root (its parent joint is dropped).
    keep_visual : bool
        Keep ``<visual>`` elements.

    Returns
    -------
    str
        The new URDF document.

    Raises
    ------
    ConfigError
        Unreadable URDF, unknown ``root_link`` or a missing mesh file.
    """
    urdf_path = pathlib.Path(urdf_path)
    try:
        robot = ET.parse(urdf_path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ConfigError(f"cannot read URDF {urdf_path}: {exc}") from exc
    links = {el.get("name"): el for el in robot.findall("link")}
    if root_link not in links:
        raise ConfigError(f"{urdf_path}: no link {root_link!r} (links: {', '.join(sorted(links))})")
    children: Dict[str, List[ET.Element]] = {}
    for joint in robot.findall("joint"):
        parent = joint.find("parent")
        if parent is not None:
            children.setdefault(parent.get("link"), []).append(joint)

    kept_links, kept_joints, queue = [], [], [root_link]
    while queue:
        name = queue.pop(0)
        if name not in links:
            raise ConfigError(f"{urdf_path}: joint references unknown link {name!r}")
        kept_links.append(links[name])
        for joint in children.get(name, ()):
            kept_joints.append(joint)
            queue.append(joint.find("child").get("link"))

    urdf_dir = urdf_path.resolve().parent
    new = ET.Element("robot", {"name": f"{robot.get('name', 'robot')}_{root_link}"})
    defined = {m.get("name"): m for m in robot.iter("material") if len(m)}
    declared = set()
    for mat in robot.findall("material"):
        new.append(_copy(mat))
        declared.add(mat.get("name"))
    body = []
    for el in kept_links + kept_joints:
        el = _copy(el)
        if not keep_visual:
            for vis in el.findall("visual"):
                el.remove(vis)
        for mesh in el.iter("mesh"):
            if mesh.get("filename"):
                mesh.set("filename", str(_resolve_mesh_filename(mesh.get("filename"), urdf_dir)))
        for section in el.findall("visual"):
            for mat in section.findall("material"):
                name = mat.get("name")
                if not len(mat) and name in defined and name not in declared:
                    new.append(_copy(defined[name]))
                    declared.add(name)
        body.append(el)
    new.extend(body)
    return ET.tostring(new, encoding="unicode")


def _copy(el: ET.Element) -> ET.Element:
    return ET.fromstring(ET.tostring(el))


# ----------------------------------------------------------------------------
# Object geometry and inertia


def _convex_pieces(asset: Asset, log: logging.Logger) -> List[trimesh.Trimesh]:
    """Convex hulls of the asset's collision parts, degenerate ones skipped."""
    hulls = []
    for i, part in enumerate(asset.collision_parts):
        v = np.asarray(part.vertices, dtype=float).reshape(-1, 3)
        if len(v) < 4 or not np.all(np.isfinite(v)):
            log.warning("asset %s: collision part %d has no usable vertices, skipped", asset.asset_id, i)
            continue
        try:
            hull = trimesh.convex.convex_hull(v)
        except Exception as exc:  # qhull raises its own error types on flat input
            log.warning("asset %s: collision part %d is degenerate (%s), skipped", asset.asset_id, i, exc)
            continue
        hulls.append(hull)
    if not hulls:
        raise AssetError(f"asset {asset.asset_id}: no usable convex collision part")
    return hulls


def convex_inertia(pieces: Sequence[trimesh.Trimesh], mass: float,
                   center_of_mass: Sequence[float]) -> Tuple[np.ndarray, np.ndarray]:
    """Inertia of a uniform-density union of convex pieces about ``center_of_mass``.

    Overlaps between pieces are counted twice, which matches how the physics
    engine treats a compound of hulls. Pieces without volume (flat) fall back
    to a box over the bounds of all pieces.

    Parameters
    ----------
    pieces : sequence of trimesh.Trimesh
        Closed convex pieces in the asset frame.
    mass : float
        Total mass (kg).
    center_of_mass : (3,) float
        Point the tensor is taken about, asset frame.

    Returns
    -------
    moments : (3,) float
        Principal moments (kg m^2).
    axes : (3, 3) float
        Columns are the principal axes in the asset frame (a rotation).
    """
    com = np.asarray(center_of_mass, dtype=float)
    volumes = np.array([max(float(pc.volume), 0.0) for pc in pieces])
    total = float(volumes.sum())
    if total > 1e-12:
        rho = mass / total
        tensor = np.zeros((3, 3))
        for pc, vol in zip(pieces, volumes):
            if vol <= 0.0:
                continue
            r = np.asarray(pc.center_mass) - com
            # trimesh gives the tensor at unit density about the piece's centroid
            tensor += rho * (np.asarray(pc.moment_inertia) + vol * (r @ r * np.eye(3) - np.outer(r, r)))
    else:
        pts = np.vstack([pc.vertices for pc in pieces])
        ext = np.maximum(pts.max(axis=0) - pts.min(axis=0), 1e-3)
        tensor = mass / 12.0 * np.diag([ext[1] ** 2 + ext[2] ** 2, ext[0] ** 2 + ext[2] ** 2,
                                        ext[0] ** 2 + ext[1] ** 2])
        r = 0.5 * (pts.max(axis=0) + pts.min(axis=0)) - com
        tensor += mass * (r @ r * np.eye(3) - np.outer(r, r))
    moments, axes = np.linalg.eigh(0.5 * (tensor + tensor.T))
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    # an exactly zero moment (an ideal rod) would make the solver divide by zero
    moments = np.maximum(moments, 1e-9 * max(mass, 1e-6))
    return moments, axes


def _write_obj(path: pathlib.Path, mesh: trimesh.Trimesh) -> None:
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    path.write_text("\n".join(lines) + "\n")


def simplify_convex_hull(points, tolerance: float) -> trimesh.Trimesh:
    """Convex hull of a subset of ``points`` within ``tolerance`` of their full hull.

    Starting from the axis-extreme points, the point farthest outside the
    current hull is added until none is farther than ``tolerance``. The result
    is inside the full hull (the shape only loses material), and the physics
    engine's support-point searches get cheaper with fewer vertices.

    Parameters
    ----------
    points : (n, 3) float
        n >= 4 points, not all coplanar.
    tolerance : float
        Largest distance (m) of any point outside the result; 0 keeps the
        full hull.

    Returns
    -------
    trimesh.Trimesh
        The simplified hull (m <= n vertices).
    """
    from scipy.spatial import ConvexHull, QhullError

    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pts = pts[ConvexHull(pts).vertices]
    if tolerance <= 0.0:
        return trimesh.convex.convex_hull(pts)
    keep = sorted({int(i) for ax in range(3) for i in (np.argmin(pts[:, ax]), np.argmax(pts[:, ax]))})
    while True:
        try:
            hull = ConvexHull(pts[keep])
        except QhullError:  # the seed is flat: widen it by the point farthest from it
            d = np.linalg.norm(pts - pts[keep].mean(axis=0), axis=1)
            d[keep] = -1.0
            keep.append(int(np.argmax(d)))
            continue
        outside = (pts @ hull.equations[:, :3].T + hull.equations[:, 3]).max(axis=1)
        far = int(np.argmax(outside))
        if outside[far] <= tolerance or len(keep) == len(pts):
            return trimesh.convex.convex_hull(pts[keep])
        keep.append(far)


def simplify_urdf_collisions(text: str, tolerance: float, out_dir: pathlib.Path) -> str:
    """URDF text whose collision meshes are replaced by simplified convex hulls.

    Bullet collides a dynamic body's mesh as the convex hull of its vertices
    anyway, so only the hull's detail is lost (at most ``tolerance``, see
    :func:`simplify_convex_hull`). Visual meshes are left alone.

    Parameters
    ----------
    text : str
        URDF document with absolute mesh file names (as
        :func:`extract_urdf_subtree` writes them).
    tolerance : float
        Metres, in the mesh files' own units before any ``scale``.
    out_dir : pathlib.Path
        Where the simplified OBJ files go.

    Returns
    -------
    str
        The new URDF document.
    """
    robot = ET.fromstring(text)
    done: Dict[str, str] = {}
    for col in robot.iter("collision"):
        for mesh in col.iter("mesh"):
            name = mesh.get("filename")
            if not name:
                continue
            if name not in done:
                loaded = trimesh.load(name, force="mesh", process=False)
                hull = simplify_convex_hull(loaded.vertices, tolerance)
                path = out_dir / f"hull_{len(done)}_{pathlib.Path(name).stem}.obj"
                _write_obj(path, hull)
                done[name] = str(path)
            mesh.set("filename", done[name])
    return ET.tostring(robot, encoding="unicode")


# ----------------------------------------------------------------------------
# Pose helpers (x, y, z, w quaternions)


def _quat_mul(a, b) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def _quat_conj(q) -> np.ndarray:
    return np.array([-q[0], -q[1], -q[2], q[3]])


def _compose(pa, qa, pb, qb) -> Tuple[np.ndarray, np.ndarray]:
    """Pose a * pose b."""
    return np.asarray(pa) + quat_to_matrix(qa) @ np.asarray(pb), _quat_mul(qa, qb)


def _invert(pos, q) -> Tuple[np.ndarray, np.ndarray]:
    qi = _quat_conj(q)
    return -(quat_to_matrix(qi) @ np.asarray(pos)), qi


def _angle_between(qa, qb) -> float:
    d = abs(float(np.dot(qa, qb)) / (np.linalg.norm(qa) * np.linalg.norm(qb)))
    return 2.0 * float(np.arccos(min(1.0, d)))


def _min_jerk(s):
    """Minimum-jerk progress in [0, 1] for normalised time ``s`` in [0, 1] (float or array)."""
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    # a standard normal 3-vector of norm 0 has probability 0, but stay finite
    return np.where(n > 1e-12, v / np.maximum(n, 1e-12), np.array([0.0, 0.0, 1.0]))


def _axis_angle_quat(axis, angle: float) -> np.ndarray:
    """(4,) x, y, z, w rotation by ``angle`` (rad) about unit ``axis`` (3,)."""
    h = 0.5 * float(angle)
    return np.concatenate([np.asarray(axis, dtype=float) * np.sin(h), [np.cos(h)]])


def robustness_draws(seed: int, count: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The random parts of the robustness tests of a trial with ``seed``.

    Parameters
    ----------
    seed : int
        ``GraspTrial.seed``.
    count : int
        Number of gravity directions (K).

    Returns
    -------
    directions : (count, 3) float
        Gravity directions, uniform on the unit sphere (normalised standard
        normal draws of ``np.random.default_rng(seed)``).
    shake_direction : (3,) float
        Unit axis of the shake's translation.
    shake_axis : (3,) float
        Unit axis of the shake's rotation.
    """
    rng = np.random.default_rng(seed)
    directions = _unit(rng.normal(size=(count, 3)))
    shake_direction, shake_axis = _unit(rng.normal(size=(2, 3)))
    return directions, shake_direction, shake_axis


# ----------------------------------------------------------------------------


class _Slot:
    """Body and constraint ids of one hand + object copy in a :class:`_World`."""

    __slots__ = ("index", "hand", "constraint", "obj")

    def __init__(self, index: int, hand: int, constraint: int):
        self.index = index
        self.hand = hand
        self.constraint = constraint
        self.obj = -1


class _World:
    """One PyBullet DIRECT client holding one or more hand + object slots.

    Every slot sits at the same coordinates (the asset frame is the world
    frame for all of them), so each copy computes with the same numbers as a
    world of its own. In an ``isolated`` world slot ``k`` is in collision group
    bit ``k`` with the same mask, so no pair of bodies from different slots
    ever reaches the narrowphase or the solver (PyBullet's default filter
    mode lets a pair collide when *either* group matches the other's mask, so
    every slot, 0 included, needs its own bit). A world of one slot is left at
    PyBullet's default filter.

    Parameters
    ----------
    hand_urdf : pathlib.Path
        The extracted hand subtree.
    emb : Embodiment
    log : logging.Logger
    tmp : pathlib.Path
        Folder for the temporary mesh files of object shapes.
    isolated : bool
        Give each slot its own collision group (needed for more than one slot).
    hull_tolerance : float
        Object pieces are simplified with :func:`simplify_convex_hull` at this
        tolerance (m); 0 keeps them exact.

    Raises
    ------
    SimulationError, ConfigError
        As :class:`FloatingGripperSim`.
    """

    def __init__(self, hand_urdf: pathlib.Path, emb: Embodiment, log: logging.Logger,
                 tmp: pathlib.Path, isolated: bool, hull_tolerance: float = 0.0):
        self.g, self.v, self.log, self.tmp = emb.gripper, emb.validation, log, tmp
        self.isolated = isolated
        self.hull_tolerance = hull_tolerance
        self.hand_urdf = hand_urdf
        self.cid = -1
        self.slots: List[_Slot] = []
        self.shapes: "OrderedDict[str, Tuple[int, np.ndarray, np.ndarray, np.ndarray]]" = OrderedDict()
        self.shape_cache_size = 16
        self.file_counter = 0
        self.asset: Optional[Asset] = None
        self.obj_rest: Tuple[np.ndarray, np.ndarray] = (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
        # finger couplings alive in this world, oldest first
        self._gears: List[int] = []
        try:
            self._connect()
        except Exception:
            self.close()
            raise

    def _connect(self) -> None:
        cid = p.connect(p.DIRECT)
        if cid < 0:
            raise SimulationError("cannot start a PyBullet DIRECT server")
        self.cid = cid
        p.resetSimulation(physicsClientId=cid)
        p.setTimeStep(self.v.time_step, physicsClientId=cid)
        # deterministicOverlappingPairs: re-creating bodies must not change the
        # pair order the solver sees. erp: the hand constraint (a non-contact
        # constraint) corrects this fraction of its error per step; at the
        # default 0.2 the hand trails its target by up to ~4 cm during the lift
        # and reaches the grasp pose only after closing has begun; at 0.8 the
        # lag is ~2 mm. Contact and friction ERP stay at their defaults.
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, erp=HAND_ERP, physicsClientId=cid)
        self.settings = WorldSettings(cid)
        self.settings.apply(_NO_GRAVITY, force=True)
        self.add_slot()

    # -- setup ---------------------------------------------------------------

    def add_slot(self) -> _Slot:
        """Load one more hand (and object, if one is set); returns its slot."""
        cid, k = self.cid, len(self.slots)
        if k >= (MAX_PARALLEL if self.isolated else 1):
            raise ConfigError(f"at most {MAX_PARALLEL if self.isolated else 1} trials per world")
        hand = p.loadURDF(str(self.hand_urdf), basePosition=PARK_POSITION, useFixedBase=False,
                          physicsClientId=cid)
        if hand < 0:
            raise SimulationError(f"PyBullet could not load the hand subtree {self.hand_urdf}")
        if k == 0:
            self._read_hand(hand)
        # Bullet multiplies the two bodies' friction values: the fingers get 1.0
        # so the contact coefficient is the object's, i.e. the protocol's value.
        for f in self.fingers:
            p.changeDynamics(hand, f, lateralFriction=1.0, physicsClientId=cid)
        constraint = p.createConstraint(
            hand, -1, -1, -1, p.JOINT_FIXED, [0.0, 0.0, 0.0],
            parentFramePosition=self.link_in_com[0].tolist(),
            childFramePosition=list(PARK_POSITION),
            parentFrameOrientation=self.link_in_com[1].tolist(),
            childFrameOrientation=[0.0, 0.0, 0.0, 1.0], physicsClientId=cid)
        p.changeConstraint(constraint, maxForce=HAND_CONSTRAINT_FORCE, physicsClientId=cid)
        slot = _Slot(k, hand, constraint)
        if self.isolated:
            for link in self.hand_links:
                p.setCollisionFilterGroupMask(hand, link, 1 << k, 1 << k, physicsClientId=cid)
        self.slots.append(slot)
        if self.asset is not None:
            self._create_object(slot)
        return slot

    def _read_hand(self, hand: int) -> None:
        cid = self.cid
        joints, links = {}, {}
        for j in range(p.getNumJoints(hand, physicsClientId=cid)):
            info = p.getJointInfo(hand, j, physicsClientId=cid)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j
        missing = [n for n in self.g.finger_joints if n not in joints]
        if missing:
            raise ConfigError(f"{self.hand_urdf}: finger joints {missing} not below {self.g.ee_link}")
        self.fingers = [joints[n] for n in self.g.finger_joints]
        self.hand_links = [-1] + sorted(links.values())
        # links that carry collision geometry, for the AABB of the whole hand
        self.collision_links = [l for l in self.hand_links
                                if p.getCollisionShapeData(hand, l, physicsClientId=cid)]
        dyn = p.getDynamicsInfo(hand, -1, physicsClientId=cid)
        # PyBullet base poses and constraint frames refer to the inertial frame,
        # grasps to the link frame: keep both transforms at hand
        self.link_in_com = _invert(np.asarray(dyn[3]), np.asarray(dyn[4]))
        self.com_in_link = (np.asarray(dyn[3], dtype=float), np.asarray(dyn[4], dtype=float))
        self.log.debug("floating hand %s loaded: fingers %s, links %s", self.g.ee_link,
                       self.fingers, self.hand_links)

    def set_object(self, asset: Asset) -> None:
        """Give every slot a body of ``asset`` (see :meth:`FloatingGripperSim.set_object`)."""
        if self.asset is not None and asset.asset_id == self.asset.asset_id and self.slots[0].obj >= 0:
            return
        if not asset.mass > 0.0 or not np.isfinite(asset.mass):
            raise AssetError(f"asset {asset.asset_id}: mass must be > 0, got {asset.mass}")
        self._shape_for(asset)
        for slot in self.slots:
            if slot.obj >= 0:
                p.removeBody(slot.obj, physicsClientId=self.cid)
                slot.obj = -1
        self.asset = None
        for slot in self.slots:
            self._create_object(slot, asset)
        self.asset = asset
        self.log.debug("object %s: %d convex parts, mass %.3f kg, %d slots", asset.asset_id,
                       len(asset.collision_parts), asset.mass, len(self.slots))

    def _create_object(self, slot: _Slot, asset: Optional[Asset] = None) -> None:
        asset = asset or self.asset
        cid = self.cid
        shape, com, moments, axes = self._shape_for(asset)
        body = p.createMultiBody(
            baseMass=float(asset.mass), baseCollisionShapeIndex=shape, baseVisualShapeIndex=-1,
            basePosition=[0.0, 0.0, 0.0], baseOrientation=[0.0, 0.0, 0.0, 1.0],
            baseInertialFramePosition=com.tolist(),
            baseInertialFrameOrientation=matrix_to_quat(axes).tolist(), physicsClientId=cid)
        if body < 0:
            raise SimulationError(f"PyBullet could not create the body of asset {asset.asset_id}")
        p.changeDynamics(body, -1, lateralFriction=self.v.lateral_friction,
                         localInertiaDiagonal=moments.tolist(), physicsClientId=cid)
        if self.isolated:
            p.setCollisionFilterGroupMask(body, -1, 1 << slot.index, 1 << slot.index, physicsClientId=cid)
        slot.obj = body
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        self.obj_rest = (np.asarray(pos), np.asarray(orn))

    def _shape_for(self, asset: Asset):
        key = asset.asset_id
        if key in self.shapes:
            self.shapes.move_to_end(key)
            return self.shapes[key]
        hulls = _convex_pieces(asset, self.log)
        files = []
        for hull in hulls:
            if self.hull_tolerance > 0.0:
                hull = simplify_convex_hull(hull.vertices, self.hull_tolerance)
            # Bullet caches meshes by file name for the life of the process,
            # so a name must never be reused for different geometry
            self.file_counter += 1
            path = self.tmp / f"part_{os.getpid()}_{id(self)}_{self.file_counter}.obj"
            _write_obj(path, hull)
            files.append(str(path))
        try:
            shape = p.createCollisionShapeArray(
                shapeTypes=[p.GEOM_MESH] * len(files), fileNames=files,
                meshScales=[[1.0, 1.0, 1.0]] * len(files), physicsClientId=self.cid)
        finally:
            for f in files:  # read by now; only the names must stay unique
                pathlib.Path(f).unlink(missing_ok=True)
        if shape < 0:
            raise SimulationError(f"PyBullet could not build collision shapes of asset {key}")
        moments, axes = convex_inertia(hulls, float(asset.mass), asset.center_of_mass)
        entry = (shape, np.asarray(asset.center_of_mass, dtype=float), moments, axes)
        self.shapes[key] = entry
        # evict least recently used shapes, never the one the current bodies use
        current = self.asset.asset_id if self.asset is not None else ""
        stale = [k for k in self.shapes if k not in (key, current)]
        for old_key in stale[:max(0, len(self.shapes) - self.shape_cache_size)]:
            p.removeCollisionShape(self.shapes.pop(old_key)[0], physicsClientId=self.cid)
        return entry

    # -- state access --------------------------------------------------------

    def hand_pose(self, s: _Slot) -> Tuple[np.ndarray, np.ndarray]:
        pos, orn = p.getBasePositionAndOrientation(s.hand, physicsClientId=self.cid)
        return _compose(pos, orn, *self.link_in_com)

    def obj_pose(self, s: _Slot) -> Tuple[np.ndarray, np.ndarray]:
        pos, orn = p.getBasePositionAndOrientation(s.obj, physicsClientId=self.cid)
        return np.asarray(pos), np.asarray(orn)

    def obj_in_hand(self, s: _Slot) -> np.ndarray:
        """(3,) object centre of mass in the hand's link frame."""
        return _compose(*_invert(*self.hand_pose(s)), self.obj_pose(s)[0], (0.0, 0.0, 0.0, 1.0))[0]

    def place_hand(self, s: _Slot, pos, quat, finger: float) -> None:
        """Teleport the hand (link frame at ``pos, quat``) at rest with open fingers."""
        cid = self.cid
        com_pos, com_orn = _compose(pos, quat, *self.com_in_link)
        p.resetBasePositionAndOrientation(s.hand, com_pos.tolist(), com_orn.tolist(), physicsClientId=cid)
        p.resetBaseVelocity(s.hand, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
        for f in self.fingers:
            p.resetJointState(s.hand, f, finger, 0.0, physicsClientId=cid)

    def move_target(self, s: _Slot, pos, quat) -> None:
        p.changeConstraint(s.constraint, jointChildPivot=list(pos), jointChildFrameOrientation=list(quat),
                           maxForce=HAND_CONSTRAINT_FORCE, physicsClientId=self.cid)

    def drive_fingers(self, s: _Slot, target: float, max_velocity: float,
                      force: Optional[float] = None) -> None:
        # the speed clamp is always given: PyBullet keeps an omitted one from the
        # previous command, which would make a trial depend on its predecessors
        force = self.g.finger_force if force is None else force
        for f in self.fingers:
            p.setJointMotorControl2(s.hand, f, p.POSITION_CONTROL, targetPosition=target,
                                    force=force, maxVelocity=max_velocity, physicsClientId=self.cid)

    def finger_positions(self, s: _Slot) -> List[float]:
        return [p.getJointState(s.hand, f, physicsClientId=self.cid)[0] for f in self.fingers]

    def finger_gap(self, s: _Slot) -> float:
        return float(sum(self.finger_positions(s)))

    def penetration(self, s: _Slot) -> float:
        """Deepest hand-object signed distance (m) at the current poses; 0 if apart."""
        pts = p.getClosestPoints(s.hand, s.obj, 0.0, physicsClientId=self.cid)
        return min((pt[8] for pt in pts), default=0.0)

    def touching_links(self, s: _Slot) -> List[int]:
        """Hand links within :data:`CONTACT_TOL` of the object."""
        return self.contact_state(s)[0]

    def contact_state(self, s: _Slot) -> Tuple[List[int], float]:
        """Hand links within :data:`CONTACT_TOL` of the object, and the deepest distance (m)."""
        pts = p.getClosestPoints(s.hand, s.obj, CONTACT_TOL, physicsClientId=self.cid)
        return sorted({pt[3] for pt in pts}), min((pt[8] for pt in pts), default=CONTACT_TOL)

    def hand_min_z(self, s: _Slot) -> float:
        return min(p.getAABB(s.hand, l, physicsClientId=self.cid)[0][2] for l in self.collision_links)

    def couple_fingers(self, s: _Slot, r: "RobustnessProtocol") -> None:
        """Tie every finger joint to the first one, at their current offset.

        PyBullet ignores the URDF mimic. Two independently force-limited
        fingers squeezing at the same force have no stiffness as a pair, so a
        load along the closing axis slides both (and the object) until one
        hits its open limit; the real hand's fingers share one drive.
        """
        cid = self.cid
        q = self.finger_positions(s)
        for f, qf in zip(self.fingers[1:], q[1:]):
            gear = p.createConstraint(s.hand, self.fingers[0], s.hand, f, p.JOINT_GEAR, [0.0, 1.0, 0.0],
                                      [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
            # the gear row keeps q0' = qf' (ratio -1 in Bullet's q0' + ratio qf' = 0)
            p.changeConstraint(gear, gearRatio=-1.0, erp=r.coupling_erp, relativePositionTarget=q[0] - qf,
                               maxForce=r.coupling_force, physicsClientId=cid)
            self._gears.append(gear)

    # -- resets --------------------------------------------------------------

    def reset(self, slots: Sequence[_Slot]) -> None:
        """Objects at rest at their asset pose, hands parked, no contact history, no gravity."""
        cid = self.cid
        # newest first: Bullet removes a constraint by swapping it with the last
        # one, so this keeps the order of the others (and with it the solver's)
        for gear in reversed(self._gears):
            p.removeConstraint(gear, physicsClientId=cid)
        self._gears.clear()
        self.settings.apply(_NO_GRAVITY, force=True)
        for s in slots:
            self.park(s)
        # with the hands parked far away the broadphase drops the pairs and with
        # them every cached contact (and its warm-start impulse) of earlier trials
        p.performCollisionDetection(physicsClientId=cid)

    def park(self, s: _Slot) -> None:
        """Hand far from every object, its object back at rest at the asset pose."""
        cid = self.cid
        self.place_hand(s, PARK_POSITION, (0.0, 0.0, 0.0, 1.0), self.v.finger_open)
        self.move_target(s, PARK_POSITION, (0.0, 0.0, 0.0, 1.0))
        p.resetBasePositionAndOrientation(s.obj, self.obj_rest[0].tolist(), self.obj_rest[1].tolist(),
                                          physicsClientId=cid)
        p.resetBaseVelocity(s.obj, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)

    def close(self) -> None:
        if self.cid >= 0:
            try:
                p.disconnect(physicsClientId=self.cid)
            except p.error:  # already gone with the process shutting down
                pass
            self.cid = -1


class FloatingGripperSim:
    """PyBullet DIRECT worlds holding the floating hand and the object.

    Parameters
    ----------
    emb : Embodiment
        Gripper geometry (URDF, ee_link, finger joints, approach axis, force)
        and the lift protocol.
    logger : logging.Logger, optional
        Defaults to this module's logger.
    parallel : int
        Trials :meth:`run_many` steps together in one world (1 to
        :data:`MAX_PARALLEL`).
    robustness_protocol : RobustnessProtocol, optional
        Numbers of the robustness re-tests; defaults to ``RobustnessProtocol()``.
    hull_tolerance : float
        If > 0, every hand and object collision hull is replaced by a subset of
        its vertices within this distance (m) of it (:func:`simplify_convex_hull`).
        Off by default: it is not outcome-neutral. Measured on 200 candidate
        grasps of pybullet_data's mug: at 1 mm the lift verdicts all agree but
        the robustness verdicts agree on only ~80% (against ~92% between two
        runs 1 um apart), for ~5% more trials/s.

    Raises
    ------
    SimulationError
        The physics server or the hand model could not be set up.
    ConfigError
        The embodiment URDF lacks the ee_link, a finger joint or a mesh, or
        ``parallel`` or ``hull_tolerance`` is out of range.

    Notes
    -----
    The hand is driven by a JOINT_FIXED constraint from the world to its base
    link whose child frame is updated every step (maximum force
    :data:`HAND_CONSTRAINT_FORCE`). The hand keeps its URDF mass and gravity
    acts on it; the constraint carries that load, so the object sees a hand that
    moves with a physical velocity (friction can lift it) yet is not pushed
    off its path. Both path segments (approach and lift) follow a
    minimum-jerk profile (peak 8.3 m/s^2 for the default lift): a linear ramp
    jumps to full speed within one step (~290 m/s^2 for the default lift),
    which tests impact rather than grasp stability.

    :meth:`run` uses a world with one hand and one object; :meth:`run_many`
    a second world, created on first use, with ``parallel`` of each, so
    batching never changes what :meth:`run` computes.
    """

    def __init__(self, emb: Embodiment, logger: Optional[logging.Logger] = None, parallel: int = 8,
                 robustness_protocol: Optional[RobustnessProtocol] = None, hull_tolerance: float = 0.0):
        if not (float(parallel) == int(parallel) and 1 <= parallel <= MAX_PARALLEL):
            raise ConfigError(f"parallel must be an integer in [1, {MAX_PARALLEL}], got {parallel}")
        self._emb = emb
        self._g = emb.gripper
        self._v = emb.validation
        self._r = robustness_protocol or RobustnessProtocol()
        self._log = logger or _LOG
        self._parallel = int(parallel)
        if not (np.isfinite(hull_tolerance) and hull_tolerance >= 0.0):
            raise ConfigError(f"hull_tolerance must be >= 0, got {hull_tolerance}")
        self._hull_tolerance = float(hull_tolerance)
        self._single: Optional[_World] = None
        self._batch: Optional[_World] = None
        self._asset: Optional[Asset] = None
        self._closed = False
        self._tmp = pathlib.Path(tempfile.mkdtemp(prefix="aa_floating_gripper_"))
        # the temp folder goes even if close() is never called
        self._rm_tmp = weakref.finalize(self, shutil.rmtree, str(self._tmp), True)
        try:
            urdf_path = resolve_data_uri(self._g.urdf)
            text = extract_urdf_subtree(urdf_path, self._g.ee_link)
            if hull_tolerance > 0.0:
                text = simplify_urdf_collisions(text, hull_tolerance, self._tmp)
            self._hand_urdf = self._tmp / f"{self._g.name}_{self._g.ee_link}.urdf"
            self._hand_urdf.write_text(text)
            self._single = self._new_world(isolated=False)
        except Exception:
            self.close()
            raise

    def _new_world(self, isolated: bool) -> _World:
        return _World(self._hand_urdf, self._emb, self._log, self._tmp, isolated, self._hull_tolerance)

    @property
    def parallel(self) -> int:
        """Trials :meth:`run_many` steps together."""
        return self._parallel

    @property
    def robustness_protocol(self) -> RobustnessProtocol:
        return self._r

    # -- setup ---------------------------------------------------------------

    def set_object(self, asset: Asset) -> None:
        """Build the body of ``asset`` (replacing the current object).

        Setting the same ``asset_id`` again is a no-op; collision shapes of
        recent assets are cached, so switching back is cheap.

        Parameters
        ----------
        asset : Asset
            Needs ``collision_parts`` (closed convex pieces, asset frame),
            ``mass`` > 0 and ``center_of_mass``.

        Raises
        ------
        AssetError
            No usable collision part or a non-positive mass.
        SimulationError
            PyBullet refused the shape or the body.
        """
        self._require_open()
        self._single.set_object(asset)
        self._asset = asset

    # -- the protocol --------------------------------------------------------

    def run(self, trial: GraspTrial, robustness: bool = True) -> TrialResult:
        """Run the lift protocol, then the robustness re-tests, for one grasp on the current object.

        Parameters
        ----------
        trial : GraspTrial
            ee_link pose in the asset frame (and the robustness seed).
        robustness : bool
            Re-test a grasp that passed the lift (see :class:`RobustnessProtocol`).

        Returns
        -------
        TrialResult

        Raises
        ------
        SimulationError
            No object set, or the simulator was closed.
        ConfigError
            Malformed pose (wrong length, non-finite, zero quaternion).
        """
        self._require_object("run")
        grasp_pos, quat = _check_pose(trial)
        w = self._single
        w.reset(w.slots[:1])
        results, _ = run_lockstep(w.settings, [self._trial(w, w.slots[0], trial, grasp_pos, quat, robustness)])
        return results[0]

    def run_many(self, trials: Sequence[GraspTrial], robustness: bool = True) -> List[TrialResult]:
        """:meth:`run` for each of ``trials``, ``parallel`` at a time in one world.

        Trials are taken in groups of ``parallel``; a group starts together and
        its members step in lock-step (the protocol's gravity schedule is the
        same for all), a member that is done is parked while the others
        continue. Each copy computes with the same coordinates as :meth:`run`,
        but Bullet sorts the constraints of the whole world by island with an
        unstable sort, so each copy's solver sees its rows in another order and
        rounds differently. Measured on 200 candidate grasps of pybullet_data's
        mug (``test_sim_batching.py``, slow): every lift verdict agrees with
        :meth:`run`, the robust verdict of ~90% (the 1 um floor is ~92%). It is
        not faster: a step costs what its contacts cost, about 200-400 us per
        held grasp, against ~2 us of fixed cost per ``stepSimulation`` call.
        With ``parallel=1`` the results are :meth:`run`'s, bit for bit.

        Parameters
        ----------
        trials : sequence of GraspTrial
            ``n`` grasps on the current object.
        robustness : bool
            As for :meth:`run`.

        Returns
        -------
        list of TrialResult
            ``n`` results, in the order of ``trials``.

        Raises
        ------
        SimulationError, ConfigError
            As :meth:`run`; every pose is checked before anything is simulated.
        """
        self._require_object("run_many")
        poses = [_check_pose(t) for t in trials]
        if not trials:
            return []
        if self._batch is None:
            self._batch = self._new_world(isolated=True)
        w = self._batch
        while len(w.slots) < min(self._parallel, len(trials)):
            w.add_slot()
        w.set_object(self._asset)
        out: List[TrialResult] = []
        for start in range(0, len(trials), self._parallel):
            group = range(start, min(start + self._parallel, len(trials)))
            slots = w.slots[:len(group)]
            w.reset(slots)
            jobs = [self._trial(w, s, trials[i], *poses[i], robustness) for s, i in zip(slots, group)]
            # a finished copy would go on being simulated (and held) for nothing
            results, _ = run_lockstep(w.settings, jobs, on_done=lambda j: w.park(slots[j]))
            out.extend(results)
        return out

    def _trial(self, w: _World, s: _Slot, trial: GraspTrial, grasp_pos: np.ndarray, quat: np.ndarray,
               robustness: bool) -> Generator[StepSettings, None, TrialResult]:
        """The protocol for one grasp in slot ``s``, as a lock-step job (see :mod:`.sim_batching`).

        Yields the :class:`StepSettings` each step needs after setting up the
        slot's controls for it; returns the :class:`TrialResult`.
        """
        v = self._v
        approach = quat_to_matrix(quat) @ np.asarray(self._g.approach_axis, dtype=float)
        pre_pos = grasp_pos - v.pregrasp_distance * approach
        steps = 0

        def fail(reason: str, lift: float = 0.0, slip: float = 0.0, width: Optional[float] = None):
            # before closing, the gap is that of the still open fingers
            if width is None:
                width = w.finger_gap(s)
            return TrialResult(False, reason, float(lift), float(slip), float(width), steps)

        # A grasp whose open hand already overlaps the object is infeasible as
        # posed; checking both ends of the approach catches a hand placed inside.
        for pose_pos in (grasp_pos, pre_pos):
            w.place_hand(s, pose_pos, quat, v.finger_open)
            depth = w.penetration(s)
            if depth < -PENETRATION_TOL:
                self._log.debug("penetration %.4f m at %s", depth, pose_pos)
                return fail("penetration_at_start")

        # approach, gravity off
        finger_speed = v.finger_open / (CLOSE_SPEED_FRACTION * v.close_steps * v.time_step)
        w.move_target(s, pre_pos, quat)
        w.drive_fingers(s, v.finger_open, finger_speed)
        obj_p0, obj_q0 = w.obj_pose(s)
        # the whole path at once: per-step numpy calls cost more than the maths
        quat_list = quat.tolist()
        progress = _min_jerk(np.arange(1, v.approach_steps + 1) / v.approach_steps)
        path = (pre_pos + progress[:, None] * (grasp_pos - pre_pos)).tolist()
        for k in range(1, v.approach_steps + 1):
            w.move_target(s, path[k - 1], quat_list)
            yield _NO_GRAVITY
            steps += 1
            if k % CHECK_EVERY == 0 or k == v.approach_steps:
                obj_p, obj_q = w.obj_pose(s)
                if (np.linalg.norm(obj_p - obj_p0) > APPROACH_MOVE_TOL
                        or _angle_between(obj_q, obj_q0) > APPROACH_TURN_TOL):
                    return fail("object_moved_on_approach")

        # close, gravity off
        w.drive_fingers(s, 0.0, finger_speed)
        for _ in range(v.close_steps):
            yield _NO_GRAVITY
            steps += 1
        width = w.finger_gap(s)
        touching = w.touching_links(s)
        if not any(f in touching for f in w.fingers):
            return fail("no_contact_after_close", width=width)
        obj_close, _ = w.obj_pose(s)
        rel_close = _invert(*w.hand_pose(s))
        in_hand_close = _compose(*rel_close, obj_close, (0.0, 0.0, 0.0, 1.0))[0]

        # hold, gravity on, fingers keep squeezing (the motor target stays closed)
        for _ in range(v.hold_steps):
            yield _GRAVITY_DOWN
            steps += 1

        # lift
        duration = v.lift_steps * v.time_step
        # a free object below the hand only falls further away from it if the
        # hand never decelerates harder than gravity pulls the object
        can_stop_early = _MIN_JERK_PEAK_ACC * v.lift_height / duration ** 2 < abs(GRAVITY)
        hand_start = w.hand_pose(s)[0]
        lift_dir = np.array([0.0, 0.0, 1.0])
        rise = v.lift_height * _min_jerk(np.arange(1, v.lift_steps + 1) / v.lift_steps)
        path = (grasp_pos + rise[:, None] * lift_dir).tolist()
        for k in range(1, v.lift_steps + 1):
            w.move_target(s, path[k - 1], quat_list)
            yield _GRAVITY_DOWN
            steps += 1
            if can_stop_early and k % CHECK_EVERY == 0 and k < v.lift_steps:
                if self._dropped_for_good(w, s, obj_close, hand_start):
                    break

        obj_end, _ = w.obj_pose(s)
        lift = float(obj_end[2] - obj_close[2])
        rel_end = _invert(*w.hand_pose(s))
        in_hand_end = _compose(*rel_end, obj_end, (0.0, 0.0, 0.0, 1.0))[0]
        slip = float(np.linalg.norm(in_hand_end - in_hand_close))
        if lift < v.pass_lift:
            reason = "slipped" if w.touching_links(s) else "dropped"
            return fail(reason, lift, slip, width)
        result = TrialResult(True, "", lift, slip, width, steps)
        if not robustness:
            return result
        extra = yield from self._robustness(w, s, trial, np.asarray(path[-1]), quat, finger_speed)
        return dataclasses.replace(result, **extra)

    def _robustness(self, w: _World, s: _Slot, trial: GraspTrial, hand_pos: np.ndarray, quat: np.ndarray,
                    finger_speed: float) -> Generator[StepSettings, None, dict]:
        """Robustness re-tests of a held grasp (module docstring, steps 8-11), as a lock-step job.

        ``hand_pos, quat`` is the hand's lifted target pose (where it stays).
        Returns the robustness fields of :class:`TrialResult` as a dict.
        """
        r = self._r
        directions, shake_dir, shake_axis = robustness_draws(trial.seed, r.gravity_directions)
        out = dict(gravity_tests_passed=0, gravity_tests_tried=0, max_gravity_slip=0.0,
                   disturbance_passed=False, max_disturbance_slip=0.0, robust=False,
                   robustness_failure="", robustness_steps=0)
        w.couple_fingers(s, r)
        ref = w.obj_in_hand(s)
        cid, obj = w.cid, s.obj
        mass = float(w.asset.mass)
        # Gravity is world-global but each trial has its own directions, so the
        # object's weight is an external force and the world has none (the
        # hand's own weight only ever loaded its position constraint).
        weightless = StepSettings((0.0, 0.0, 0.0), r.non_contact_iterations)
        upright = mass * np.array([0.0, 0.0, GRAVITY])
        load = {"now": upright}

        def held(n: int, target_load: np.ndarray, ramp: int, before_step, slip_key: str):
            """Hold ``n`` steps, the load going linearly from the current one to
            ``target_load`` (3,) N over the first ``ramp``; returns the failure
            reason ("" if held)."""
            frac = np.arange(1, n + 1)[:, None] / ramp
            forces = np.where(frac >= 1.0, target_load, load["now"] + frac * (target_load - load["now"])).tolist()
            load["now"] = target_load
            for k in range(1, n + 1):
                com = p.getBasePositionAndOrientation(obj, physicsClientId=cid)[0]
                p.applyExternalForce(obj, -1, forces[k - 1], com, p.WORLD_FRAME, physicsClientId=cid)
                if before_step is not None:
                    before_step(k)
                yield weightless
                out["robustness_steps"] += 1
                if k % CHECK_EVERY == 0 or k == n:
                    slip = float(np.linalg.norm(w.obj_in_hand(s) - ref))
                    out[slip_key] = max(out[slip_key], slip)
                    if slip > r.slip_tol:
                        links = w.touching_links(s)
                        return "slipped" if any(f in links for f in w.fingers) else "dropped"
            links, depth = w.contact_state(s)
            if not all(f in links for f in w.fingers):
                return "lost_contact"
            if depth < -r.penetration_tol:
                return "penetration"
            return ""

        # the load turns (and grows) over gravity_ramp_steps: a robot turning
        # the object takes time, and a step change tests impact, not holding
        for i, d in enumerate(directions):
            out["gravity_tests_tried"] += 1
            reason = yield from held(r.gravity_steps, mass * r.gravity_scale * abs(GRAVITY) * d,
                                     r.gravity_ramp_steps, None, "max_gravity_slip")
            if not reason and i == len(directions) - 1:
                # turning back upright belongs to the last direction's test
                reason = yield from held(r.gravity_ramp_steps, upright, r.gravity_ramp_steps, None,
                                         "max_gravity_slip")
            if reason:
                out["robustness_failure"] = f"gravity:{reason}"
                return out
            out["gravity_tests_passed"] += 1

        # shake about the grasp centre, then the weak grip, both under normal gravity
        rot = quat_to_matrix(quat)
        pivot = hand_pos + rot @ np.asarray(self._g.tcp_offset, dtype=float)
        arm = hand_pos - pivot

        def shake(k):
            a = _shake_profile(k / r.shake_steps)
            q_off = _axis_angle_quat(shake_axis, a * r.shake_rotation)
            pos = pivot + quat_to_matrix(q_off) @ arm + a * r.shake_translation * shake_dir
            w.move_target(s, pos, _quat_mul(q_off, quat))

        test = "shake"
        reason = yield from held(r.shake_steps, upright, 1, shake, "max_disturbance_slip")
        if not reason:
            w.move_target(s, hand_pos, quat)
            w.drive_fingers(s, 0.0, finger_speed, force=self._g.finger_force * r.grip_factor)
            test = "reduced_grip"
            reason = yield from held(r.grip_steps, upright, 1, None, "max_disturbance_slip")
        if reason:
            out["robustness_failure"] = f"{test}:{reason}"
            return out
        out["disturbance_passed"] = True
        out["robust"] = True
        return out

    def _dropped_for_good(self, w: _World, s: _Slot, obj_close: np.ndarray, hand_start: np.ndarray) -> bool:
        """True once the object can no longer reach ``pass_lift``.

        That is when it is entirely below the hand, falling relative to it, and
        already farther below its close-time height relative to the hand than
        ``lift_height - pass_lift``: nothing but gravity acts on it from then on.
        """
        cid = w.cid
        obj_aabb = p.getAABB(s.obj, -1, physicsClientId=cid)
        if obj_aabb[1][2] >= w.hand_min_z(s):
            return False
        obj_v = p.getBaseVelocity(s.obj, physicsClientId=cid)[0][2]
        hand_v = p.getBaseVelocity(s.hand, physicsClientId=cid)[0][2]
        if obj_v >= hand_v:
            return False
        obj_z = p.getBasePositionAndOrientation(s.obj, physicsClientId=cid)[0][2]
        hand_z = w.hand_pose(s)[0][2]
        sag = (obj_z - obj_close[2]) - (hand_z - hand_start[2])
        return sag < -(self._v.lift_height - self._v.pass_lift)

    # -- utilities -----------------------------------------------------------

    def steps_per_second(self, seconds: float = 1.0) -> float:
        """Raw ``stepSimulation`` rate (steps / s) of :meth:`run`'s world in its current state.

        The world state is saved before and restored after, so a following
        :meth:`run` is unaffected (it resets everything anyway).
        """
        self._require_open()
        cid = self._single.cid
        state = p.saveState(physicsClientId=cid)
        n, t0 = 0, time.perf_counter()
        try:
            while True:
                for _ in range(50):
                    p.stepSimulation(physicsClientId=cid)
                n += 50
                elapsed = time.perf_counter() - t0
                if elapsed >= seconds:
                    return n / elapsed
        finally:
            p.restoreState(stateId=state, physicsClientId=cid)
            p.removeState(state, physicsClientId=cid)

    def _require_open(self) -> None:
        if self._closed or self._single is None or self._single.cid < 0:
            raise SimulationError("FloatingGripperSim is closed")

    def _require_object(self, what: str) -> None:
        self._require_open()
        if self._asset is None:
            raise SimulationError(f"FloatingGripperSim.{what}: call set_object first")

    def close(self) -> None:
        """Disconnect the physics servers and delete the temporary files."""
        for w in (self._single, self._batch):
            if w is not None:
                w.close()
        self._closed = True
        self._rm_tmp()

    def __enter__(self) -> "FloatingGripperSim":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _check_pose(trial: GraspTrial) -> Tuple[np.ndarray, np.ndarray]:
    """(3,) position and (4,) unit quaternion of ``trial``; ConfigError if malformed."""
    grasp_pos = np.asarray(trial.position, dtype=float).reshape(-1)
    quat = np.asarray(trial.quat, dtype=float).reshape(-1)
    if grasp_pos.shape != (3,) or quat.shape != (4,) or not (
            np.all(np.isfinite(grasp_pos)) and np.all(np.isfinite(quat))) or np.linalg.norm(quat) < 1e-9:
        raise ConfigError(f"bad grasp pose: position {trial.position}, quat {trial.quat}")
    return grasp_pos, quat / np.linalg.norm(quat)
