"""One robot URDF from an arm's URDF and an end effector's, joined at the flange.

An embodiment whose ``arm:`` block has a ``hand_mount`` (see
:class:`aa_core.embodiment.HandMount`) runs an arm and a hand that ship as
two files: pybullet_data's ``franka_panda/panda.urdf`` (arm and parallel
hand) and the fetched Allegro hand, say. :func:`compose_urdf` keeps the arm's
links from its root down to the mount's ``parent`` link (the flange), drops
whatever hangs below it (the Panda hand and fingers), and fixes the hand's
root to the flange so that the hand's mount ``link`` sits at the mount
transform. Links, joints, inertials, visuals and collisions are copied as
the two files give them, mesh filenames made absolute, with one exception:
a hand link without ``<inertial>`` (the Allegro's ``palm`` and ``wrist``
frames) gets a 1 g one, because PyBullet gives such a link 1 kg, which on the
arm would be 2 kg of payload that is not there.

:func:`robot_urdf` is the file an arm block runs: the composed one, written
once per content (the name carries a hash of the text, so the embodiment
file's mount, with any parameter overrides, is always what runs) into
``aa_assets://composed``, else under the system's temporary folder when the
venv is read-only.
"""
from __future__ import annotations

import hashlib
import os
import pathlib
import tempfile
import xml.etree.ElementTree as ET
from typing import Dict, List

import numpy as np
from scipy.spatial.transform import Rotation

from aa_core.arm.description import root_link
from aa_core.embodiment import ArmSetup, HandMount, resolve_data_uri
from aa_core.errors import ConfigError
from aa_core.physics.hand_world import extract_urdf_subtree
from aa_core.se3 import rpy_to_matrix, transform

# kg and kg m^2 of a hand link that the hand's URDF gives no inertial
MASSLESS_LINK_MASS = 1e-3
MASSLESS_LINK_INERTIA = 1e-9
MOUNT_JOINT = "hand_mount_joint"


def _origin_matrix(el) -> np.ndarray:
    """(4, 4) transform of a URDF ``<origin>`` element (identity when absent)."""
    if el is None:
        return np.eye(4)
    xyz = [float(v) for v in el.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in el.get("rpy", "0 0 0").split()]
    return transform(rpy_to_matrix(rpy), xyz)


def _fixed_chain(robot: ET.Element, root: str, link: str, where: str) -> np.ndarray:
    """(4, 4) pose of ``link`` in ``root``'s frame through fixed joints only."""
    parent_joint = {j.find("child").get("link"): j for j in robot.findall("joint")}
    t = np.eye(4)
    name = link
    while name != root:
        joint = parent_joint.get(name)
        if joint is None:
            raise ConfigError(f"{where}: link {link!r} is not below the root {root!r}")
        if joint.get("type") != "fixed":
            raise ConfigError(f"{where}: the mount link {link!r} moves with joint {joint.get('name')!r}; "
                              "a hand is mounted by a link rigid with its root")
        t = _origin_matrix(joint.find("origin")) @ t
        name = joint.find("parent").get("link")
    return t


def _prune_below(robot: ET.Element, link: str) -> None:
    """Remove every joint whose parent is ``link`` and everything below it."""
    children: Dict[str, List[ET.Element]] = {}
    for j in robot.findall("joint"):
        children.setdefault(j.find("parent").get("link"), []).append(j)
    links = {el.get("name"): el for el in robot.findall("link")}
    todo = list(children.get(link, ()))
    while todo:
        joint = todo.pop()
        child = joint.find("child").get("link")
        robot.remove(joint)
        if child in links:
            robot.remove(links[child])
        todo.extend(children.get(child, ()))


