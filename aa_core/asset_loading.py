"""Load a mesh file or a URDF into a normalised :class:`~aa_core.schema.Asset`.

Every asset is untrusted input: each problem found raises ``AssetError`` with a
message that names the file and the problem. Geometry stays in the asset's own
frame; normalisation is limited to units (metres) and to closed convex
collision pieces that the collision checker and the physics engine share.
"""
from __future__ import annotations

import hashlib
import logging
import pathlib
import xml.etree.ElementTree as ET
from typing import List, Optional, Tuple

import numpy as np
import trimesh

from .errors import AssetError
from .schema import Asset, MeshData
from .se3 import rpy_to_matrix, transform

MESH_SUFFIXES = {".obj", ".stl", ".ply", ".off", ".glb", ".gltf", ".dae"}
# Plausible object sizes for table-top manipulation: below this the file is
# almost surely not in metres (or degenerate), above it not a graspable object.
MIN_DIAGONAL = 0.003
MAX_DIAGONAL = 5.0
DEFAULT_DENSITY = 500.0  # kg/m^3, when the asset states no mass

_LOG = logging.getLogger(__name__)


def load_asset(uri: str, logger: Optional[logging.Logger] = None) -> Asset:
    """Load ``uri`` (a path or ``file://`` URI to a mesh or URDF).

    Returns
    -------
    asset : Asset
        Surface mesh, convex collision pieces, mass and centre of mass in the
        asset frame.

    Raises
    ------
    AssetError
        Missing, unreadable or unusable file.
    """
    log = logger or _LOG
    path = _uri_to_path(uri)
    if not path.exists():
        raise AssetError(f"asset file not found: {path}")
    if not path.is_file():
        raise AssetError(f"asset is not a regular file: {path}")
    suffix = path.suffix.lower()
    if suffix == ".urdf":
        asset = _load_urdf(path, log)
    elif suffix in MESH_SUFFIXES:
        asset = _load_mesh_file(path, log)
    else:
        raise AssetError(f"unsupported asset type {suffix!r} for {path}; "
                         f"expected .urdf or one of {sorted(MESH_SUFFIXES)}")
    _check_geometry(asset, path)
    return asset


def _uri_to_path(uri: str) -> pathlib.Path:
    if not uri:
        raise AssetError("empty asset URI")
    if uri.startswith("file://"):
        uri = uri[len("file://"):]
    elif "://" in uri:
        raise AssetError(f"unsupported URI scheme in {uri!r}; give a path or file:// URI")
    return pathlib.Path(uri).expanduser().resolve()


