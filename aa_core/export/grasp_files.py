"""Grasp files in the layout of ACRONYM (HDF5) and GraspGen (JSON), one per (asset, skill, embodiment).

ACRONYM (NVlabs/acronym, ``acronym_tools.load_grasps`` / ``load_mesh``) reads ``grasps/transforms``
(N, 4, 4), ``grasps/qualities/flex/object_in_gripper`` (N,), ``object/file`` (relative to the mesh
root) and ``object/scale``; GraspGen's grasp JSON holds ``object.file``, ``object.scale``,
``grasps.transforms`` and the boolean mask ``grasps.object_in_gripper``. Those keys are written with
exactly these names; everything else is ours and says so by its name.

HDF5 layout (``<stem>.h5``)::

    grasps/transforms                         (N, 4, 4) float64, ee_link pose in the asset frame, m;
                                              (N, k, 4, 4) for a skill with k > 1 end effectors
    grasps/qualities/flex/object_in_gripper   (N,) uint8: 1 physics-validated, 0 not (rejected)
    grasps/qualities/aa/<metric>              (N,) float64: our validator's metrics (lift, slip ...),
                                              NaN where a candidate has none (never simulated)
    grasps/simulated                          (N,) uint8: 1 when a physics validator ran it
    grasps/retained                           (N,) uint8: 1 when it is in the bank (retained)
    grasps/failure_reasons                    (N,) str, "" when passed
    grasps/scores                             (N,) float64, the ranking quality (higher is better)
    grasps/candidate_ids, anchor_ids, affordances, sources   (N,) str
    grasps/stage                              (N,) uint8, ActionCandidate.STAGE_* (0 generated ... 4 retained)
    grasps/cluster_ids                        (N,) int32, -1 when not clustered
    grasps/widths                             (N, k) float64, opening width per end effector, m
    grasps/joint_names                        (J,) str, hand joints (multi-finger hands only, as the
                                              candidates' params.joint_names)
    grasps/joint_positions                    (N, J) float64 rad, NaN where a candidate has none
    grasps/contact_points                     (N, C, 3) float64 m, expected contacts, NaN padded
    grasps/contact_links, contact_spheres     (N, C) str, the hand link and collision sphere of each
                                              contact, "" padded (multi-finger hands only)
    grasps.attrs                              funnel counts of the banks, rejected_recorded, bank ids
    object/file                               str, a mesh trimesh loads, relative to the export root
    object/source_file                        str, the copied asset file (URDF, SDF or mesh)
    object/surface_file                       str, the asset's surface as OBJ
    object/scale                              float64 (1.0: the files are in metres)
    object/mass                               float64 kg, only when the asset states it
    object/com                                (3,) float64, centre of mass used in validation
    object/name, asset_id, asset_uri, frame_id   str
    gripper/type                              str, the embodiment name
    gripper/ee_link, tcp_offset (7,)          the bank's link and TCP (x y z qx qy qz qw)
    gripper/end_effector, kind, urdf, approach_axis, closing_axis, max_width, finger_joints
                                              what the embodiment file says of it, when it is here
                                              (a multi-finger hand: kind, urdf, palm_link,
                                              palm_normal, joints)

Conventions that differ from ACRONYM's:

- **Gripper frame.** ACRONYM's transforms are the pose of its Franka gripper's base frame, whose
  fingers close along x and approach along z (``acronym_tools.create_gripper_marker`` puts the
  fingertips at x = +/-4.1 cm, z up to 11.2 cm). Ours are the pose of the embodiment's ``ee_link``
  (``gripper/ee_link``), whose axes are ``gripper/approach_axis`` and ``gripper/closing_axis``: for
  the Panda, ``panda_hand`` with approach +z and closing +y, so ACRONYM's frame is ours turned
  90 deg about the approach axis. The grasp centre is ``gripper/tcp_offset`` in that frame.
- **Rejected candidates** include ones that never reached physics (collision or reach failures found
  by the geometry check): ``simulated`` = 0 tells them apart from physics failures. ACRONYM's
  negatives were all simulated. Candidates that passed physics but were dropped as near-duplicates
  while ranking are in neither the banks nor the rejected candidates, so N = retained + rejected
  can be less than ``funnel_generated``.
- **object/file** is the copied mesh for a mesh asset; for a URDF or SDF (which trimesh, and so
  ``load_mesh``, cannot read) it is the surface OBJ, and ``object/source_file`` the copied URDF/SDF.
- **Strings** are variable-length UTF-8; h5py 3 reads them as bytes (``.asstr()`` or ``.decode()``).
- **Qualities**: only ``object_in_gripper`` is ACRONYM's; its ``object_motion_during_*`` FleX
  measurements have no counterpart here, and ours are under ``qualities/aa``.

The GraspGen JSON (``<stem>.json``, single-end-effector skills only, GraspGen grasps one gripper)
holds ``object`` {file, scale}, ``grasps`` {transforms, object_in_gripper (bool), candidate_ids,
failure_reasons; for a multi-finger hand also joint_names, joint_positions (NaN as null),
contact_links, contact_spheres} and ``gripper`` {type, ee_link}.
"""
from __future__ import annotations

