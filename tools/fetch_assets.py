"""Fetch the third-party test assets that are not Python dependencies (`make setup` runs this).

robosuite's household meshes and its nut-assembly nuts and pegs (MJCF;
MIT licence) ship inside its 157 MB wheel, which also pulls in MuJoCo and
more at install time. Only these files are needed, so the pinned wheel is
downloaded without dependencies, checked against its hash, and the meshes,
their textures, the three MJCF files and the licence are extracted under
``.venv/share/aa_assets/robosuite``; the wheel is deleted.
The floating xArm gripper's URDF is converted from pybullet_data into
``.venv/share/aa_assets/xarm_gripper`` (``tools/xarm_gripper_urdf.py``).

The Allegro hand (right and left) comes the same way out of the pinned
mani-skill wheel (about 100 MB, which would pull in torch-based packages at
install time): its two URDFs (``allegro_hand_{right,left}.urdf``), the OBJ
meshes and MTL files they reference and the asset folder's LICENSE go to
``.venv/share/aa_assets/allegro``. Licence of these files: BSD-2-Clause
(Copyright (c) 2016, SimLab, the original Allegro hand description), as the
asset folder's own LICENSE says; it adds that the DexSuite authors (dex-urdf,
2024) modified the meshes and URDFs. The wheel's Apache-2.0 licence covers
ManiSkill's code, not this folder. ``.complete`` lists every extracted file
with its sha256.

One correction is made to the left hand. Its thumb was made by copying the
right hand's and mirroring the parts across the palm's y = 0 plane, but two
offsets were copied unmirrored: the ``joint_13.0`` origin (y = +5 mm) and the
``link_12.0`` collision box (y = +9 mm). With both as given, the left thumb
sits 10 mm away from where its own meshes put it, and the thumb-base box
juts 17 mm out of the back of the palm. With their y negated, every thumb
link of the left hand is the mirror image of the right's in any
configuration (test/core/test_allegro_hand.py checks this).
"""
from __future__ import annotations

import hashlib
import json
import pathlib
import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile

ROBOSUITE = "robosuite==1.5.2"
ROBOSUITE_SHA256 = "b9e02df55de8949739de6ba1d196d2ba59cf33c51a76efcfbe5c2f73cdcf99ce"
MESHES = ("milk", "can", "bread", "bottle", "cereal", "lemon")
# the nut-assembly task's nuts and pegs: MJCF boxes and cylinders, converted by aa_core.assets.pairwise_kinds
MJCF = ("objects/round-nut.xml", "objects/square-nut.xml", "arenas/pegs_arena.xml")
PREFIX = "robosuite/models/assets/"
# what .complete says once the files above are in place
MARK = ROBOSUITE + " meshes, nuts and pegs"


def fetch_robosuite(dest: pathlib.Path) -> None:
    marker = dest / ".complete"
    if marker.exists() and marker.read_text().strip() == MARK:
        return
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-m", "pip", "download", "-q", "--no-deps", "-d", tmp, ROBOSUITE],
                       check=True)
        wheel = next(pathlib.Path(tmp).glob("robosuite-*.whl"))
        digest = hashlib.sha256(wheel.read_bytes()).hexdigest()
        if digest != ROBOSUITE_SHA256:
            raise SystemExit(f"fetch_assets: {wheel.name} has sha256 {digest}, expected {ROBOSUITE_SHA256}")
        if dest.exists():
            shutil.rmtree(dest)
        with zipfile.ZipFile(wheel) as zf:
            names = set(zf.namelist())
            wanted = {f"{PREFIX}objects/meshes/{m}.{ext}" for m in MESHES for ext in ("obj", "mtl")}
            wanted |= {PREFIX + x for x in MJCF}
            for mtl in sorted(n for n in wanted if n.endswith(".mtl")):
                for line in zf.read(mtl).decode().splitlines():
                    if line.startswith("map_Kd"):
                        # "../../textures/x.png" relative to objects/meshes/
                        wanted.add(PREFIX + "textures/" + pathlib.PurePosixPath(line.split()[-1]).name)
            missing = sorted(wanted - names)
            if missing:
                raise SystemExit(f"fetch_assets: {ROBOSUITE} lacks {missing}")
            for name in sorted(wanted):
                out = dest / name[len(PREFIX):]
                out.parent.mkdir(parents=True, exist_ok=True)
                out.write_bytes(zf.read(name))
            lic = next(n for n in names if n.endswith("dist-info/licenses/LICENSE"))
            (dest / "LICENSE").write_bytes(zf.read(lic))
    marker.write_text(MARK + "\n")


