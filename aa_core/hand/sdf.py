"""Signed distance field of an object's collision geometry on a regular grid, outside positive.

The field is built from the asset's convex collision pieces (what the
validator simulates), not from its render surface: every piece is closed and
convex by construction of the loader, whatever the source mesh was (open
shells, inner walls, flipped triangles), so the sign can be decided exactly
without ray parity or winding numbers.

- The unsigned distance at each grid node is the distance to the nearest
  triangle of any piece (open3d's ``RaycastingScene.compute_distance``, a BVH
  in C++: about a second for a mug-sized grid on two cores). Outside every
  piece that is the exact distance to their union.
- A node lies inside a piece when it is behind every face plane of it; its
  depth in that piece is the smallest distance to those planes (exact for a
  convex polytope). Inside the union the field is minus the largest such
  depth over the pieces holding the node. Where pieces overlap this
  underestimates the depth of the union, never the sign.

open3d's own ``compute_signed_distance`` decides the sign by counting ray
crossings, which is wrong wherever pieces overlap (a node inside two pieces
counts two exits) and needs watertight input, so it is not used.

Between nodes the field is trilinear; :meth:`ObjectSdf.evaluate` returns the
interpolant's exact gradient. Beyond the grid the field continues as the value
at the nearest grid point plus the distance to the grid box: continuous,
growing with the distance from the box, an upper bound of the true distance
(triangle inequality), and its gradient there points away from the box.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Sequence, Tuple

import numpy as np

from aa_core.embodiment import build_block
from aa_core.errors import AssetError, ConfigError
from aa_core.hand.kernels import sdf_evaluate
from aa_core.schema import Asset, MeshData

# grid nodes at most this many (a 5 mm grid of a 1 m object stays below it)
MAX_NODES = 12_000_000
# triangles with a smaller doubled area (m^2) have no usable plane
_DEGENERATE_AREA = 1e-14
# nodes handled per block in the plane test, to bound the (nodes, faces) temporary
_BLOCK = 65_536


@dataclass(frozen=True)
class SdfParams:
    """The ``sdf`` block of a hand skill: ``resolution`` m per voxel, ``padding_voxels`` around the bounds."""

    resolution: float
    padding_voxels: int

    @classmethod
    def from_block(cls, block: dict, where: str = "sdf") -> "SdfParams":
        params = build_block(cls, block, where)
        if not (math.isfinite(params.resolution) and params.resolution > 0):
            raise ConfigError(f"{where}.resolution: must be > 0, got {params.resolution}")
        if params.padding_voxels < 1:
            raise ConfigError(f"{where}.padding_voxels: must be >= 1, got {params.padding_voxels}")
        return params


@dataclass(frozen=True)
class ObjectSdf:
    """A sampled signed distance field.

    Attributes
    ----------
    origin : (3,) float
        World position of node ``[0, 0, 0]``.
    resolution : float
        Node spacing, m.
    values : (nx, ny, nz) float
        Signed distance at the nodes, m; node ``[i, j, k]`` sits at
        ``origin + resolution * (i, j, k)``.
    """

    origin: np.ndarray
    resolution: float
    values: np.ndarray

    @property
    def shape(self) -> Tuple[int, int, int]:
        return tuple(self.values.shape)

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float: the box the nodes span."""
        return np.stack([self.origin, self.origin + self.resolution * (np.array(self.shape) - 1)])

    @functools.cached_property
    def grid(self):
        """(flat values, origin, shape) as the compiled lookup takes them."""
        return (np.ascontiguousarray(self.values, dtype=float).reshape(-1),
                np.asarray(self.origin, dtype=float), np.array(self.shape, dtype=np.int64))

    def distance(self, points) -> np.ndarray:
        """(n,) signed distances at ``points`` (n, 3)."""
        return self.evaluate(points)[0]

    def evaluate(self, points) -> Tuple[np.ndarray, np.ndarray]:
        """Signed distance and its gradient at ``points``.

        Parameters
        ----------
        points : (n, 3) float

        Returns
        -------
        distance : (n,) float
        gradient : (n, 3) float
            The exact gradient of the trilinear interpolant inside the grid box
            (one-sided on cell faces, where the interpolant has a kink) and of
            its continuation outside it: the distance to the box is added and
            replaces the gradient along the clamped axes
            (:func:`aa_core.hand.kernels.sdf_evaluate`).
        """
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ConfigError(f"points must be (n, 3), got shape {p.shape}")
        flat, origin, shape = self.grid
        return sdf_evaluate(np.ascontiguousarray(p), flat, origin, float(self.resolution), shape)


