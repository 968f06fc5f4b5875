"""Forward kinematics of a floating multi-finger hand and of its collision spheres (pinocchio).

A :class:`HandKinematics` is a fixed-base pinocchio model of the hand's URDF
(root link at the model origin) with the hand's pose given by its ``ee_link``
(the wrist) in the world. Every pose it takes or returns is a (4, 4)
homogeneous world transform; joint vectors are in ``MultiFingerHand.joints``
order.

:meth:`HandKinematics.sphere_jacobian` differentiates the sphere centres with
respect to the optimizer's variables ``x = [t, w, q]``: the wrist translation
``t``, a rotation-vector update ``w`` of the wrist orientation applied on the
left about the wrist origin (``R <- exp([w]x) R``, so the derivative is taken
at ``w = 0``) and the joints ``q``. The joint columns come from pinocchio's
joint Jacobians; no finite differences.

:attr:`HandKinematics.tree` is the same model as plain arrays (pinocchio's
joint placements and axes, each sphere's joint and offset) for the compiled
objective of :mod:`aa_core.hand.kernels`; the tests hold that to pinocchio.

A :class:`HandKinematics` holds one pinocchio ``Data``: it is not thread-safe;
use one instance per thread.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from aa_core.embodiment import resolve_data_uri
from aa_core.errors import ConfigError
from aa_core.hand.description import MultiFingerHand

# URDF limits and the embodiment file's must agree to this (rad): both are the same decimal text
LIMIT_TOL = 1e-9


def _skew(v: np.ndarray) -> np.ndarray:
    """(n, 3) -> (n, 3, 3) cross-product matrices."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


@dataclass(frozen=True)
class HandTree:
    """The hand's kinematic tree as arrays, joints in pinocchio's order (0 the fixed root, parents first).

    Attributes
    ----------
    parents : (J,) int
    placements : (J, 4, 4) float
        Each joint's frame in its parent's at zero motion.
    axes : (J, 3) float
        Unit axis in the joint's own frame.
    revolute : (J,) bool
        False: prismatic.
    joint_q : (J,) int
        Each joint's index in the caller's joint vector (hand.joints order).
    sphere_joint : (n,) int
        The joint each sphere moves with.
    sphere_local : (n, 3) float
        Each centre in its joint's frame.
    ee_inv : (4, 4) float
        The root in the ``ee_link`` frame: the root pose is ``wrist @ ee_inv``.
    """

    parents: np.ndarray
    placements: np.ndarray
    axes: np.ndarray
    revolute: np.ndarray
    joint_q: np.ndarray
    sphere_joint: np.ndarray
    sphere_local: np.ndarray
    ee_inv: np.ndarray