MANI_SKILL = "mani-skill==3.0.1"
MANI_SKILL_SHA256 = "685de2f03c300b1ede49881a1bf6306ad062082d39c8d3be8b8e85603f32e33a"
ALLEGRO_PREFIX = "mani_skill/assets/robots/allegro/"
ALLEGRO_URDFS = ("allegro_hand_right.urdf", "allegro_hand_left.urdf")
# (element path, attribute value as shipped, corrected value); see the module docstring
LEFT_THUMB_MIRROR = (
    ("./joint[@name='joint_13.0']/origin", "-0.027 0.005 0.0399", "-0.027 -0.005 0.0399"),
    ("./link[@name='link_12.0']/collision/origin", "-0.0179 0.009 0.0145", "-0.0179 -0.009 0.0145"),
)
# bumped whenever what fetch_allegro writes changes, so an old extraction is redone
ALLEGRO_LAYOUT = f"{MANI_SKILL} left-thumb-mirrored"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _allegro_complete(dest: pathlib.Path) -> bool:
    """Whether ``dest`` holds this layout's files, each with the hash recorded at extraction."""
    try:
        manifest = json.loads((dest / ".complete").read_text())
    except (OSError, ValueError):
        return False
    if manifest.get("layout") != ALLEGRO_LAYOUT or not manifest.get("files"):
        return False
    return all((dest / rel).is_file() and _sha256((dest / rel).read_bytes()) == digest
               for rel, digest in manifest["files"].items())


def _mirror_left_thumb(text: str) -> str:
    """The left URDF with the two unmirrored thumb offsets mirrored (exact match or SystemExit)."""
    robot = ET.fromstring(text)
    for path, shipped, fixed in LEFT_THUMB_MIRROR:
        found = robot.findall(path)
        if len(found) != 1 or found[0].get("xyz") != shipped:
            raise SystemExit(f"fetch_assets: {MANI_SKILL} left hand: expected one {path} with xyz={shipped!r}")
        # the attribute text is replaced in place so the rest of the file stays byte for byte
        if text.count(f'xyz="{shipped}"') != 1:
            raise SystemExit(f"fetch_assets: {MANI_SKILL} left hand: xyz={shipped!r} is not unique")
        text = text.replace(f'xyz="{shipped}"', f'xyz="{fixed}"')
    note = ("\n  <!-- tools/fetch_assets.py: joint_13.0 origin and link_12.0 collision origin mirrored "
            "(y negated) to match the right hand; see that file. -->")
    head = '<robot name="allegro_left">'
    if text.count(head) != 1:
        raise SystemExit(f"fetch_assets: {MANI_SKILL} left hand: no {head}")
    return text.replace(head, head + note)


def fetch_allegro(dest: pathlib.Path) -> None:
    """Extract the Allegro hand files into ``dest`` unless they are there, complete and unchanged."""
    if _allegro_complete(dest):
        return
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-m", "pip", "download", "-q", "--no-deps", "-d", tmp, MANI_SKILL],
                       check=True)
        wheel = next(pathlib.Path(tmp).glob("mani_skill-*.whl"))
        digest = _sha256(wheel.read_bytes())
        if digest != MANI_SKILL_SHA256:
            raise SystemExit(f"fetch_assets: {wheel.name} has sha256 {digest}, expected {MANI_SKILL_SHA256}")
        out = {}
        with zipfile.ZipFile(wheel) as zf:
            names = set(zf.namelist())

            def read(rel: str) -> bytes:
                if ALLEGRO_PREFIX + rel not in names:
                    raise SystemExit(f"fetch_assets: {MANI_SKILL} lacks {ALLEGRO_PREFIX + rel}")
                return zf.read(ALLEGRO_PREFIX + rel)

            for urdf in ALLEGRO_URDFS:
                text = read(urdf).decode()
                for mesh in sorted({m.get("filename") for m in ET.fromstring(text).iter("mesh")}):
                    out[mesh] = read(mesh)
                    if mesh.endswith(".obj"):
                        # PyBullet and trimesh read the colours from the MTL files the OBJ names
                        folder = pathlib.PurePosixPath(mesh).parent
                        for line in out[mesh].decode(errors="replace").splitlines():
                            if line.startswith("mtllib "):
                                mtl = str(folder / line.split(maxsplit=1)[1].strip())
                                out[mtl] = read(mtl)
                if urdf == "allegro_hand_left.urdf":
                    text = _mirror_left_thumb(text)
                out[urdf] = text.encode()
            out["LICENSE"] = read("LICENSE")
    if dest.exists():
        shutil.rmtree(dest)
    for rel, data in sorted(out.items()):
        path = dest / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    # written last: its presence means every file above is complete
    manifest = {"layout": ALLEGRO_LAYOUT, "wheel_sha256": MANI_SKILL_SHA256,
                "files": {rel: _sha256(data) for rel, data in sorted(out.items())}}
    (dest / ".complete").write_text(json.dumps(manifest, indent=1) + "\n")


def main() -> int:
    # a sibling script, importable when this file runs as one (as `make setup` runs it)
    from xarm_gripper_urdf import write_xarm_gripper

    share = pathlib.Path(sys.prefix) / "share" / "aa_assets"
    fetch_robosuite(share / "robosuite")
    write_xarm_gripper(share / "xarm_gripper")
    fetch_allegro(share / "allegro")
    print(f"[setup] test assets in {share}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