def _convex_planes(part: MeshData) -> Tuple[np.ndarray, np.ndarray]:
    """Outward unit normals (f, 3) and offsets (f,) of a closed convex piece's faces."""
    v = np.asarray(part.vertices, dtype=float)
    tri = v[np.asarray(part.faces, dtype=np.int64)]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(normals, axis=1)
    keep = area2 > _DEGENERATE_AREA
    normals = normals[keep] / area2[keep, None]
    offsets = np.einsum("ij,ij->i", normals, tri[keep, 0])
    # the vertex centroid of a convex body lies inside it: flip any face the loader wound inwards
    inward = normals @ v.mean(axis=0) - offsets > 0
    normals[inward] *= -1.0
    offsets[inward] *= -1.0
    return normals, offsets


def _inside_depth(parts: Sequence[MeshData], nodes: np.ndarray) -> np.ndarray:
    """(n,) minus the largest depth of ``nodes`` in any piece holding them; +inf outside all pieces."""
    best = np.full(len(nodes), np.inf)
    for part in parts:
        normals, offsets = _convex_planes(part)
        lo, hi = part.vertices.min(axis=0), part.vertices.max(axis=0)
        # only nodes in the piece's box can be inside it
        cand = np.flatnonzero(np.all((nodes >= lo) & (nodes <= hi), axis=1))
        for start in range(0, len(cand), _BLOCK):
            idx = cand[start:start + _BLOCK]
            worst = (nodes[idx] @ normals.T - offsets).max(axis=1)
            inside = worst <= 0
            best[idx[inside]] = np.minimum(best[idx[inside]], worst[inside])
    return best


def sdf_from_parts(parts: Sequence[MeshData], params: SdfParams, where: str = "object") -> ObjectSdf:
    """The field of the union of closed convex pieces (see the module docstring).

    Parameters
    ----------
    parts : sequence of MeshData
        Closed convex triangle meshes in the object frame.
    params : SdfParams
    where : str
        Names the object in error messages.

    Raises
    ------
    AssetError
        No pieces, no triangles, or a grid beyond :data:`MAX_NODES`.
    """
    import open3d as o3d  # heavy import (and a system library): only where a field is built

    parts = [p for p in parts if len(p.faces)]
    if not parts:
        raise AssetError(f"{where}: no collision geometry to build a signed distance field from")
    verts = np.concatenate([p.vertices for p in parts]).astype(float)
    res, pad = params.resolution, params.padding_voxels
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    origin = lo - pad * res
    shape = np.ceil((hi - lo) / res).astype(int) + 2 * pad + 1
    if int(np.prod(shape)) > MAX_NODES:
        raise AssetError(f"{where}: a {res} m field over extent {np.round(hi - lo, 3).tolist()} needs "
                         f"{int(np.prod(shape))} nodes, more than {MAX_NODES}")
    axes = [origin[a] + res * np.arange(shape[a]) for a in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)

    scene = o3d.t.geometry.RaycastingScene()
    for p in parts:
        scene.add_triangles(o3d.core.Tensor(np.asarray(p.vertices, dtype=np.float32)),
                            o3d.core.Tensor(np.asarray(p.faces, dtype=np.uint32)))
    unsigned = scene.compute_distance(o3d.core.Tensor(nodes.astype(np.float32))).numpy().astype(float)
    depth = _inside_depth(parts, nodes)
    values = np.where(np.isfinite(depth), depth, unsigned)
    return ObjectSdf(origin=origin, resolution=float(res), values=values.reshape(tuple(shape)))


def object_sdf(asset: Asset, params: SdfParams) -> ObjectSdf:
    """The field of ``asset``'s collision pieces, in the asset frame."""
    return sdf_from_parts(asset.collision_parts, params, where=asset.uri or asset.name)
