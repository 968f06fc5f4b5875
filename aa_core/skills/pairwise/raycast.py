"""Ray casting and point containment against an asset's closed convex pieces, in pure numpy.

Each piece of ``Asset.collision_parts`` is held as half-spaces ``{x : normals @ x <= offsets}``
(its hull's facet planes, outward normals). A ray ``o + t d`` meets a piece on the interval
``[t_enter, t_exit]`` (slab method): ``t_enter`` is the largest ``(offset - n.o) / (n.d)`` over
the planes it crosses inwards (``n.d < 0``), ``t_exit`` the smallest over the planes it crosses
outwards (``n.d > 0``); it hits when ``t_enter <= t_exit`` and ``t_exit >= 0``. Rays are first
culled against each piece's bounding box, and the ray-by-plane arrays are built in chunks so
memory stays bounded (~50k rays against 100 pieces take well under a second).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from aa_core.errors import AssetError
from aa_core.schema import Asset, MeshData

# A point within this distance outside a plane counts as on it: pieces that share a face
# (wedges around a hole) must not leak rays through their common seam.
_PLANE_SLACK = 1e-9
# |n.d| below this: the ray runs parallel to the plane.
_PARALLEL = 1e-12
# Largest ray-by-plane array built at once (float64 elements).
_CHUNK_ELEMENTS = 1 << 21


@dataclass(frozen=True)
class Polytope:
    """One convex piece as half-spaces.

    Attributes
    ----------
    normals : (p, 3) float
        Unit outward facet normals.
    offsets : (p,) float
        Plane offsets (m): the piece is ``normals @ x <= offsets``.
    lo, hi : (3,) float
        Axis-aligned bounds of the piece's vertices (m).
    vertices : (v, 3) float
        The hull's vertices (m).
    """

    normals: np.ndarray
    offsets: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    vertices: np.ndarray


def polytope(vertices: np.ndarray, name: str = "piece") -> Polytope:
    """Half-space form of the convex hull of ``vertices`` (n, 3) float (m).

    Coplanar facets of the hull's triangulation are merged into one plane, since every
    query is linear in the plane count.

    Raises
    ------
    AssetError
        ``name`` has fewer than 4 points or spans no volume.
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4 or not np.isfinite(v).all():
        raise AssetError(f"{name}: a convex piece needs at least 4 finite 3-D vertices, got shape {v.shape}")
    try:
        hull = ConvexHull(v)
    except QhullError as exc:
        raise AssetError(f"{name}: its vertices span no volume ({str(exc).splitlines()[0]})") from None
    eq = hull.equations                                     # (f, 4): n.x + c <= 0 inside
    key = np.round(eq * 1e9).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    eq = eq[np.sort(first)]
    hv = v[hull.vertices]
    return Polytope(eq[:, :3].copy(), -eq[:, 3].copy(), hv.min(axis=0), hv.max(axis=0), hv)