def compose_urdf(arm_urdf: pathlib.Path, mount: HandMount) -> str:
    """URDF text of the arm of ``arm_urdf`` with ``mount``'s hand on its ``parent`` link.

    Raises
    ------
    ConfigError
        Unreadable URDFs, a missing mesh, an unknown ``parent`` or ``link``,
        a mount link that moves with a joint, or link / joint names that the
        two files share.
    """
    arm_urdf = pathlib.Path(arm_urdf)
    hand_urdf = resolve_data_uri(mount.urdf)
    if not hand_urdf.is_file():
        raise ConfigError(f"hand URDF {mount.urdf!r} of arm.hand_mount not found ({hand_urdf}); "
                          "`make setup` fetches it")
    trees = []
    for path in (arm_urdf, hand_urdf):
        try:
            robot = ET.parse(path).getroot()
        except (OSError, ET.ParseError) as exc:
            raise ConfigError(f"cannot read URDF {path}: {exc}") from exc
        # the whole tree with absolute mesh paths, visuals kept (viewers draw the rollouts)
        trees.append((robot, ET.fromstring(extract_urdf_subtree(path, root_link(robot, str(path)),
                                                                keep_visual=True))))
    (arm_src, arm), (hand_src, hand) = trees
    if mount.parent not in {el.get("name") for el in arm.findall("link")}:
        raise ConfigError(f"{arm_urdf}: no link {mount.parent!r} (arm.hand_mount.parent)")
    hand_root = root_link(hand_src, str(hand_urdf))
    wrist_in_root = _fixed_chain(hand_src, hand_root, mount.link, f"{hand_urdf} (arm.hand_mount.link)")
    _prune_below(arm, mount.parent)

    for kind in ("link", "joint"):
        shared = sorted({el.get("name") for el in arm.findall(kind)} & {el.get("name") for el in hand.findall(kind)})
        if shared:
            raise ConfigError(f"{arm_urdf} and {hand_urdf} both have {kind}s {shared}")
    for link in hand.findall("link"):
        if link.find("inertial") is None:
            inertial = ET.SubElement(link, "inertial")
            ET.SubElement(inertial, "mass", value=repr(MASSLESS_LINK_MASS))
            ET.SubElement(inertial, "inertia", ixx=repr(MASSLESS_LINK_INERTIA), ixy="0", ixz="0",
                          iyy=repr(MASSLESS_LINK_INERTIA), iyz="0", izz=repr(MASSLESS_LINK_INERTIA))

    # the hand's root goes where the mount link, placed at the mount transform, puts it
    root_t = transform(rpy_to_matrix(mount.rpy), mount.xyz) @ np.linalg.inv(wrist_in_root)
    joint = ET.Element("joint", name=MOUNT_JOINT, type="fixed")
    ET.SubElement(joint, "parent", link=mount.parent)
    ET.SubElement(joint, "child", link=hand_root)
    # URDF rpy: fixed axes x, y, z, scipy's lowercase "xyz"
    ET.SubElement(joint, "origin", xyz=" ".join(repr(float(v)) for v in root_t[:3, 3]),
                  rpy=" ".join(repr(float(v)) for v in Rotation.from_matrix(root_t[:3, :3]).as_euler("xyz")))

    out = ET.Element("robot", name=f"{arm_src.get('name', 'arm')}_{hand_src.get('name', 'hand')}")
    materials: Dict[str, bytes] = {}
    for el in list(arm) + list(hand):
        if el.tag == "material":
            text, seen = ET.tostring(el), materials.get(el.get("name"))
            if seen is not None:
                if seen != text:
                    raise ConfigError(f"{arm_urdf} and {hand_urdf} define material {el.get('name')!r} differently")
                continue
            materials[el.get("name")] = text
        out.append(el)
    out.append(joint)
    ET.indent(out)
    return ET.tostring(out, encoding="unicode") + "\n"


def _cache_dir() -> pathlib.Path:
    folder = resolve_data_uri("aa_assets://composed")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if os.access(folder, os.W_OK):
            return folder
    except OSError:
        pass
    folder = pathlib.Path(tempfile.gettempdir()) / "aa_composed_urdf"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def robot_urdf(arm: ArmSetup) -> str:
    """Path or uri of the URDF the robot of ``arm`` runs: ``arm.urdf``, or the composed arm and hand.

    Raises
    ------
    ConfigError
        The arm's URDF is missing, or :func:`compose_urdf` refuses the pair.
    """
    if arm.hand_mount is None:
        return arm.urdf
    arm_path = resolve_data_uri(arm.urdf)
    if not arm_path.is_file():
        raise ConfigError(f"arm URDF {arm.urdf!r} not found ({arm_path})")
    text = compose_urdf(arm_path, arm.hand_mount)
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    name = ET.fromstring(text).get("name")
    path = _cache_dir() / f"{name}-{digest}.urdf"
    if not path.is_file():
        # workers compose at the same time: each writes its own file, the rename is atomic
        tmp = path.with_name(f".{path.name}.{os.getpid()}")
        tmp.write_text(text)
        os.replace(tmp, path)
    return str(path)
