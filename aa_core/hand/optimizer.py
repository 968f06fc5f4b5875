"""Grasp optimization of one floating multi-finger hand against an object's signed distance field.

The variables are ``x = [t (3), w (3), q (m)]``: a translation of the wrist
from the proposal's wrist position, a rotation vector applied on the left of
the proposal's wrist rotation (``R = exp([w]x) R0``) and the joints. scipy's
L-BFGS-B minimizes, within the joint limits and a box around the start
(:data:`TRANSLATION_BOUND`, :data:`ROTATION_BOUND`),

    J = J_clear + J_target + J_contact + J_normal + J_opp + J_coll + J_self + J_prior + J_cat

each term multiplied by its weight in the stage (:data:`STAGE_WEIGHTS`):

- ``clear``: inactive spheres stay ``inactive_clearance`` outside the object,
  palm spheres ``palm_clearance`` (squared shortfall). Spheres on the link of
  an active sphere are exempt: they lie beside a contact by construction and
  ``coll`` still keeps them out.
- ``target``: each active sphere's centre onto its target point lifted by the
  radius and ``contact_gap`` along the target normal (plus
  :data:`PREGRASP_OFFSET` in the pregrasp stage), squared distance.
- ``contact``: each active sphere's surface ``contact_gap`` off the object
  surface as the field sees it, ``(sdf(c) - r - gap)^2``; off in the pregrasp
  stage. The gap is there because the simulated links are larger than their
  spheres (box corners, PyBullet's collision margin): a hand optimized into
  sphere contact arrives a few millimetres inside the object and shoves it;
  the validation's squeeze closes the gap.
- ``normal``: ``1 + m . n`` per active sphere, ``m`` its link's pad normal and
  ``n`` the target's outward surface normal: zero when the pad faces the surface.
- ``opp``: ``|mean thumb pad normal + mean finger pad normal|^2`` when both the
  thumb and a finger are active, else ``|mean pad normal|^2`` over two or more
  contacts: the contacts push against each other.
- ``coll``: squared penetration ``max(0, r - sdf(c))`` of every sphere.
- ``self``: squared overlap of sphere pairs on different fingers, counting
  ``self_collision_margin``.
- ``prior``: squared distance of the joints from a relaxed hand (:func:`relaxed_joints`).
- ``cat``: a caller's category term (see :data:`CategoryTerm`), zero by default.

Gradients are analytic: the field's gradient (:meth:`ObjectSdf.evaluate`)
chained through the hand's kinematic tree (the sphere Jacobians of
:meth:`HandKinematics.sphere_jacobian`, applied as a vector-Jacobian product).
Pad normals are differences of two points on the same link (the sphere centre
and a point one :data:`NORMAL_LEVER` along the pad normal), so their
derivatives are differences of point derivatives too. The rotation-vector
columns are mapped through the left Jacobian of SO(3) at ``w``. Only a
category term that returns no gradient is differenced (forward,
``finite_difference_step``). The objective and its gradient are one compiled
loop (:func:`aa_core.hand.kernels.objective`): as numpy array operations they
cost about 1 ms a call, mostly dispatch, and an optimization makes ~450 calls.

Distances are in metres and the weights are per square metre, sized so that
a centimetre of error costs about one unit: L-BFGS-B's ``ftol`` is relative to
``max(|J|, 1)``, so an objective of order 1e-4 would stop it early.
"""
from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import functools
import logging
import math
import time
from dataclasses import dataclass
from typing import Callable, Dict, Mapping, Optional, Sequence, Tuple

import numpy as np
from scipy.optimize import minimize

from aa_core.embodiment import build_block, check_bounds
from aa_core.errors import ConfigError
from aa_core.hand.description import CollisionSphere
from aa_core.hand.kernels import TERM_ORDER, exp_so3, objective
from aa_core.hand.kinematics import HandKinematics
from aa_core.hand.sdf import ObjectSdf

_LOG = logging.getLogger(__name__)

