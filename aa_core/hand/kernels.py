"""Compiled inner loops of the hand optimizer: the field lookup, the tree kinematics and the objective.

The objective of :class:`aa_core.hand.optimizer.HandOptimizer` is evaluated
about 450 times per grasp, on 77 spheres and a 16-joint tree. As numpy it is
some sixty small array operations per call, each a few microseconds of
dispatch for a few hundred flops; compiled with numba it is one loop nest.
The functions here are that loop nest and nothing else: the optimizer module
documents the terms, :class:`aa_core.hand.kinematics.HandKinematics` the tree
(pinocchio's joint placements and axes) and :class:`aa_core.hand.sdf.ObjectSdf`
the interpolant. Tests hold them to pinocchio's kinematics and to finite
differences of the objective.

``cache=True`` keeps the machine code next to this file (or in numba's
per-user cache when that is read-only), so only a process that finds no
cache compiles (a few seconds).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

# the order of the terms in the kernels' arrays; aa_core.hand.optimizer.TERMS is the same
TERM_ORDER = ("clear", "target", "contact", "normal", "opp", "coll", "self", "prior", "cat")
_CLEAR, _TARGET, _CONTACT, _NORMAL, _OPP, _COLL, _SELF, _PRIOR, _CAT = range(9)


@njit(cache=True, nogil=True)
def _cell(p, origin, resolution, size):
    """One axis of a lookup: (clamped coordinate, cell index, fraction within the cell)."""
    c = min(max(p, origin), origin + resolution * (size - 1))
    u = (c - origin) / resolution
    i = min(int(u), size - 2)          # u >= 0: truncation is floor; the last cell serves the top face
    return c, i, u - i


@njit(cache=True, nogil=True)
def _sdf_point(p0, p1, p2, flat, origin, resolution, shape, out_grad):
    """Signed distance at one point (see ObjectSdf.evaluate); its gradient into ``out_grad`` (3,)."""
    ny, nz = shape[1], shape[2]
    q0, i0, fx = _cell(p0, origin[0], resolution, shape[0])
    q1, i1, fy = _cell(p1, origin[1], resolution, shape[1])
    q2, i2, fz = _cell(p2, origin[2], resolution, shape[2])
    base = (i0 * ny + i1) * nz + i2
    sx, sy = ny * nz, nz
    c000, c100, c010, c110 = flat[base], flat[base + sx], flat[base + sy], flat[base + sx + sy]
    c001, c101 = flat[base + 1], flat[base + sx + 1]
    c011, c111 = flat[base + sy + 1], flat[base + sx + sy + 1]
    gx, gy, gz = 1.0 - fx, 1.0 - fy, 1.0 - fz
    e00, e10 = c000 * gx + c100 * fx, c010 * gx + c110 * fx
    e01, e11 = c001 * gx + c101 * fx, c011 * gx + c111 * fx
    s0, s1 = e00 * gy + e10 * fy, e01 * gy + e11 * fy
    d = s0 * gz + s1 * fz
    out_grad[0] = ((c100 - c000) * gy * gz + (c110 - c010) * fy * gz
                   + (c101 - c001) * gy * fz + (c111 - c011) * fy * fz) / resolution
    out_grad[1] = ((e10 - e00) * gz + (e11 - e01) * fz) / resolution
    out_grad[2] = (s1 - s0) / resolution
    # outside the grid box: the distance to the box is added, and along each clamped axis the
    # offset's direction replaces the interpolant's gradient
    o0, o1, o2 = p0 - q0, p1 - q1, p2 - q2
    gap = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
    if gap > 0.0:
        d += gap
        if o0 != 0.0:
            out_grad[0] = 0.0
        if o1 != 0.0:
            out_grad[1] = 0.0
        if o2 != 0.0:
            out_grad[2] = 0.0
        out_grad[0] += o0 / gap
        out_grad[1] += o1 / gap
        out_grad[2] += o2 / gap
    return d


@njit(cache=True, nogil=True)
def sdf_evaluate(points, flat, origin, resolution, shape):
    """(distances (n,), gradients (n, 3)) of the field at ``points`` (n, 3)."""
    n = points.shape[0]
    d = np.empty(n)
    g = np.empty((n, 3))
    for i in range(n):
        d[i] = _sdf_point(points[i, 0], points[i, 1], points[i, 2], flat, origin, resolution, shape, g[i])
    return d, g


@njit(cache=True, nogil=True)
def _so3(w, a, b):
    """I + a [w]x + b [w]x^2, with [w]x^2 = w w^T - |w|^2 I."""
    out = np.empty((3, 3))
    sq = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    for i in range(3):
        for j in range(3):
            out[i, j] = b * w[i] * w[j]
        out[i, i] += 1.0 - b * sq
    out[0, 1] -= a * w[2]
    out[0, 2] += a * w[1]
    out[1, 0] += a * w[2]
    out[1, 2] -= a * w[0]
    out[2, 0] -= a * w[1]
    out[2, 1] += a * w[0]
    return out


@njit(cache=True, nogil=True)
def exp_so3(w):
    """(3, 3) rotation of the rotation vector ``w`` (Rodrigues)."""
    theta = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if theta < 1e-8:
        return _so3(w, 1.0, 0.0)
    return _so3(w, math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta ** 2)


@njit(cache=True, nogil=True)
def left_jacobian(w):
    """(3, 3) SO(3) left Jacobian: ``exp(w + dw) = exp(J dw) exp(w)`` to first order."""
    theta = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if theta < 1e-6:
        return _so3(w, 0.5, 1.0 / 6.0)
    return _so3(w, (1.0 - math.cos(theta)) / theta ** 2, (theta - math.sin(theta)) / theta ** 3)


@njit(cache=True, nogil=True)
def _mul44(a, b, out):
    """out = a @ b for (4, 4) transforms (numba's @ goes through BLAS: slow at this size)."""
    for i in range(4):
        for j in range(4):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j] + a[i, 3] * b[3, j]