import json
import pathlib
from dataclasses import dataclass, fields
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from aa_core.errors import AnnotateError
from aa_core.export.annotation_json import json_safe
from aa_core.export.asset_files import AssetFiles, safe_name
from aa_core.schema import Asset, Bank, Candidate, Funnel, Pose
from aa_core.se3 import pose_matrix

# ACRONYM's success flag, under grasps/
SUCCESS = "qualities/flex/object_in_gripper"


@dataclass(frozen=True)
class GraspSet:
    """The candidates of one (asset, skill, embodiment): the banks' retained ones, then the rejected ones.

    Attributes
    ----------
    candidates : tuple of Candidate
        Retained (best first, bank by bank) then rejected, each once.
    retained : tuple of bool
        Per candidate: it came from a bank (not from the rejected candidates).
    funnel : Funnel
        Summed over the banks.
    rejected_recorded : bool
        The bag recorded rejected candidates; if False the file holds retained ones only.
    """

    asset_id: str
    asset_uri: str
    skill: str
    embodiment: str
    ee_link: str
    frame_id: str
    tcp_offset: Pose
    candidates: Tuple[Candidate, ...]
    retained: Tuple[bool, ...]
    funnel: Funnel
    rejected_recorded: bool
    bank_ids: Tuple[str, ...] = ()

    @property
    def stem(self) -> str:
        """File name stem, ACRONYM style (``<object>_<id>_...``): asset file stem and id, skill, embodiment."""
        name = pathlib.PurePath(self.asset_uri).stem or "asset"
        return "_".join(safe_name(s) for s in (name, self.asset_id[:8], self.skill, self.embodiment))


def grasp_sets(banks: Sequence[Bank], rejected: Sequence[Bank] = (), rejected_recorded: bool = False
               ) -> List[GraspSet]:
    """Group banks and rejected-candidate banks by (asset, skill, embodiment), in order of first appearance.

    Raises
    ------
    AnnotateError
        Two banks of one group give poses of different links or frames.
    """
    groups: Dict[tuple, dict] = {}
    for bank, kept in [(b, True) for b in banks] + [(b, False) for b in rejected]:
        g = groups.setdefault((bank.asset_id, bank.skill, bank.embodiment),
                              {"banks": [], "first": bank, "cands": {}, "retained": {}})
        if kept:
            g["banks"].append(bank)
        first = g["first"]
        # a rejected-candidate bank may leave the link unsaid; one that says it must agree
        if bank.ee_link and (bank.ee_link, bank.frame_id) != (first.ee_link, first.frame_id):
            raise AnnotateError(f"banks of {bank.asset_uri} / {bank.skill} / {bank.embodiment} give poses of "
                                f"different links or frames: {first.ee_link} in {first.frame_id} and "
                                f"{bank.ee_link} in {bank.frame_id}")
        for c in bank.candidates:
            if c.candidate_id not in g["cands"]:
                g["cands"][c.candidate_id] = c
                g["retained"][c.candidate_id] = kept
    out = []
    for (asset_id, skill, embodiment), g in groups.items():
        first = g["first"]
        funnel = Funnel(**{f.name: sum(getattr(b.funnel, f.name) for b in g["banks"]) for f in fields(Funnel)})
        ids = list(g["cands"])
        out.append(GraspSet(asset_id=asset_id, asset_uri=first.asset_uri, skill=skill, embodiment=embodiment,
                            ee_link=first.ee_link, frame_id=first.frame_id, tcp_offset=first.tcp_offset,
                            candidates=tuple(g["cands"][i] for i in ids),
                            retained=tuple(g["retained"][i] for i in ids), funnel=funnel,
                            rejected_recorded=rejected_recorded,
                            bank_ids=tuple(b.bank_id for b in g["banks"])))
    return out


