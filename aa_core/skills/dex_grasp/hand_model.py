"""What the hand skills keep per hand and per object: kinematics per thread, fixed frames, object fields.

:class:`~aa_core.hand.kinematics.HandKinematics` holds one pinocchio ``Data``
and is not thread-safe; the coordinator draws candidates from several request
threads and the optimizer node may serve several calls, so every thread gets
its own instance (:func:`kinematics`). The object's signed distance field
costs a second or two per asset; :class:`SdfCache` keeps the last few.
"""
from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Dict, Optional, Tuple

import numpy as np

from aa_core.hand.description import MultiFingerHand
from aa_core.hand.kinematics import HandKinematics
from aa_core.hand.sdf import ObjectSdf, SdfParams, object_sdf
from aa_core.schema import Asset

_LOCAL = threading.local()
_FIXED: Dict[tuple, "HandFrames"] = {}
_FIXED_LOCK = threading.Lock()


def _key(hand: MultiFingerHand) -> tuple:
    # the hand block may differ between embodiment overrides: everything kinematic is in the key
    return (hand.name, hand.urdf, hand.ee_link, hand.palm_link, hand.palm_normal, hand.joints, hand.spheres)


def kinematics(hand: MultiFingerHand) -> HandKinematics:
    """This thread's :class:`HandKinematics` of ``hand`` (built on first use)."""
    cache = getattr(_LOCAL, "kinematics", None)
    if cache is None:
        cache = _LOCAL.kinematics = {}
    key = _key(hand)
    if key not in cache:
        cache[key] = HandKinematics(hand)
    return cache[key]


class HandFrames:
    """Fixed facts of a hand derived once from its kinematics.

    Attributes
    ----------
    palm_in_wrist : (4, 4) float
        ``palm_link`` in the ``ee_link`` frame (both rigid with the root).
    approach : (3,) float
        The palm normal in the ``ee_link`` frame: the direction a grasp comes from.
    finger_chains : dict
        Finger -> indices of its spheres, palm outwards (by how many of the
        finger's joints lie between the sphere's link and the root, then file order).
    """

    def __init__(self, kin: HandKinematics):
        import pinocchio as pin

        hand, model = kin.hand, kin.model
        mid = 0.5 * (kin.lower + kin.upper)
        self.palm_in_wrist = kin.link_poses(np.eye(4), mid)[kin.link_names.index(hand.palm_link)]
        a = self.palm_in_wrist[:3, :3] @ np.asarray(hand.palm_normal, dtype=float)
        self.approach = a / np.linalg.norm(a)
        # the joints on a sphere's way to the root say its finger and how far out it sits
        # (a Jacobian test would miss spheres lying on a joint's axis)
        ancestors = []
        for s in hand.spheres:
            joint = model.frames[model.getFrameId(s.link, pin.FrameType.BODY)].parentJoint
            ancestors.append({model.names[j] for j in model.supports[joint]})
        self.finger_chains: Dict[str, Tuple[int, ...]] = {}
        for finger, joints in hand.fingers.items():
            depth = [len(set(joints) & up) for up in ancestors]
            members = [i for i, d in enumerate(depth) if d > 0]
            self.finger_chains[finger] = tuple(sorted(members, key=lambda i: (depth[i], i)))


def frames(hand: MultiFingerHand) -> HandFrames:
    """The :class:`HandFrames` of ``hand`` (computed once per process)."""
    key = _key(hand)
    with _FIXED_LOCK:
        if key not in _FIXED:
            _FIXED[key] = HandFrames(kinematics(hand))
        return _FIXED[key]


def approach_in(hand: MultiFingerHand, wrist) -> np.ndarray:
    """(3,) the palm normal of the hand at ``wrist`` (4, 4), in the wrist's frame of reference."""
    return np.asarray(wrist, dtype=float)[:3, :3] @ frames(hand).approach


class SdfCache:
    """The signed distance fields of the last ``size`` assets, by ``asset_id`` (thread-safe).

    Parameters
    ----------
    params : SdfParams
    size : int
    """

    def __init__(self, params: SdfParams, size: int = 4):
        self.params, self.size = params, size
        self._fields: "OrderedDict[str, ObjectSdf]" = OrderedDict()
        self._lock = threading.Lock()

    def get(self, asset: Asset) -> ObjectSdf:
        """``asset``'s field, built on first use.

        Raises
        ------
        AssetError
            No collision geometry, or a grid too large for the resolution.
        """
        with self._lock:
            hit: Optional[ObjectSdf] = self._fields.get(asset.asset_id)
            if hit is not None:
                self._fields.move_to_end(asset.asset_id)
                return hit
        # built outside the lock: another asset's field need not wait for this one
        field = object_sdf(asset, self.params)
        with self._lock:
            self._fields[asset.asset_id] = field
            while len(self._fields) > self.size:
                self._fields.popitem(last=False)
        return field