def _read_mesh(path: pathlib.Path) -> trimesh.Trimesh:
    if not path.is_file():
        raise AssetError(f"mesh file not found: {path}")
    try:
        # process=False keeps the file's vertices as written, so NaNs are seen
        # here rather than silently merged away.
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many unrelated types on bad files
        raise AssetError(f"cannot read mesh {path}: {type(exc).__name__}: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise AssetError(f"mesh {path} holds no triangles")
    if not np.all(np.isfinite(mesh.vertices)):
        bad = int(np.count_nonzero(~np.isfinite(mesh.vertices).all(axis=1)))
        raise AssetError(f"mesh {path} has {bad} vertices with NaN or infinite coordinates")
    # Formats like STL store each triangle's corners separately, and OBJ
    # repeats a corner per texture coordinate: merge by position alone so
    # connected bodies are found.
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    return mesh


def _convex_pieces(mesh: trimesh.Trimesh, where: str, warnings: List[str]) -> List[trimesh.Trimesh]:
    """Split into connected bodies and take each body's convex hull.

    The pieces of a collision mesh written for a physics engine are already
    convex; for anything else the hull is an approximation and we say so.
    """
    bodies = mesh.split(only_watertight=False, repair=False) if len(mesh.faces) > 1 else [mesh]
    pieces = []
    approximated = 0
    for body in bodies:
        if len(body.faces) < 4:
            continue
        centred = body.vertices - body.vertices.mean(axis=0)
        if np.linalg.svd(centred, compute_uv=False)[-1] <= 1e-9 * max(1.0, np.abs(centred).max()):
            warnings.append(f"{where}: skipped a flat piece")  # a lid or label modelled as a sheet
            continue
        try:
            hull = body.convex_hull
        except Exception as exc:  # qhull fails on flat or degenerate bodies
            warnings.append(f"{where}: skipped a degenerate piece ({type(exc).__name__})")
            continue
        if hull.volume <= 1e-12:
            warnings.append(f"{where}: skipped a flat piece")
            continue
        if body.is_watertight and abs(body.volume) < 0.9 * hull.volume:
            approximated += 1
        pieces.append(hull)
    if approximated:
        warnings.append(f"{where}: {approximated} concave piece(s) approximated by their convex hull")
    return pieces


def _mesh_data(mesh: trimesh.Trimesh) -> MeshData:
    return MeshData(np.asarray(mesh.vertices, dtype=np.float64),
                    np.asarray(mesh.faces, dtype=np.int64))


def _finish(path, name, fmt, surface, pieces, mass, com, scale, warnings, digest) -> Asset:
    if not pieces:
        raise AssetError(f"{path}: no closed collision geometry could be built")
    volumes = np.array([p.volume for p in pieces])
    if mass is None or mass <= 0:
        mass = float(DEFAULT_DENSITY * volumes.sum())
        warnings.append(f"no mass given: assumed density {DEFAULT_DENSITY:g} kg/m^3 -> {mass:.3f} kg")
    if com is None:
        centroids = np.array([p.center_mass for p in pieces])
        com = (centroids * volumes[:, None]).sum(axis=0) / volumes.sum()
    return Asset(
        asset_id=digest.hexdigest()[:16], uri=str(path), name=name, source_format=fmt,
        frame_id=f"asset/{name}", scale=float(scale), mass=float(mass),
        center_of_mass=tuple(float(c) for c in com), surface=_mesh_data(surface),
        collision_parts=tuple(_mesh_data(p) for p in pieces), warnings=tuple(warnings))


def _load_mesh_file(path: pathlib.Path, log: logging.Logger) -> Asset:
    digest = hashlib.sha256(path.read_bytes())
    mesh = _read_mesh(path)
    warnings: List[str] = []
    pieces = _convex_pieces(mesh, path.name, warnings)
    return _finish(path, path.stem, "mesh", mesh, pieces, None, None, 1.0, warnings, digest)


# --------------------------------------------------------------------------- URDF

def _origin(elem) -> np.ndarray:
    o = elem.find("origin") if elem is not None else None
    if o is None:
        return np.eye(4)
    xyz = [float(v) for v in o.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in o.get("rpy", "0 0 0").split()]
    return transform(rpy_to_matrix(rpy), xyz)


def _resolve_mesh_path(filename: str, urdf_path: pathlib.Path) -> pathlib.Path:
    if filename.startswith("package://"):
        # package://<pkg>/rel or package://rel: try the URDF folder and its parents,
        # the usual layouts of URDFs shipped outside a ROS workspace.
        rest = filename[len("package://"):]
        candidates = [rest, rest.split("/", 1)[-1]]
        for base in [urdf_path.parent, *urdf_path.parent.parents][:3]:
            for rel in candidates:
                p = (base / rel).resolve()
                if p.is_file():
                    return p
        return (urdf_path.parent / rest).resolve()
    if filename.startswith("file://"):
        filename = filename[len("file://"):]
    return (urdf_path.parent / filename).resolve()


def _geometry_mesh(geom, urdf_path: pathlib.Path, digest) -> Optional[trimesh.Trimesh]:
    if geom is None:
        return None
    m = geom.find("mesh")
    if m is not None:
        mesh_path = _resolve_mesh_path(m.get("filename", ""), urdf_path)
        if not mesh_path.is_file():
            raise AssetError(f"{urdf_path}: referenced mesh not found: {m.get('filename')} "
                             f"(looked at {mesh_path})")
        digest.update(mesh_path.read_bytes())
        mesh = _read_mesh(mesh_path).copy()
        scale = [float(v) for v in m.get("scale", "1 1 1").split()]
        if len(scale) == 1:
            scale = scale * 3
        mesh.apply_scale(scale)
        return mesh
    if geom.find("box") is not None:
        size = [float(v) for v in geom.find("box").get("size").split()]
        return trimesh.creation.box(extents=size)
    if geom.find("cylinder") is not None:
        c = geom.find("cylinder")
        return trimesh.creation.cylinder(radius=float(c.get("radius")), height=float(c.get("length")),
                                         sections=32)
    if geom.find("sphere") is not None:
        return trimesh.creation.icosphere(subdivisions=3, radius=float(geom.find("sphere").get("radius")))
    return None


def _link_frames(root: ET.Element, urdf_path: pathlib.Path) -> Tuple[dict, str]:
    """Link name -> (4, 4) pose in the root link frame, all joints at zero."""
    links = [l.get("name") for l in root.findall("link")]
    if not links:
        raise AssetError(f"{urdf_path}: URDF has no <link>")
    children = {}
    for j in root.findall("joint"):
        parent, child = j.find("parent"), j.find("child")
        if parent is None or child is None:
            raise AssetError(f"{urdf_path}: joint {j.get('name')!r} lacks parent or child")
        children.setdefault(parent.get("link"), []).append((child.get("link"), _origin(j)))
    child_names = {c for cs in children.values() for c, _ in cs}
    roots = [l for l in links if l not in child_names]
    if len(roots) != 1:
        raise AssetError(f"{urdf_path}: expected one root link, found {roots}")
    frames = {roots[0]: np.eye(4)}
    stack = [roots[0]]
    while stack:
        parent = stack.pop()
        for child, t in children.get(parent, []):
            frames[child] = frames[parent] @ t
            stack.append(child)
    return frames, roots[0]


def _load_urdf(path: pathlib.Path, log: logging.Logger) -> Asset:
    raw = path.read_bytes()
    digest = hashlib.sha256(raw)
    try:
        root = ET.fromstring(raw)
    except ET.ParseError as exc:
        raise AssetError(f"cannot parse URDF {path}: {exc}") from exc
    if root.tag != "robot":
        raise AssetError(f"{path}: root element is <{root.tag}>, expected <robot>")
    frames, _ = _link_frames(root, path)
    warnings: List[str] = []
    if root.findall("joint"):
        warnings.append("articulated URDF: geometry taken at the zero joint configuration")
    visuals, collisions = [], []
    mass, weighted_com = 0.0, np.zeros(3)
    for link in root.findall("link"):
        t_link = frames[link.get("name")]
        for tag, out in (("visual", visuals), ("collision", collisions)):
            for elem in link.findall(tag):
                mesh = _geometry_mesh(elem.find("geometry"), path, digest)
                if mesh is not None:
                    mesh.apply_transform(t_link @ _origin(elem))
                    out.append(mesh)
        inertial = link.find("inertial")
        if inertial is not None and inertial.find("mass") is not None:
            m = float(inertial.find("mass").get("value", "0"))
            mass += m
            weighted_com += m * (t_link @ _origin(inertial))[:3, 3]
    if not visuals and not collisions:
        raise AssetError(f"{path}: URDF holds no visual or collision geometry")
    surface = trimesh.util.concatenate(visuals or collisions)
    pieces = []
    for mesh in (collisions or visuals):
        pieces.extend(_convex_pieces(mesh, path.name, warnings))
    if not collisions:
        warnings.append("no <collision> geometry: convex pieces built from the visual meshes")
    com = weighted_com / mass if mass > 0 else None
    return _finish(path, root.get("name") or path.stem, "urdf", surface, pieces,
                   mass if mass > 0 else None, com, 1.0, warnings, digest)


def _check_geometry(asset: Asset, path: pathlib.Path) -> None:
    lo, hi = asset.bounds
    diag = float(np.linalg.norm(hi - lo))
    if diag < MIN_DIAGONAL:
        raise AssetError(f"{path}: object is {diag * 1000:.2f} mm across: degenerate, or not in metres")
    if diag > MAX_DIAGONAL:
        raise AssetError(f"{path}: object is {diag:.1f} m across (more than {MAX_DIAGONAL:g} m): "
                         "wrong units (millimetres?) or not a manipulable object")