@njit(cache=True, nogil=True)
def tree_points(x, wrist0, ee_inv, parents, placements, axes, revolute, tree_q, point_joint, point_local):
    """World points of the hand at ``x = [t, w, q]`` from the proposal's wrist ``wrist0``.

    Returns (wrist (4, 4), points (p, 3), joint axes (J, 3), joint origins (J, 3)), the joints in
    pinocchio's tree order (0 the fixed root).
    """
    turn = exp_so3(x[3:6])
    wrist = np.eye(4)
    for i in range(3):
        for j in range(3):
            wrist[i, j] = turn[i, 0] * wrist0[0, j] + turn[i, 1] * wrist0[1, j] + turn[i, 2] * wrist0[2, j]
        wrist[i, 3] = wrist0[i, 3] + x[i]
    n_joints = parents.shape[0]
    poses = np.empty((n_joints, 4, 4))
    _mul44(wrist, ee_inv, poses[0])
    motion = np.zeros((4, 4))
    local = np.empty((4, 4))
    for k in range(1, n_joints):            # pinocchio numbers a parent before its children
        q = x[6 + tree_q[k]]
        motion[:] = 0.0
        motion[3, 3] = 1.0
        a = axes[k]
        if revolute[k]:
            motion[:3, :3] = _so3(a, math.sin(q), 1.0 - math.cos(q))     # Rodrigues about the unit axis
        else:
            for i in range(3):
                motion[i, i] = 1.0
                motion[i, 3] = q * a[i]
        _mul44(placements[k], motion, local)
        _mul44(poses[parents[k]], local, poses[k])
    world_axes = np.empty((n_joints, 3))
    origins = np.empty((n_joints, 3))
    for k in range(n_joints):
        for i in range(3):
            world_axes[k, i] = poses[k, i, 0] * axes[k, 0] + poses[k, i, 1] * axes[k, 1] + poses[k, i, 2] * axes[k, 2]
            origins[k, i] = poses[k, i, 3]
    n = point_joint.shape[0]
    points = np.empty((n, 3))
    for p in range(n):
        pose = poses[point_joint[p]]
        v = point_local[p]
        for i in range(3):
            points[p, i] = pose[i, 0] * v[0] + pose[i, 1] * v[1] + pose[i, 2] * v[2] + pose[i, 3]
    return wrist, points, world_axes, origins