TERMS = TERM_ORDER
STAGES = ("pregrasp", "grasp", "squeeze")
# Starting values (the skill block names the stages, not their weights): contact, target and
# collision weights grow stage by stage, the pull towards the relaxed hand fades.
STAGE_WEIGHTS: Dict[str, Dict[str, float]] = {
    "pregrasp": {"clear": 1e4, "target": 1e4, "contact": 0.0, "normal": 0.5, "opp": 0.5,
                 "coll": 1e5, "self": 1e4, "prior": 0.05, "cat": 1.0},
    "grasp": {"clear": 1e4, "target": 3e4, "contact": 3e4, "normal": 1.0, "opp": 1.0,
              "coll": 3e5, "self": 3e4, "prior": 0.02, "cat": 1.0},
    "squeeze": {"clear": 1e4, "target": 1e5, "contact": 1e5, "normal": 2.0, "opp": 2.0,
                "coll": 1e6, "self": 1e5, "prior": 0.01, "cat": 1.0},
}
PREGRASP_OFFSET = 0.02     # m the pregrasp targets stand off the surface along its normal
TRANSLATION_BOUND = 0.05   # m per axis the wrist may move from the proposal
ROTATION_BOUND = math.pi / 3  # rad per rotation-vector component from the proposal's wrist
RELAXED_CURL = 0.15        # fraction of the flexion range in the relaxed hand
NORMAL_LEVER = 0.01        # m between a sphere centre and its pad-normal point
PALM_LABEL = "palm_support"
# The approach starts from an open hand backed off from the grasp: the optimizer's
# pregrasp stage is a step of the optimization (targets 2 cm off), not a pose
# the hand can come from (its tips may still touch). Each finger opens this far
# (rad, its largest joint) against its closing direction, and the wrist backs off
# along the palm normal by the first of these distances (m) at which every sphere
# clears the object by PREGRASP_CLEARANCE (m).
PREGRASP_OPEN = 0.35
PREGRASP_BACKOFFS = (0.01, 0.02, 0.03, 0.04)
PREGRASP_CLEARANCE = 0.002

# A category term: sphere centres (n, 3) -> (value, d value / d centres (n, 3) or None)
CategoryTerm = Callable[[np.ndarray], Tuple[float, Optional[np.ndarray]]]


@dataclass(frozen=True)
class OptimizerParams:
    """The ``optimization`` block of a hand skill (see ``config/embodiments/allegro_right.yaml``)."""

    stages: Tuple[str, ...]
    max_iterations: int
    ftol: float
    gtol: float
    finite_difference_step: float
    max_line_search_steps: int
    inactive_clearance: float
    palm_clearance: float
    self_collision_margin: float
    contact_gap: float

    @classmethod
    def from_block(cls, block: dict, where: str = "optimization") -> "OptimizerParams":
        params = build_block(cls, block, where)
        unknown = [s for s in params.stages if s not in STAGE_WEIGHTS]
        if not params.stages or unknown:
            raise ConfigError(f"{where}.stages: expected stages among {list(STAGES)}, got {list(params.stages)}")
        check_bounds(params, where, ("max_iterations", "ftol", "gtol", "finite_difference_step",
                                     "max_line_search_steps"), 0, strict=True)
        check_bounds(params, where, ("inactive_clearance", "palm_clearance", "self_collision_margin", "contact_gap"), 0)
        return params


@dataclass(frozen=True)
class ContactTarget:
    """Where a proposal wants ``sphere`` to touch: a surface ``point`` (3,) and its outward ``normal`` (3,)."""

    sphere: str
    point: Tuple[float, float, float]
    normal: Tuple[float, float, float]


@dataclass(frozen=True)
class HandProposal:
    """A start for the optimizer: ``wrist`` (4, 4) world pose, joints ``q`` (m,), contact ``targets``."""

    wrist: np.ndarray
    q: np.ndarray
    targets: Tuple[ContactTarget, ...]


@dataclass(frozen=True)
class Contact:
    """An active sphere after optimization: the surface ``point`` nearest it, the field's ``normal``, ``gap`` m."""

    sphere: str
    label: str
    link: str
    point: Tuple[float, float, float]
    normal: Tuple[float, float, float]
    gap: float


@dataclass(frozen=True)
class StageResult:
    """One L-BFGS-B run: the hand it ended at, its objective and unweighted terms, and why it stopped."""

    stage: str
    wrist: np.ndarray
    q: np.ndarray
    objective: float
    terms: Dict[str, float]
    iterations: int
    evaluations: int
    converged: bool
    message: str