def _end_effector_count(gs: GraspSet) -> int:
    counts = {len(c.params.ee_poses) for c in gs.candidates}
    if len(counts) > 1:
        raise AnnotateError(f"{gs.skill} candidates of {gs.asset_uri} hold {sorted(counts)} end-effector poses; "
                            "a grasp file needs the same number for every candidate")
    return counts.pop() if counts else 1


def grasp_arrays(gs: GraspSet) -> Dict[str, np.ndarray]:
    """The per-candidate arrays of a grasp file, keyed by their path under ``grasps/`` (module docstring)."""
    k = _end_effector_count(gs)
    cands = gs.candidates
    n = len(cands)
    transforms = np.array([[pose_matrix(p.position, p.quat) for p in c.params.ee_poses] for c in cands],
                          dtype=np.float64).reshape(n, k, 4, 4)
    widths = np.full((n, k), np.nan)
    for i, c in enumerate(cands):
        widths[i, :len(c.params.widths)] = c.params.widths[:k]
    out = {
        "transforms": transforms[:, 0] if k == 1 else transforms,
        SUCCESS: np.array([c.validation.passed for c in cands], dtype=np.uint8),
        "simulated": np.array([c.validation.simulated for c in cands], dtype=np.uint8),
        "retained": np.array(gs.retained, dtype=np.uint8),
        "failure_reasons": [c.validation.failure_reason for c in cands],
        "scores": np.array([c.score for c in cands], dtype=np.float64),
        "candidate_ids": [c.candidate_id for c in cands],
        "anchor_ids": [c.anchor_id for c in cands],
        "affordances": [c.affordance for c in cands],
        "sources": [c.diversity.source for c in cands],
        "stage": np.array([c.stage for c in cands], dtype=np.uint8),
        "cluster_ids": np.array([c.diversity.cluster_id for c in cands], dtype=np.int32),
        "widths": widths,
    }
    out.update(_hand_arrays(gs))
    names = list(dict.fromkeys(name for c in cands for name, _ in c.validation.metrics))
    for name in names:
        values = np.array([c.validation.metric(name) for c in cands], dtype=np.float64)
        out[f"qualities/aa/{name.replace('/', '_')}"] = values
    return out


def _hand_arrays(gs: GraspSet) -> Dict[str, object]:
    """Joint vectors and contacts with their links and spheres, when the candidates are a hand's."""
    cands = gs.candidates
    if not any(c.params.joint_names or c.params.contact_links for c in cands):
        return {}
    names = next((c.params.joint_names for c in cands if c.params.joint_names), ())
    if any(c.params.joint_names and c.params.joint_names != names for c in cands):
        raise AnnotateError(f"{gs.skill} candidates of {gs.asset_uri} name different joints; a grasp file "
                            "needs one joint order")
    n, width = len(cands), max(len(c.params.contacts) for c in cands)
    q = np.full((n, len(names)), np.nan)
    points = np.full((n, width, 3), np.nan)
    links = np.full((n, width), "", dtype=object)
    spheres = np.full((n, width), "", dtype=object)
    for i, c in enumerate(cands):
        p = c.params
        if p.joint_names:
            q[i] = p.joint_positions
        points[i, :len(p.contacts)] = p.contacts
        links[i, :len(p.contact_links)] = p.contact_links
        spheres[i, :len(p.contact_spheres)] = p.contact_spheres
    return {"joint_names": list(names), "joint_positions": q, "contact_points": points,
            "contact_links": links, "contact_spheres": spheres}