@njit(cache=True, nogil=True)
def objective(x, wrist0, ee_inv, parents, placements, axes, revolute, tree_q, point_joint, point_local,
              radii, clearance, inactive, thumb, pair_a, pair_b, target_idx, target_points, target_normals,
              weights, offset, contact_gap, self_margin, lever, q_prior, flat, origin, resolution, shape,
              w_extra, cat_value):
    """(total, gradient (6 + m,), unweighted terms (9,) in TERM_ORDER) of the optimizer's objective.

    The points are the n spheres followed by one pad-normal point per sphere
    (``lever`` m along its pad normal); ``w_extra`` (n, 3) is a caller's
    dJ/d(centre) already weighted (the category term), ``cat_value`` its
    unweighted value.
    """
    wrist, pts, world_axes, origins = tree_points(x, wrist0, ee_inv, parents, placements, axes, revolute,
                                                  tree_q, point_joint, point_local)
    n = radii.shape[0]
    terms = np.zeros(9)
    w = np.zeros((2 * n, 3))
    d = np.empty(n)
    g = np.empty((n, 3))
    for i in range(n):
        d[i] = _sdf_point(pts[i, 0], pts[i, 1], pts[i, 2], flat, origin, resolution, shape, g[i])
        pen = max(0.0, radii[i] - d[i])
        short = max(0.0, radii[i] + clearance[i] - d[i]) if inactive[i] else 0.0
        terms[_COLL] += pen * pen
        terms[_CLEAR] += short * short
        s = 2.0 * (weights[_COLL] * pen + weights[_CLEAR] * short)
        for a in range(3):
            w[i, a] = w_extra[i, a] - s * g[i, a]

    n_t = target_idx.shape[0]
    n_thumb = 0
    for t in range(n_t):
        if thumb[target_idx[t]]:
            n_thumb += 1
    coef = np.zeros(n_t)
    for t in range(n_t):
        if 0 < n_thumb < n_t:
            coef[t] = 1.0 / n_thumb if thumb[target_idx[t]] else 1.0 / (n_t - n_thumb)
        elif n_t >= 2:
            coef[t] = 1.0 / n_t
    levers = np.empty((n_t, 3))
    net = np.zeros(3)
    for t in range(n_t):
        i = target_idx[t]
        lift = radii[i] + contact_gap + offset
        gap = d[i] - radii[i] - contact_gap
        terms[_CONTACT] += gap * gap
        dot = 0.0
        for a in range(3):
            err = pts[i, a] - (target_points[t, a] + lift * target_normals[t, a])
            terms[_TARGET] += err * err
            w[i, a] += 2.0 * weights[_TARGET] * err + 2.0 * weights[_CONTACT] * gap * g[i, a]
            levers[t, a] = (pts[n + i, a] - pts[i, a]) / lever
            dot += levers[t, a] * target_normals[t, a]
            net[a] += coef[t] * levers[t, a]
        terms[_NORMAL] += 1.0 + dot
    terms[_OPP] = net[0] * net[0] + net[1] * net[1] + net[2] * net[2]
    for t in range(n_t):
        i = target_idx[t]
        for a in range(3):
            # the pad normal is (lever point - centre) / lever: its derivatives are +-1 / lever
            on = (weights[_NORMAL] * target_normals[t, a] + 2.0 * weights[_OPP] * coef[t] * net[a]) / lever
            w[n + i, a] += on
            w[i, a] -= on

    for k in range(pair_a.shape[0]):
        i, j = pair_a[k], pair_b[k]
        s0, s1, s2 = pts[i, 0] - pts[j, 0], pts[i, 1] - pts[j, 1], pts[i, 2] - pts[j, 2]
        dist = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
        over = radii[i] + radii[j] + self_margin - dist
        if over > 0.0:
            terms[_SELF] += over * over
            f = 2.0 * weights[_SELF] * over / max(dist, 1e-12)
            w[i, 0] -= f * s0
            w[i, 1] -= f * s1
            w[i, 2] -= f * s2
            w[j, 0] += f * s0
            w[j, 1] += f * s1
            w[j, 2] += f * s2

    m = q_prior.shape[0]
    grad = np.zeros(6 + m)
    for k in range(m):
        dq = x[6 + k] - q_prior[k]
        terms[_PRIOR] += dq * dq
        grad[6 + k] = 2.0 * weights[_PRIOR] * dq
    terms[_CAT] = cat_value

    # the chain rule through the tree: a point c on joint k's subtree moves by a_k x (c - o_k) per
    # radian (w . (a x r) = a . (r x w)), or by a_k per metre of a prismatic joint
    turn = np.zeros(3)
    t0 = wrist[:3, 3]
    for p in range(2 * n):
        w0, w1, w2 = w[p, 0], w[p, 1], w[p, 2]
        if w0 == 0.0 and w1 == 0.0 and w2 == 0.0:
            continue
        c0, c1, c2 = pts[p, 0], pts[p, 1], pts[p, 2]
        grad[0] += w0
        grad[1] += w1
        grad[2] += w2
        r0, r1, r2 = c0 - t0[0], c1 - t0[1], c2 - t0[2]
        turn[0] += r1 * w2 - r2 * w1
        turn[1] += r2 * w0 - r0 * w2
        turn[2] += r0 * w1 - r1 * w0
        k = point_joint[p]
        while k > 0:
            ax = world_axes[k]
            if revolute[k]:
                r0, r1, r2 = c0 - origins[k, 0], c1 - origins[k, 1], c2 - origins[k, 2]
                grad[6 + tree_q[k]] += (ax[0] * (r1 * w2 - r2 * w1) + ax[1] * (r2 * w0 - r0 * w2)
                                        + ax[2] * (r0 * w1 - r1 * w0))
            else:
                grad[6 + tree_q[k]] += ax[0] * w0 + ax[1] * w1 + ax[2] * w2
            k = parents[k]
    # the rotation entered as a left update at the current wrist: map it back to d/dw
    jl = left_jacobian(x[3:6])
    for i in range(3):
        grad[3 + i] = jl[0, i] * turn[0] + jl[1, i] * turn[1] + jl[2, i] * turn[2]
    total = 0.0
    for k in range(9):
        total += weights[k] * terms[k]
    return total, grad, terms