class HandKinematics:
    """Link and sphere kinematics of ``hand`` (see the module docstring).

    Attributes
    ----------
    hand : MultiFingerHand
    model : pinocchio.Model
    link_names : tuple of str
        Every URDF link, in the order of :meth:`link_poses`.
    sphere_names, sphere_labels : tuple of str
    sphere_radii : numpy.ndarray
        (n,) in the order of the hand's spheres.
    lower, upper : numpy.ndarray
        (m,) joint limits in joint order.
    tree : HandTree

    Raises
    ------
    ConfigError
        Missing or unreadable URDF; joints that differ from the URDF's movable
        joints or are not 1-dof; limits that differ from the URDF's; an
        ``ee_link`` that is not a link rigid with the root; a sphere on an
        unknown link.
    """

    def __init__(self, hand: MultiFingerHand):
        self.hand = hand
        urdf = resolve_data_uri(hand.urdf)
        if not urdf.is_file():
            raise ConfigError(f"hand URDF {hand.urdf!r} not found ({urdf}); `make setup` fetches it")
        try:
            model = pin.buildModelFromUrdf(str(urdf))
        except Exception as exc:  # pinocchio raises ValueError / RuntimeError with the parser's message
            raise ConfigError(f"cannot build a model from {urdf}: {exc}") from exc
        self.model, self._data = model, model.createData()
        self.urdf_path = urdf

        movable = list(model.names)[1:]
        if sorted(movable) != sorted(hand.joints):
            raise ConfigError(f"{urdf}: movable joints {sorted(movable)} differ from the hand's joints "
                              f"{sorted(hand.joints)}")
        jids = [model.getJointId(n) for n in hand.joints]
        for name, j in zip(hand.joints, jids):
            if model.joints[j].nq != 1 or model.joints[j].nv != 1:
                raise ConfigError(f"{urdf}: joint {name!r} is not a 1-dof joint")
        # a model vector is in pinocchio's tree order, a caller's in hand.joints order
        self._iq = np.array([model.joints[j].idx_q for j in jids])
        self._iv = np.array([model.joints[j].idx_v for j in jids])
        self.lower = np.asarray(model.lowerPositionLimit)[self._iq].copy()
        self.upper = np.asarray(model.upperPositionLimit)[self._iq].copy()
        for name, urdf_lim, file_lim in (("lower", self.lower, hand.joint_lower),
                                         ("upper", self.upper, hand.joint_upper)):
            off = [j for j, a, b in zip(hand.joints, urdf_lim, file_lim) if abs(a - b) > LIMIT_TOL]
            if off:
                raise ConfigError(f"hand {hand.name!r}: joint_{name} of {off} differ from the URDF's {urdf}")

        bodies = [i for i, f in enumerate(model.frames) if f.type == pin.FrameType.BODY]
        self.link_names = tuple(model.frames[i].name for i in bodies)
        self._link_frames = tuple(bodies)
        if hand.ee_link not in self.link_names:
            raise ConfigError(f"{urdf}: no link {hand.ee_link!r} (ee_link)")
        ee = model.frames[model.getFrameId(hand.ee_link, pin.FrameType.BODY)]
        if ee.parentJoint != 0:
            raise ConfigError(f"{urdf}: ee_link {hand.ee_link!r} moves with joint "
                              f"{model.names[ee.parentJoint]!r}; the hand pose needs a link rigid with the root")
        # ee_link in the root frame, fixed: the hand's root sits at wrist * inverse(this)
        self._ee_inv = ee.placement.inverse().homogeneous

        unknown = sorted({s.link for s in hand.spheres} - set(self.link_names))
        if unknown:
            raise ConfigError(f"hand {hand.name!r}: spheres on links {unknown} that {urdf} does not have")
        frames = [model.frames[model.getFrameId(s.link, pin.FrameType.BODY)] for s in hand.spheres]
        # each centre as a point of its parent joint's frame: link placement in the joint, then the offset
        self._sphere_joint = np.array([f.parentJoint for f in frames])
        self._sphere_local = np.array([f.placement.act(np.asarray(s.center, dtype=float))
                                       for f, s in zip(frames, hand.spheres)]).reshape(-1, 3)
        self.sphere_names = tuple(s.name for s in hand.spheres)
        self.sphere_labels = tuple(s.label for s in hand.spheres)
        self.sphere_radii = np.array([s.radius for s in hand.spheres])
        self._build_tree(jids)

    def _build_tree(self, jids) -> None:
        model = self.model
        n = model.njoints
        data = model.createData()
        pin.computeJointJacobians(model, data, pin.neutral(model))
        axes, revolute = np.zeros((n, 3)), np.zeros(n, dtype=np.bool_)
        for k in range(1, n):
            # the joint's motion subspace in its own frame: [v; omega] = [0; axis] or [axis; 0]
            s = np.asarray(pin.getJointJacobian(model, data, k, pin.ReferenceFrame.LOCAL))[:, model.joints[k].idx_v]
            revolute[k] = np.linalg.norm(s[3:]) > 0.5
            axes[k] = s[3:] if revolute[k] else s[:3]
        tree_q = np.zeros(n, dtype=np.int64)
        tree_q[jids] = np.arange(len(jids))
        self.tree = HandTree(parents=np.array(model.parents, dtype=np.int64),
                             placements=np.array([m.homogeneous for m in model.jointPlacements]),
                             axes=axes, revolute=revolute, joint_q=tree_q,
                             sphere_joint=self._sphere_joint.astype(np.int64),
                             sphere_local=np.ascontiguousarray(self._sphere_local), ee_inv=self._ee_inv.copy())

    @property
    def n_joints(self) -> int:
        return len(self._iq)

    def _q(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n_joints,) or not np.all(np.isfinite(q)):
            raise ConfigError(f"q must be {self.n_joints} finite joint values, got shape {q.shape}")
        qm = pin.neutral(self.model)
        qm[self._iq] = q
        return qm

    def _root(self, wrist) -> np.ndarray:
        w = np.asarray(wrist, dtype=float)
        if w.shape != (4, 4) or not np.all(np.isfinite(w)):
            raise ConfigError(f"wrist must be a finite (4, 4) transform, got shape {w.shape}")
        if np.abs(w[:3, :3] @ w[:3, :3].T - np.eye(3)).max() > 1e-6:
            raise ConfigError("wrist rotation is not orthonormal")
        return w @ self._ee_inv

    def _joint_placements(self):
        """(rotations (J, 3, 3), origins (J, 3)) of every joint frame in the root frame."""
        rot = np.array([m.rotation for m in self._data.oMi])
        pos = np.array([m.translation for m in self._data.oMi])
        return rot, pos

    def link_poses(self, wrist, q) -> np.ndarray:
        """(n_links, 4, 4) world poses of :attr:`link_names` for the hand at ``wrist`` with joints ``q``."""
        root = self._root(wrist)
        pin.framesForwardKinematics(self.model, self._data, self._q(q))
        return np.einsum("ij,njk->nik", root, np.array([self._data.oMf[i].homogeneous for i in self._link_frames]))

    def sphere_centers(self, wrist, q) -> np.ndarray:
        """(n, 3) world centres of the hand's spheres."""
        root = self._root(wrist)
        pin.forwardKinematics(self.model, self._data, self._q(q))
        rot, pos = self._joint_placements()
        j = self._sphere_joint
        local = np.einsum("nij,nj->ni", rot[j], self._sphere_local) + pos[j]
        return local @ root[:3, :3].T + root[:3, 3]

    def sphere_jacobian(self, wrist, q):
        """Sphere centres and their derivatives with respect to ``x = [t, w, q]``.

        Returns
        -------
        centers : (n, 3) float
            World centres, as :meth:`sphere_centers`.
        jacobian : (n, 3, 6 + m) float
            ``d centre / d x``: columns 0-2 the wrist translation, 3-5 the
            rotation-vector update of the wrist (about its origin, applied on
            the left), then one column per joint in joint order.
        """
        w = np.asarray(wrist, dtype=float)
        root = self._root(w)
        pin.computeJointJacobians(self.model, self._data, self._q(q))
        rot, pos = self._joint_placements()
        j = self._sphere_joint
        local = np.einsum("nij,nj->ni", rot[j], self._sphere_local) + pos[j]
        centers = local @ root[:3, :3].T + root[:3, 3]

        # joint Jacobians in the root frame at each joint origin; the root (joint 0) does not move
        nv = self.model.nv
        jac_joint = np.zeros((self.model.njoints, 6, nv))
        for k in range(1, self.model.njoints):
            jac_joint[k] = pin.getJointJacobian(self.model, self._data, k, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        # a point c on joint k's body moves as v_k + omega_k x (c - o_k)
        lin, ang = jac_joint[j, :3], jac_joint[j, 3:]
        jac_q = lin - _skew(local - pos[j]) @ ang
        jac_q = np.einsum("ij,njk->nik", root[:3, :3], jac_q[:, :, self._iv])

        n = len(centers)
        jac = np.zeros((n, 3, 6 + self.n_joints))
        jac[:, :, :3] = np.eye(3)
        # exp([w]x) rotates every point about the wrist origin: d c / d w = -[c - t]x
        jac[:, :, 3:6] = -_skew(centers - w[:3, 3])
        jac[:, :, 6:] = jac_q
        return centers, jac