@dataclass(frozen=True)
class HandGrasp:
    """The optimized hand.

    Attributes
    ----------
    wrist : (4, 4) float
        The ``ee_link`` pose at the last stage.
    q : (m,) float
        Joints at the last stage, in the hand's joint order.
    pregrasp_wrist, pregrasp_q
        Where the approach starts: the grasp's fingers opened by
        :data:`PREGRASP_OPEN` and its wrist backed off along the palm normal
        (:data:`PREGRASP_BACKOFFS`).
    contacts : tuple of Contact
        One per proposal target, in its order.
    terms : dict
        Unweighted term values at the end (:data:`TERMS`).
    stages : tuple of StageResult
    converged : bool
        The last stage met ``ftol`` or ``gtol`` within ``max_iterations``.
    max_penetration : float
        Deepest sphere, m (0 when none is inside the object).
    wall_time : float
        Seconds for all stages.
    pregrasp_clearance : float
        Smallest gap between a sphere and the object at the pregrasp, m
        (negative: the open hand cannot stand clear; NaN: not computed).
    """

    wrist: np.ndarray
    q: np.ndarray
    pregrasp_wrist: np.ndarray
    pregrasp_q: np.ndarray
    contacts: Tuple[Contact, ...]
    terms: Dict[str, float]
    stages: Tuple[StageResult, ...]
    converged: bool
    max_penetration: float
    wall_time: float
    pregrasp_clearance: float = float("nan")


def relaxed_joints(kin: HandKinematics) -> np.ndarray:
    """(m,) a relaxed hand: no abduction, each flexion joint :data:`RELAXED_CURL` of the way to its upper limit.

    The first joint of each finger but the thumb spreads it (abduction); every
    other joint flexes.
    """
    hand = kin.hand
    base = np.clip(0.0, kin.lower, kin.upper)
    flex = np.ones(kin.n_joints, dtype=bool)
    for finger, joints in hand.fingers.items():
        if finger != "thumb":
            flex[hand.joints.index(joints[0])] = False
    return np.where(flex, base + RELAXED_CURL * (kin.upper - base), base)


@functools.lru_cache(maxsize=1)
def _blas_thread_setters() -> tuple:
    """``openblas_set_num_threads_local`` of every OpenBLAS this process has loaded (read once: ~3 ms)."""
    setters = []
    try:
        with open("/proc/self/maps") as maps:
            paths = sorted({line.split()[-1] for line in maps if "openblas" in line.lower() and ".so" in line})
    except OSError:
        paths = []
    for path in paths:
        try:
            fn = ctypes.CDLL(path).openblas_set_num_threads_local
        except (OSError, AttributeError):
            continue
        fn.restype, fn.argtypes = ctypes.c_int, [ctypes.c_int]
        setters.append(fn)
    return tuple(setters)


@contextlib.contextmanager
def _one_blas_thread():
    """Run the block with one OpenBLAS thread in this thread (restored after).

    L-BFGS-B calls LAPACK on 2m x 2m matrices every iteration; OpenBLAS hands
    those to its thread pool, and on two cores the hand-off costs about 2.5 ms
    a call, three times the objective itself. ``openblas_set_num_threads_local``
    changes only the calling thread. Without /proc or such a library: no-op.
    """
    setters = _blas_thread_setters()
    previous = [fn(1) for fn in setters]
    try:
        yield
    finally:
        for fn, n in zip(setters, previous):
            fn(n)


def closing_direction(kin: HandKinematics, wrist: np.ndarray, q: np.ndarray,
                      contacts: Sequence[Contact]) -> np.ndarray:
    """(m,) the joint motion that pushes each contacting finger into the object, largest joint 1 per finger.

    A finger's direction is ``sum_c J_c^T (-n_c)`` over its contacts (``J_c``
    the sphere's joint Jacobian, ``n_c`` the outward normal); fingers without
    a contact get zeros.
    """
    _, jac = kin.sphere_jacobian(wrist, q)
    push = np.zeros(kin.n_joints)
    for c in contacts:
        i = kin.sphere_names.index(c.sphere)
        push += jac[i, :, 6:].T @ -np.asarray(c.normal, dtype=float)
    joints = kin.hand.joints
    out = np.zeros(kin.n_joints)
    for finger_joints in kin.hand.fingers.values():
        idx = [joints.index(j) for j in finger_joints]
        largest = np.abs(push[idx]).max()
        if largest > 1e-9:
            out[idx] = push[idx] / largest
    return out