def _put(group, name: str, value) -> None:
    import h5py

    if isinstance(value, str):
        group.create_dataset(name, data=value, dtype=h5py.string_dtype())
    elif isinstance(value, list) and (not value or isinstance(value[0], str)):
        group.create_dataset(name, data=np.array(value, dtype=object), shape=(len(value),),
                             dtype=h5py.string_dtype())
    elif isinstance(value, np.ndarray) and value.dtype == object:
        group.create_dataset(name, data=value, shape=value.shape, dtype=h5py.string_dtype())
    else:
        group.create_dataset(name, data=np.asarray(value))


def write_acronym(path: pathlib.Path, gs: GraspSet, asset: Asset, files: AssetFiles, mass_known: bool,
                  gripper: Dict[str, object]) -> pathlib.Path:
    """Write ``gs`` as an ACRONYM-style HDF5 file (module docstring); returns ``path``.

    Parameters
    ----------
    path : pathlib.Path
        The ``.h5`` file to write (replaced if it exists).
    asset : Asset
        The asset the poses are in the frame of.
    files : AssetFiles
        Where its copy lies, relative to the export root (``object/file`` is ``files.mesh_file``).
    mass_known : bool
        The asset states its mass (else ``object/mass`` is left out: ours would be a density guess).
    gripper : dict
        Datasets under ``gripper/`` besides ``type`` (ee_link, tcp_offset, end_effector, approach_axis ...).
    """
    import h5py

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = grasp_arrays(gs)
    with h5py.File(path, "w") as f:
        g = f.create_group("grasps")
        for name, value in arrays.items():
            _put(g, name, value)
        for name in ("generated", "geometry_feasible", "ik_feasible", "physics_validated", "retained"):
            g.attrs[f"funnel_{name}"] = int(getattr(gs.funnel, name))
        g.attrs["rejected_recorded"] = bool(gs.rejected_recorded)
        g.attrs["bank_ids"] = list(gs.bank_ids)
        g.attrs["frame_id"] = gs.frame_id
        g.attrs["units"] = "m"
        o = f.create_group("object")
        for name, value in (("file", files.mesh_file), ("source_file", files.source_file),
                            ("surface_file", files.surface_file), ("name", asset.name),
                            ("asset_id", gs.asset_id), ("asset_uri", gs.asset_uri), ("frame_id", gs.frame_id)):
            _put(o, name, value)
        o.create_dataset("scale", data=float(asset.scale))
        if mass_known:
            o.create_dataset("mass", data=float(asset.mass))
        o.create_dataset("com", data=np.asarray(asset.center_of_mass, dtype=np.float64))
        gr = f.create_group("gripper")
        _put(gr, "type", gs.embodiment)
        for name, value in gripper.items():
            _put(gr, name, value)
    return path


def write_graspgen_json(path: pathlib.Path, gs: GraspSet, asset: Asset, files: AssetFiles) -> Optional[pathlib.Path]:
    """Write ``gs`` as a GraspGen grasp JSON; None (nothing written) for a multi-end-effector skill."""
    if _end_effector_count(gs) != 1:
        return None
    arrays = grasp_arrays(gs)
    doc = {
        "object": {"file": files.mesh_file, "scale": float(asset.scale)},
        "grasps": {"transforms": arrays["transforms"].tolist(),
                   "object_in_gripper": [bool(x) for x in arrays[SUCCESS]],
                   "candidate_ids": arrays["candidate_ids"], "failure_reasons": arrays["failure_reasons"]},
        "gripper": {"type": gs.embodiment, "ee_link": gs.ee_link},
    }
    if "joint_names" in arrays:
        doc["grasps"].update(joint_names=arrays["joint_names"],
                             joint_positions=json_safe(arrays["joint_positions"]),
                             contact_links=arrays["contact_links"].tolist(),
                             contact_spheres=arrays["contact_spheres"].tolist())
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc))
    return path
