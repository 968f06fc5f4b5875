"""A solid given as a union of closed convex pieces, queried in halfspace form.

Point-in-solid tests and ray exits are exact for the collision geometry the
physics engine uses, and vectorise over many points / rays at once.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, Tuple

import numpy as np

from .schema import MeshData


@dataclass(frozen=True)
class ConvexPiece:
    """Convex polytope ``{x : normals @ x <= offsets}``; ``normals`` (k, 3), ``offsets`` (k,)."""

    normals: np.ndarray
    offsets: np.ndarray


def piece_from_mesh(mesh: MeshData) -> ConvexPiece:
    v, f = mesh.vertices, mesh.faces
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    norm = np.linalg.norm(n, axis=1)
    keep = norm > 1e-14
    n = n[keep] / norm[keep, None]
    # Orient outward: the centroid must satisfy every halfspace.
    offsets = np.einsum("ij,ij->i", n, v[f[keep, 0]])
    centre = v.mean(axis=0)
    flip = (n @ centre - offsets) > 0
    n[flip] *= -1
    offsets[flip] *= -1
    return ConvexPiece(n, offsets)


class ConvexSolid:
    """Union of convex pieces (the asset's ``collision_parts``)."""

    def __init__(self, parts: Sequence[MeshData]):
        self.parts = tuple(parts)
        self.pieces = tuple(piece_from_mesh(p) for p in parts)

    def signed_depth(self, points: np.ndarray, piece: int) -> np.ndarray:
        """(n,) max plane violation of ``points`` (n, 3) for one piece: < 0 inside."""
        pc = self.pieces[piece]
        return (points @ pc.normals.T - pc.offsets).max(axis=1)

    def inside_other(self, points: np.ndarray, own: np.ndarray, tol: float) -> np.ndarray:
        """(n,) bool: point lies deeper than ``tol`` inside a piece other than ``own`` (n,)."""
        hidden = np.zeros(len(points), dtype=bool)
        for j in range(len(self.pieces)):
            depth = self.signed_depth(points, j)
            hidden |= (depth < -tol) & (own != j)
        return hidden

    def ray_exit(self, origins: np.ndarray, directions: np.ndarray,
                 max_t: float) -> Tuple[np.ndarray, np.ndarray]:
        """Distance along each ray at which it leaves the solid.

        Parameters
        ----------
        origins : (n, 3) float
            Ray starts, inside (or on the surface of) the solid.
        directions : (n, 3) float
            Unit directions.
        max_t : float
            Rays still inside beyond this are reported as ``inf``.

        Returns
        -------
        t_exit : (n,) float
            Exit distance (``inf`` when beyond ``max_t`` or never inside).
        exit_normals : (n, 3) float
            Outward normal of the face the ray leaves through.
        """
        n = len(origins)
        t_lo = np.empty((len(self.pieces), n))
        t_hi = np.empty((len(self.pieces), n))
        hi_normal = np.empty((len(self.pieces), n, 3))
        for j, pc in enumerate(self.pieces):
            denom = directions @ pc.normals.T            # (n, k)
            num = pc.offsets - origins @ pc.normals.T     # (n, k): >= 0 inside the plane
            with np.errstate(divide="ignore", invalid="ignore"):
                t = num / denom
            leaving = denom > 1e-12
            entering = denom < -1e-12
            t_up = np.where(leaving, t, np.inf)
            arg = np.argmin(t_up, axis=1)
            t_hi[j] = t_up[np.arange(n), arg]
            hi_normal[j] = pc.normals[arg]
            t_lo[j] = np.where(entering, t, -np.inf).max(axis=1)
            # Parallel to a plane and outside it: the ray never enters this piece.
            never = (~leaving & ~entering & (num < 0)).any(axis=1)
            t_lo[j, never] = np.inf
        # Walk the union of intervals from t = 0: jump to the furthest exit of
        # any interval that covers the current point until none does.
        cur = np.zeros(n)
        normal = np.zeros((n, 3))
        eps = 1e-6
        for _ in range(len(self.pieces)):
            covers = (t_lo <= cur + eps) & (t_hi > cur + eps) & (t_lo <= t_hi)
            if not covers.any():
                break
            cand = np.where(covers, t_hi, -np.inf)
            best = np.argmax(cand, axis=0)
            moved = covers.any(axis=0)
            cur = np.where(moved, cand[best, np.arange(n)], cur)
            normal[moved] = hi_normal[best[moved], np.arange(n)[moved]]
        inside_at_start = ((t_lo <= eps) & (t_hi > 0)).any(axis=0)
        t_exit = np.where(inside_at_start & (cur <= max_t), cur, np.inf)
        return t_exit, normal