class RayCaster:
    """Rays and points against the union of convex pieces (an asset's ``collision_parts``).

    Parameters
    ----------
    parts : sequence of MeshData
        Closed convex pieces (their hull is taken; the faces are not used), metres.
    name : str
        Names the input in errors.
    """

    def __init__(self, parts: Sequence[MeshData], name: str = "asset"):
        if len(parts) == 0:
            raise AssetError(f"{name}: no collision pieces to cast rays against")
        self.pieces: Tuple[Polytope, ...] = tuple(
            polytope(p.vertices, f"{name} collision piece {i}") for i, p in enumerate(parts))
        self.lo = np.array([p.lo for p in self.pieces])     # (k, 3)
        self.hi = np.array([p.hi for p in self.pieces])
        self.centres = 0.5 * (self.lo + self.hi)
        self.radii = np.array([np.linalg.norm(p.vertices - c, axis=1).max() for p, c in zip(self.pieces, self.centres)])
        self.radii = self.radii + 1e-7
        self._c2 = np.einsum("ij,ij->i", self.centres, self.centres)[None, :]
        self.vertices = np.concatenate([p.vertices for p in self.pieces])
        self.piece_of_vertex = np.repeat(np.arange(len(self.pieces)), [len(p.vertices) for p in self.pieces])

    @classmethod
    def from_asset(cls, asset: Asset) -> "RayCaster":
        return cls(asset.collision_parts, asset.name or asset.uri)

    def __len__(self) -> int:
        return len(self.pieces)

    # ------------------------------------------------------------------ rays
    def _near_mask(self, o: np.ndarray, d: np.ndarray, max_t: np.ndarray) -> np.ndarray:
        """(k, n) bool: ray i's segment ``[0, max_t]`` passes within piece j's bounding sphere.

        Spheres rather than boxes: the test is two matrix products and a few (n, k) operations.
        """
        mask = np.empty((len(self.pieces), len(o)), dtype=bool)
        step = max(1, _CHUNK_ELEMENTS // len(self.pieces))
        c, r2 = self.centres, (self.radii ** 2)[:, None]
        for s in range(0, len(o), step):
            oo, dd, mt = o[s:s + step], d[s:s + step], max_t[None, s:s + step]
            along = c @ dd.T                                                    # (k, c): w.d
            along -= np.einsum("ij,ij->i", oo, dd)[None, :]
            w2 = c @ oo.T                                                       # |w|^2
            w2 *= -2.0
            w2 += self._c2.T + np.einsum("ij,ij->i", oo, oo)[None, :]
            tau = np.clip(along, 0.0, mt)                                       # closest point's t
            w2 -= tau * (2.0 * along - tau)
            mask[:, s:s + step] = w2 <= r2
        return mask

    def _near_parallel(self, o: np.ndarray, d: np.ndarray, max_t: np.ndarray):
        """For rays ``o`` (n, 3) all along ``d`` (3,): a function of piece j giving the indices of
        the rays that pass over its shadow (its vertices' bounds across ``d``) within ``max_t``."""
        a = _unit_vec(d)
        helper = np.eye(3)[int(np.argmin(np.abs(a)))]
        u = _unit_vec(np.cross(a, helper))
        v = np.cross(a, u)
        frame = np.column_stack([u, v, a])
        ou, ov, od = (o @ frame).T
        order = np.argsort(ou, kind="stable")
        ou_sorted = ou[order]
        pad = 1e-7

        def near(j: int) -> np.ndarray:
            pv = self.pieces[j].vertices @ frame
            lo, hi = pv.min(axis=0) - pad, pv.max(axis=0) + pad
            i0, i1 = np.searchsorted(ou_sorted, [lo[0], hi[0]])
            cand = order[i0:i1]
            keep = ((ov[cand] >= lo[1]) & (ov[cand] <= hi[1]) & (od[cand] <= hi[2])
                    & (lo[2] - od[cand] <= max_t[cand]))
            return np.sort(cand[keep])

        return near

    def first_hit(self, origins: np.ndarray, directions: np.ndarray, max_t: float = np.inf,
                  return_normal: bool = False, exclude: Optional[Sequence[int]] = None):
        """Distance along each ray to the first point of the solid.

        Parameters
        ----------
        origins : (k, 3) float
            Ray starts (m). A ray starting inside a piece hits at distance 0.
        directions : (k, 3) float
            Unit directions.
        max_t : float or (k,) float
            Hits further than this are reported as misses.
        return_normal : bool
            Also return the outward normal of the face each ray enters through.
        exclude : sequence of int, optional
            Indices of pieces to ignore.

        Returns
        -------
        t : (k,) float
            First-hit distance (m), ``inf`` where the ray misses.
        normals : (k, 3) float
            Only with ``return_normal``: unit outward normal at the hit, zero on a miss or
            for a ray starting inside.
        """
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        if len(o) != len(d):
            raise ValueError(f"origins {o.shape} and directions {d.shape} differ in length")
        n = len(o)
        max_t = np.broadcast_to(np.asarray(max_t, dtype=np.float64), (n,))
        best = np.full(n, np.inf)
        normal = np.zeros((n, 3)) if return_normal else None
        if n == 0:
            return (best, normal) if return_normal else best
        skip = set(exclude or ())
        # one direction for all (a depth image): the planes split into entering and leaving
        # ones once, each bound is one matrix product, and the rays near a piece are found
        # from the piece's shadow on the image plane
        parallel = bool(np.abs(d - d[0]).max() < 1e-12)
        near = self._near_parallel(o, d[0], max_t) if parallel else None
        mask = None if parallel else self._near_mask(o, d, max_t)
        for j, pc in enumerate(self.pieces):
            if j in skip:
                continue
            idx = near(j) if parallel else np.flatnonzero(mask[j])
            if len(idx) == 0:
                continue
            step = max(1, _CHUNK_ELEMENTS // len(pc.offsets))
            split = _split_planes(pc, d[0]) if parallel else None
            for s in range(0, len(idx), step):
                sub = idx[s:s + step]
                t_hit, plane = _slab(o[sub], d[sub], pc) if split is None else _slab_parallel(o[sub], split)
                closer = t_hit < np.minimum(best[sub], max_t[sub])
                if not closer.any():
                    continue
                sub, t_hit, plane = sub[closer], t_hit[closer], plane[closer]
                best[sub] = t_hit
                if return_normal:
                    normal[sub] = np.where((t_hit > 0)[:, None], pc.normals[plane], 0.0)
        return (best, normal) if return_normal else best

    # ------------------------------------------------------------------ points
    def inside_pieces(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """(n, k) bool: point i lies in piece j (within ``tol`` m of its surface; < 0 demands depth)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.zeros((len(p), len(self.pieces)), dtype=bool)
        m = max(tol, 0.0)
        for j, pc in enumerate(self.pieces):
            near = np.flatnonzero(((p >= self.lo[j] - m) & (p <= self.hi[j] + m)).all(axis=1))
            step = max(1, _CHUNK_ELEMENTS // len(pc.offsets))
            for s in range(0, len(near), step):
                sub = near[s:s + step]
                out[sub, j] = (p[sub] @ pc.normals.T - pc.offsets).max(axis=1) <= tol
        return out

    def contains(self, points: np.ndarray, tol: float = 0.0, exclude: Optional[Sequence[int]] = None) -> np.ndarray:
        """(n,) bool: ``points`` (n, 3) lie in the solid (any piece but ``exclude``), within ``tol`` m."""
        inside = self.inside_pieces(points, tol)
        if exclude is not None and len(exclude):
            inside[:, np.asarray(list(exclude), dtype=int)] = False
        return inside.any(axis=1)


def _unit_vec(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float64) / np.linalg.norm(x)


def _slab(o: np.ndarray, d: np.ndarray, pc: Polytope) -> Tuple[np.ndarray, np.ndarray]:
    """First-hit distance (m, inf on a miss) of rays ``o`` (m, 3), ``d`` (m, 3) with one piece,
    and the index of the plane entered through."""
    den = d @ pc.normals.T                                  # (m, p)
    t = o @ pc.normals.T
    np.subtract(pc.offsets, t, out=t)                       # >= 0: origin on the inner side
    # parallel to a plane and outside it: never inside this piece
    outside = ((np.abs(den) <= _PARALLEL) & (t < -_PLANE_SLACK)).any(axis=1)
    entering = den < -_PARALLEL
    leaving = den > _PARALLEL
    with np.errstate(divide="ignore", invalid="ignore"):
        np.divide(t, den, out=t)
    t_out = np.where(leaving, t, np.inf).min(axis=1)
    t[~entering] = -np.inf
    plane = np.argmax(t, axis=1)
    t_in = t[np.arange(len(o)), plane]
    hit = ~outside & (t_in <= t_out + _PLANE_SLACK) & (t_out >= 0.0)
    return np.where(hit, np.maximum(t_in, 0.0), np.inf), plane


@dataclass(frozen=True)
class _Split:
    """A piece's planes for one ray direction: ``t = a - o @ b.T`` per entering / leaving plane."""

    a_in: np.ndarray
    b_in: np.ndarray
    planes_in: np.ndarray
    a_out: np.ndarray
    b_out: np.ndarray
    n_par: np.ndarray
    off_par: np.ndarray


def _split_planes(pc: Polytope, d: np.ndarray) -> _Split:
    den = pc.normals @ d
    ent, lea = den < -_PARALLEL, den > _PARALLEL
    par = ~ent & ~lea
    return _Split(pc.offsets[ent] / den[ent], pc.normals[ent] / den[ent, None], np.flatnonzero(ent),
                  pc.offsets[lea] / den[lea], pc.normals[lea] / den[lea, None], pc.normals[par], pc.offsets[par])


def _slab_parallel(o: np.ndarray, sp: _Split) -> Tuple[np.ndarray, np.ndarray]:
    """:func:`_slab` for rays sharing one direction."""
    m = len(o)
    if len(sp.a_in):
        t = o @ sp.b_in.T
        np.subtract(sp.a_in, t, out=t)
        k = np.argmax(t, axis=1)
        t_in, plane = t[np.arange(m), k], sp.planes_in[k]
    else:
        t_in, plane = np.full(m, -np.inf), np.zeros(m, dtype=int)
    t_out = (sp.a_out - o @ sp.b_out.T).min(axis=1) if len(sp.a_out) else np.full(m, np.inf)
    hit = (t_in <= t_out + _PLANE_SLACK) & (t_out >= 0.0)
    if len(sp.off_par):
        hit &= ((o @ sp.n_par.T - sp.off_par) <= _PLANE_SLACK).all(axis=1)
    return np.where(hit, np.maximum(t_in, 0.0), np.inf), plane