def _finger_of_spheres(kin: HandKinematics) -> Tuple[Optional[str], ...]:
    """The finger whose joints move each sphere (None for spheres on the palm)."""
    _, jac = kin.sphere_jacobian(np.eye(4), 0.5 * (kin.lower + kin.upper))
    out = []
    for row in jac:
        moving = {j for j, col in zip(kin.hand.joints, row[:, 6:].T) if np.abs(col).max() > 0}
        out.append(next((f for f, js in kin.hand.fingers.items() if moving & set(js)), None))
    return tuple(out)


class HandOptimizer:
    """Optimizes grasps of one hand; build once per hand and reuse across objects and proposals.

    Parameters
    ----------
    kin : HandKinematics
    params : OptimizerParams
    weights : mapping, optional
        Stage -> term -> weight; :data:`STAGE_WEIGHTS` by default.
    logger : logging.Logger, optional

    Not thread-safe (it holds a :class:`HandKinematics`): one per thread.
    """

    def __init__(self, kin: HandKinematics, params: OptimizerParams,
                 weights: Mapping[str, Mapping[str, float]] = STAGE_WEIGHTS,
                 logger: Optional[logging.Logger] = None):
        self.kin, self.params, self.log = kin, params, logger or _LOG
        missing = [(s, t) for s in params.stages for t in TERMS if t not in weights.get(s, {})]
        if missing:
            raise ConfigError(f"weights: no weight for (stage, term) {missing}")
        self.weights = {s: dict(weights[s]) for s in params.stages}
        hand = kin.hand
        self._n = len(hand.spheres)
        self._index = {name: i for i, name in enumerate(kin.sphere_names)}
        self._links = tuple(s.link for s in hand.spheres)
        # one extra point per sphere along its link's pad normal: the kinematics then differentiates
        # pad normals as it does sphere centres
        pad = np.asarray(hand.pad_normal)
        levers = tuple(CollisionSphere(name=f"{s.name}#normal", link=s.link,
                                       center=tuple(np.asarray(s.center) + NORMAL_LEVER * pad),
                                       radius=s.radius, label=s.label) for s in hand.spheres)
        self._kin = HandKinematics(dataclasses.replace(hand, spheres=hand.spheres + levers))
        self._radii = kin.sphere_radii.copy()
        labels = np.array(kin.sphere_labels)
        self._clearance = np.where(labels == PALM_LABEL, params.palm_clearance, params.inactive_clearance)
        fingers = _finger_of_spheres(kin)
        self._thumb = np.array([f == "thumb" for f in fingers])
        a, b = np.triu_indices(self._n, 1)
        other = np.array([fingers[i] is not None and fingers[j] is not None and fingers[i] != fingers[j]
                          for i, j in zip(a, b)], dtype=bool)
        self._pairs = (a[other], b[other])

    # -- the objective ---------------------------------------------------------------------------

    def bounds(self) -> Tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of ``x``, both (6 + m,)."""
        lo = np.concatenate([np.full(3, -TRANSLATION_BOUND), np.full(3, -ROTATION_BOUND), self.kin.lower])
        hi = np.concatenate([np.full(3, TRANSLATION_BOUND), np.full(3, ROTATION_BOUND), self.kin.upper])
        return lo, hi

    def start(self, proposal: HandProposal) -> np.ndarray:
        """``x`` of the proposal itself (its joints clipped to the limits)."""
        q = np.clip(np.asarray(proposal.q, dtype=float), self.kin.lower, self.kin.upper)
        return np.concatenate([np.zeros(6), q])

    def wrist_of(self, proposal: HandProposal, x) -> np.ndarray:
        """(4, 4) wrist pose of ``x``."""
        x = np.asarray(x, dtype=float)
        w0 = np.asarray(proposal.wrist, dtype=float)
        out = np.eye(4)
        out[:3, :3] = exp_so3(x[3:6]) @ w0[:3, :3]
        out[:3, 3] = w0[:3, 3] + x[:3]
        return out

    def _targets(self, proposal: HandProposal):
        if not proposal.targets:
            raise ConfigError("proposal: needs at least one contact target")
        unknown = [t.sphere for t in proposal.targets if t.sphere not in self._index]
        if unknown:
            raise ConfigError(f"proposal: targets name unknown spheres {unknown}")
        idx = np.array([self._index[t.sphere] for t in proposal.targets])
        if len(set(idx.tolist())) != len(idx):
            raise ConfigError("proposal: a sphere is targeted twice")
        points = np.array([t.point for t in proposal.targets], dtype=float).reshape(-1, 3)
        normals = np.array([t.normal for t in proposal.targets], dtype=float).reshape(-1, 3)
        norm = np.linalg.norm(normals, axis=1)
        if not np.all(np.isfinite(points)) or not np.all(norm > 0):
            raise ConfigError("proposal: target points must be finite and normals non-zero")
        inactive = ~np.isin(np.array(self._links), [self._links[i] for i in idx])
        return idx, points, normals / norm[:, None], inactive

    def evaluate(self, sdf: ObjectSdf, proposal: HandProposal, x, stage: str = "grasp",
                 q_prior=None, category: Optional[CategoryTerm] = None,
                 ) -> Tuple[float, np.ndarray, Dict[str, float]]:
        """The stage's objective at ``x``, its gradient (6 + m,) and the unweighted terms."""
        return self._evaluate(sdf, proposal, np.asarray(x, dtype=float), self.weights[stage],
                              PREGRASP_OFFSET if stage == "pregrasp" else 0.0,
                              relaxed_joints(self.kin) if q_prior is None else np.asarray(q_prior, dtype=float),
                              category, self._targets(proposal))

    def _evaluate(self, sdf, proposal, x, weights, offset, q_prior, category, targets):
        n, p, tree = self._n, self.params, self._kin.tree
        idx, points, normals, inactive = targets
        w_extra = np.zeros((n, 3))
        cat_value, cat_grad_x = 0.0, None
        if category is not None:
            value, grad_c = category(self.kin.sphere_centers(self.wrist_of(proposal, x), x[6:]))
            cat_value = float(value)
            if grad_c is not None:
                w_extra = weights["cat"] * np.asarray(grad_c, dtype=float)
            else:
                cat_grad_x = self._category_fd(sdf, proposal, x, category, cat_value)
        flat, origin, shape = sdf.grid
        total, grad, values = objective(
            x, np.asarray(proposal.wrist, dtype=float), tree.ee_inv, tree.parents, tree.placements, tree.axes,
            tree.revolute, tree.joint_q, tree.sphere_joint, tree.sphere_local, self._radii, self._clearance,
            inactive, self._thumb, self._pairs[0], self._pairs[1], idx, points, normals,
            np.array([weights[t] for t in TERMS]), offset, p.contact_gap, p.self_collision_margin, NORMAL_LEVER,
            q_prior, flat, origin, float(sdf.resolution), shape, w_extra, cat_value)
        if cat_grad_x is not None:
            grad = grad + weights["cat"] * cat_grad_x
        return total, grad, dict(zip(TERMS, values.tolist()))

    def _category_fd(self, sdf, proposal, x, category, value) -> np.ndarray:
        """Forward differences of a category term that gives no gradient, in ``x`` coordinates."""
        h = self.params.finite_difference_step
        out = np.zeros_like(x)
        for k in range(len(x)):
            xk = x.copy()
            xk[k] += h
            out[k] = (category(self.kin.sphere_centers(self.wrist_of(proposal, xk), xk[6:]))[0] - value) / h
        return out

    # -- the stages ------------------------------------------------------------------------------

    def optimize(self, sdf: ObjectSdf, proposal: HandProposal, q_prior=None,
                 category: Optional[CategoryTerm] = None) -> HandGrasp:
        """Run the block's stages from ``proposal``, each from where the last ended.

        Non-convergence is reported (:attr:`HandGrasp.converged`, each stage's
        ``message``), not raised.

        Raises
        ------
        ConfigError
            A target names an unknown sphere, twice, or has a zero normal.
        """
        p = self.params
        targets = self._targets(proposal)
        prior = relaxed_joints(self.kin) if q_prior is None else np.asarray(q_prior, dtype=float)
        lo, hi = self.bounds()
        x = np.clip(self.start(proposal), lo, hi)
        started = time.perf_counter()
        stages = []
        for stage in p.stages:
            weights = self.weights[stage]
            offset = PREGRASP_OFFSET if stage == "pregrasp" else 0.0

            def fun(z, weights=weights, offset=offset):
                f, grad, _ = self._evaluate(sdf, proposal, z, weights, offset, prior, category, targets)
                return f, grad

            with _one_blas_thread():
                res = minimize(fun, x, jac=True, method="L-BFGS-B", bounds=list(zip(lo, hi)),
                               options={"maxiter": p.max_iterations, "ftol": p.ftol, "gtol": p.gtol,
                                        "eps": p.finite_difference_step, "maxls": p.max_line_search_steps})
            x = np.clip(res.x, lo, hi)
            f, _, terms = self._evaluate(sdf, proposal, x, weights, offset, prior, category, targets)
            message = res.message if isinstance(res.message, str) else res.message.decode()
            stages.append(StageResult(stage=stage, wrist=self.wrist_of(proposal, x), q=x[6:].copy(), objective=f,
                                      terms=terms, iterations=int(res.nit), evaluations=int(res.nfev),
                                      converged=bool(res.success), message=message))
            self.log.debug("hand %s stage %s: J=%.4g after %d iterations (%s)", self.kin.hand.name, stage, f,
                           res.nit, message)
        wall = time.perf_counter() - started

        wrist, q = stages[-1].wrist, stages[-1].q
        centers = self.kin.sphere_centers(wrist, q)
        d, g = sdf.evaluate(centers)
        idx = targets[0]
        unit = g[idx] / np.maximum(np.linalg.norm(g[idx], axis=1), 1e-12)[:, None]
        # the field's nearest surface point: back from the centre along the gradient by the distance
        surface = centers[idx] - d[idx, None] * unit
        hand = self.kin.hand
        contacts = tuple(Contact(sphere=hand.spheres[i].name, label=hand.spheres[i].label, link=hand.spheres[i].link,
                                 point=tuple(float(v) for v in s), normal=tuple(float(v) for v in nn),
                                 gap=float(d[i] - self._radii[i]))
                         for i, s, nn in zip(idx, surface, unit))
        pre_wrist, pre_q, clearance = self.pregrasp(sdf, wrist, q, contacts)
        return HandGrasp(wrist=wrist, q=q, pregrasp_wrist=pre_wrist, pregrasp_q=pre_q, contacts=contacts,
                         terms=stages[-1].terms, stages=tuple(stages), converged=stages[-1].converged,
                         max_penetration=float(max(0.0, np.max(self._radii - d))), wall_time=wall,
                         pregrasp_clearance=clearance)

    def pregrasp(self, sdf: ObjectSdf, wrist: np.ndarray, q: np.ndarray,
                 contacts: Sequence[Contact]) -> Tuple[np.ndarray, np.ndarray, float]:
        """(wrist, q, clearance) the approach to the grasp ``(wrist, q)`` starts from (see :class:`HandGrasp`)."""
        kin = self.kin
        q_open = np.clip(q - PREGRASP_OPEN * closing_direction(kin, wrist, q, contacts), kin.lower, kin.upper)
        palm = kin.link_poses(wrist, q)[kin.link_names.index(kin.hand.palm_link)]
        normal = palm[:3, :3] @ np.asarray(kin.hand.palm_normal, dtype=float)
        for backoff in PREGRASP_BACKOFFS:
            pre = np.array(wrist, dtype=float)
            pre[:3, 3] -= backoff * normal
            clearance = float(np.min(sdf.distance(kin.sphere_centers(pre, q_open)) - self._radii))
            if clearance >= PREGRASP_CLEARANCE:
                break
        return pre, q_open, clearance
