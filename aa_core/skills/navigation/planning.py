"""Base motion planning: a costmap, a coarse grid A*, the drives' motion models and a DWB-style local refiner.

Pure numpy/scipy on the data of :mod:`.types` (map frame, metres, seconds,
radians; poses ``(x, y, yaw)``):

* :func:`costmap` inflates an occupancy grid by the base's radius (nav2's
  inflation layer): where the footprint circle would touch an obstacle
  (lethal) and a cost decaying away from it.
* :func:`astar` finds a coarse path over the non-lethal cells, or None when
  the goal cannot be reached (a room behind a wall with no doorway).
* :func:`simulate` / :func:`simulate_batch` integrate piecewise-constant
  commands of a differential, holonomic or Ackermann base exactly.
* :func:`refine` turns the coarse path into commands the base can follow,
  after nav2's DWB controller: every control period it samples the commands
  reachable under the acceleration limits, rolls each forward, scores the
  rollouts with weighted critics and applies the best for one period.
* :func:`plan` is :func:`astar` followed by :func:`refine`.
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, fields
from functools import cached_property
from typing import Dict, Optional, Tuple

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from aa_core.errors import ConfigError
from aa_core.skills.navigation.types import BaseModel, GridMap, wrap_angle

# nav2 map_server's occupied_thresh (0.65): occupancy probabilities at or above it block the base
OCCUPIED_THRESHOLD = 65
CRITICS = ("path", "goal", "obstacle", "clearance", "smoothness", "terminal")
REASONS = ("stuck", "max_steps", "no_path")
# nav2's progress checker, turning counted: a base that neither moves STUCK_MOVE m nor turns STUCK_TURN rad
# in STUCK_TIME s is stuck
STUCK_TIME, STUCK_MOVE, STUCK_TURN = 5.0, 0.1, 0.2
# slack on the limit checks: sampled commands sit on the limits up to float rounding
_EPS = 1e-9
_SQRT2 = math.sqrt(2.0)


def _line(a: np.ndarray, b: np.ndarray, resolution: float) -> np.ndarray:
    """(n, 2) points from ``a`` to ``b`` (2,) at most half a cell apart."""
    n = int(math.ceil(np.linalg.norm(b - a) / (0.5 * resolution))) + 1
    return a + (b - a) * np.linspace(0.0, 1.0, n)[:, None]


class _Field:
    """Values at the cell centres of ``grid``, padded by a ring of ``outside`` for points beyond it."""

    def __init__(self, values: np.ndarray, grid: GridMap, outside):
        self.padded = np.pad(np.asarray(values), 1, constant_values=outside)
        self.origin, self._res = np.asarray(grid.origin, float), grid.resolution
        self._last = np.array(self.padded.shape[::-1]) - 1

    def cells(self, xy) -> Tuple[np.ndarray, np.ndarray]:
        """(row, col) indices into ``padded`` of the cells holding ``xy`` (..., 2); the ring beyond the grid."""
        i = np.floor((np.asarray(xy, float) - self.origin) / self._res).astype(np.int64) + 1
        i = np.minimum(np.maximum(i, 0), self._last)
        return i[..., 1], i[..., 0]

    def at(self, xy) -> np.ndarray:
        """(...) the value of the cells holding ``xy`` (..., 2)."""
        return self.padded[self.cells(xy)]

    def __call__(self, xy) -> np.ndarray:
        """(...) the values interpolated bilinearly between cell centres at ``xy`` (..., 2)."""
        # +1 for the padding ring, -0.5 because the values sit at cell centres
        f = np.minimum(np.maximum((np.asarray(xy, float) - self.origin) / self._res + 0.5, 0.0), self._last - 1e-9)
        i = f.astype(np.int64)
        t = f - i
        c, r, tx, ty = i[..., 0], i[..., 1], t[..., 0], t[..., 1]
        v = self.padded
        return ((v[r, c] * (1 - tx) + v[r, c + 1] * tx) * (1 - ty)
                + (v[r + 1, c] * (1 - tx) + v[r + 1, c + 1] * tx) * ty)


# ----------------------------------------------------------------------------
# Costmap


@dataclass(frozen=True, eq=False)
class Costmap:
    """An occupancy grid inflated by the base's footprint radius.

    Attributes
    ----------
    grid : GridMap
        The occupancy grid it was built from (geometry: ``resolution``, ``origin``, ``cell_of``, ``centre_of``).
    radius : float
        m, the footprint circle's radius.
    inflation : float
        m, the decay length of ``cost`` beyond ``radius``.
    distance : (rows, cols) float
        m from each cell centre to the nearest blocked cell (occupied, unknown when counted lethal, or beyond
        the grid): the Euclidean distance between the cell centres less half a cell, i.e. to the blocked
        cell's near edge (exact along the axes, at most 0.21 cell long on diagonals); 0 on blocked cells.
    lethal : (rows, cols) bool
        ``distance < radius``: the footprint circle about the cell centre would overlap an obstacle.
    cost : (rows, cols) float
        In [0, 1]: 1 on lethal cells, ``exp(-(distance - radius) / inflation)`` elsewhere (nav2's inflation
        layer with ``cost_scaling_factor = 1 / inflation``).
    """

    grid: GridMap
    radius: float
    inflation: float
    distance: np.ndarray
    lethal: np.ndarray
    cost: np.ndarray

    @property
    def shape(self) -> Tuple[int, int]:
        return self.distance.shape

    @cached_property
    def _distance(self) -> _Field:
        return _Field(self.distance, self.grid, 0.0)

    @cached_property
    def _cost(self) -> _Field:
        return _Field(self.cost, self.grid, 1.0)

    @cached_property
    def _free(self) -> _Field:
        return _Field(~self.lethal, self.grid, False)

    @cached_property
    def _components(self) -> _Field:
        # 4-connected: A* moves diagonally only past two free orthogonal cells, which 4-connectivity implies
        return _Field(ndimage.label(~self.lethal)[0], self.grid, 0)

    def distance_at(self, xy) -> np.ndarray:
        """(...) m to the nearest obstacle at map-frame points ``xy`` (..., 2): ``distance`` interpolated
        bilinearly between cell centres, falling to 0 beyond the grid."""
        return self._distance(xy)

    def cost_at(self, xy) -> np.ndarray:
        """(...) cost of the cells holding ``xy`` (..., 2); 1 beyond the grid."""
        return self._cost.at(xy)

    def free(self, xy) -> np.ndarray:
        """(...) bool: the cell holding each point of ``xy`` (..., 2) is inside the grid and not lethal."""
        return self._free.at(xy)

    def component(self, xy) -> np.ndarray:
        """(...) int label of the non-lethal region holding ``xy`` (..., 2); 0 on lethal cells and beyond."""
        return self._components.at(xy)

    def _cells_at(self, xy) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(free, cost, distance) of the cells holding ``xy`` (..., 2), looked up once for all three."""
        rc = self._cost.cells(xy)
        return self._free.padded[rc], self._cost.padded[rc], self._distance.padded[rc]


def costmap(grid: GridMap, radius: float, inflation: float, unknown_is_lethal: bool = True) -> Costmap:
    """The :class:`Costmap` of occupancy grid ``grid`` for a base of footprint radius ``radius`` m.

    Parameters
    ----------
    grid : GridMap
        Occupancy values (:data:`~.types.FREE`, :data:`~.types.OCCUPIED`, :data:`~.types.UNKNOWN`); values
        at or above :data:`OCCUPIED_THRESHOLD` block. Beyond the grid counts as blocked.
    radius : float
        m, > 0.
    inflation : float
        m, > 0: the cost falls by a factor e per ``inflation`` m beyond ``radius``.
    unknown_is_lethal : bool
        Whether unknown cells block (nav2's ``track_unknown_space`` with lethal unknown).

    Raises
    ------
    ConfigError
        ``radius`` or ``inflation`` not positive.
    """
    if not (radius > 0 and inflation > 0):
        raise ConfigError(f"costmap needs radius > 0 and inflation > 0, got {radius}, {inflation}")
    data = np.asarray(grid.data)
    blocked = data >= OCCUPIED_THRESHOLD
    if unknown_is_lethal:
        blocked |= data < 0
    centres = ndimage.distance_transform_edt(np.pad(~blocked, 1, constant_values=False))[1:-1, 1:-1]
    distance = np.maximum(centres - 0.5, 0.0) * grid.resolution
    lethal = distance < radius
    cost = np.where(lethal, 1.0, np.exp(-(distance - radius) / inflation))
    return Costmap(grid, float(radius), float(inflation), distance, lethal, cost)


def nearest_free(cmap: Costmap, xy, max_shift: float) -> Optional[np.ndarray]:
    """Where to put a goal ``xy`` (2,) that may fall in an obstacle: (2,) map-frame point, or None.

    ``xy`` itself when its cell is free, else the nearest non-lethal cell centre within ``max_shift`` m of it;
    None when there is none.
    """
    xy = np.asarray(xy, float)
    if cmap.free(xy):
        return xy.copy()
    n = int(math.ceil(max_shift / cmap.grid.resolution)) + 1
    r0, c0 = cmap.grid.cell_of(xy)
    rc = np.stack(np.mgrid[r0 - n:r0 + n + 1, c0 - n:c0 + n + 1], axis=-1).reshape(-1, 2)
    rc = rc[cmap.grid.inside(rc)]
    rc = rc[~cmap.lethal[rc[:, 0], rc[:, 1]]]
    if not len(rc):
        return None
    centres = cmap.grid.centre_of(rc)
    d = np.linalg.norm(centres - xy, axis=1)
    k = int(np.argmin(d))
    return centres[k] if d[k] <= max_shift else None


def connected(cmap: Costmap, a_xy, b_xy) -> bool:
    """Whether the base can drive between map-frame points ``a_xy`` and ``b_xy`` (2,) over non-lethal cells."""
    a, b = cmap.component(np.asarray(a_xy, float)), cmap.component(np.asarray(b_xy, float))
    return bool(a > 0 and a == b)


# ----------------------------------------------------------------------------
# Coarse path


def astar(cmap: Costmap, start_xy, goal_xy, cost_weight: float = 2.0) -> Optional[np.ndarray]:
    """A coarse path for the base from ``start_xy`` to ``goal_xy`` (2,) over the non-lethal cells.

    A* on the 8-connected grid (diagonal moves only past two free orthogonal cells), step cost = step length
    x (1 + ``cost_weight`` x cost of the entered cell), octile heuristic. The cell path is then shortcut
    where a straight line stays on non-lethal cells no costlier than the ones it replaces.

    Returns
    -------
    (k, 2) float or None
        Map-frame waypoints (m), exactly ``start_xy`` first and ``goal_xy`` last; None when either end is
        lethal or the goal is not connected to the start.
    """
    start_xy, goal_xy = np.asarray(start_xy, float), np.asarray(goal_xy, float)
    if not connected(cmap, start_xy, goal_xy):
        return None
    rows, cols = cmap.shape
    w = cols + 2                                   # a ring of blocked cells around the grid spares bounds checks
    free = np.pad(~cmap.lethal, 1, constant_values=False)
    step = np.where(free, np.pad(1.0 + cost_weight * cmap.cost, 1), np.inf).ravel().tolist()
    diagonals = ((1, 1), (1, -1), (-1, 1), (-1, -1))
    # one bit per diagonal move allowed out of each cell (both orthogonal neighbours free)
    allowed = sum((np.roll(free, -dr, axis=0) & np.roll(free, -dc, axis=1)).astype(np.int64) << k
                  for k, (dr, dc) in enumerate(diagonals)).ravel().tolist()
    diagonals = tuple((1 << k, dr * w + dc) for k, (dr, dc) in enumerate(diagonals))
    (sr, sc), (gr, gc) = cmap.grid.cell_of(start_xy) + 1, cmap.grid.cell_of(goal_xy) + 1
    dr, dc = np.abs(np.arange(rows + 2) - gr)[:, None], np.abs(np.arange(w) - gc)[None, :]
    # heuristic inflated by 1e-3 to break the ties of equal-f cells in open space towards the goal
    h = ((np.maximum(dr, dc) + (_SQRT2 - 1.0) * np.minimum(dr, dc)) * (1.0 + 1e-3)).ravel().tolist()
    start, goal = sr * w + sc, gr * w + gc
    g = [math.inf] * len(h)
    parent = [-1] * len(h)
    closed = bytearray(len(h))
    g[start] = 0.0
    heap = [(h[start], start)]
    push, pop = heapq.heappush, heapq.heappop
    while heap:
        _, u = pop(heap)
        if closed[u]:
            continue
        if u == goal:
            break
        closed[u] = 1
        gu = g[u]
        for d in (1, -1, w, -w):
            v = u + d
            nv = gu + step[v]              # inf into lethal cells
            if nv < g[v]:
                g[v], parent[v] = nv, u
                push(heap, (nv + h[v], v))
        bits = allowed[u]
        if bits:
            for bit, d in diagonals:
                if bits & bit:
                    v = u + d
                    nv = gu + _SQRT2 * step[v]
                    if nv < g[v]:
                        g[v], parent[v] = nv, u
                        push(heap, (nv + h[v], v))
    cells = [goal]
    while cells[-1] != start:
        cells.append(parent[cells[-1]])
    rc = np.stack(np.divmod(np.array(cells[::-1]), w), axis=-1) - 1
    pts = cmap.grid.centre_of(rc)
    pts[0], pts[-1] = start_xy, goal_xy
    return _shortcut(cmap, pts, cmap.cost[rc[:, 0], rc[:, 1]])


def _swept(cmap: Costmap, lines: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """(free, largest cost) of the cells polylines ``lines`` (..., n, 2) of points under a cell apart cross:
    each point's cell and, between consecutive points in diagonal cells, the side cell the segment passes
    (none when it runs exactly through their common corner)."""
    f = cmap._free
    r, c = f.cells(lines)
    p0, p1 = lines[..., :-1, :], lines[..., 1:, :]
    # the column and the row boundary between consecutive cells (padded index i starts at origin + (i - 1) res)
    edge = f.origin + (np.stack([np.maximum(c[..., :-1], c[..., 1:]), np.maximum(r[..., :-1], r[..., 1:])], -1)
                       - 1) * cmap.grid.resolution
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (edge - p0) / (p1 - p0)                    # when the segment crosses each (nan, inf where it does not)
    across_first = t[..., 0] < t[..., 1] - 1e-9            # over the column boundary first: into the next column
    up_first = t[..., 1] < t[..., 0] - 1e-9
    r = np.concatenate([r, np.where(up_first, r[..., 1:], r[..., :-1])], axis=-1)
    c = np.concatenate([c, np.where(across_first, c[..., 1:], c[..., :-1])], axis=-1)
    return f.padded[r, c].all(axis=-1), cmap._cost.padded[r, c].max(axis=-1)


def _shortcut(cmap: Costmap, pts: np.ndarray, costs: np.ndarray) -> np.ndarray:
    """Greedy line-of-sight shortcutting of the cell path ``pts`` (k, 2) with cell costs ``costs`` (k,): from
    each kept point on to the farthest of up to 64 later ones the straight line reaches over non-lethal cells no
    costlier than the ones it replaces, so the path gets no nearer to obstacles than A* took it."""
    keep, i = [0], 0
    while i < len(pts) - 1:
        later = np.unique(np.linspace(i + 1, len(pts) - 1, min(len(pts) - 1 - i, 64)).astype(np.int64))
        ends = pts[later]
        n = int(math.ceil(np.linalg.norm(ends - pts[i], axis=1).max() / (0.5 * cmap.grid.resolution))) + 1
        free, cost = _swept(cmap, pts[i] + (ends - pts[i])[:, None, :] * np.linspace(0.0, 1.0, n)[None, :, None])
        ok = free & (cost <= np.maximum.accumulate(costs[i:])[later - i] + _EPS)
        ok[0] = True                           # the next cell of the path, reachable by construction
        i = int(later[np.flatnonzero(ok)[-1]])
        keep.append(i)
    return pts[keep]


# ----------------------------------------------------------------------------
# Motion models


def _twist(base: BaseModel, controls: np.ndarray):
    """Body-frame (vx, vy, w) (m/s, m/s, rad/s) of commands (..., m)."""
    u = np.asarray(controls, float)
    if base.drive == "holonomic":
        return u[..., 0], u[..., 1], u[..., 2]
    v = u[..., 0]
    w = u[..., 1] if base.drive == "differential" else v * np.tan(u[..., 1]) / base.wheelbase
    return v, np.zeros_like(v), w


def simulate_batch(base: BaseModel, pose, controls, dt: float) -> np.ndarray:
    """Poses of a batch of rollouts of piecewise-constant commands, integrated exactly.

    Each command is held for ``dt``: the base origin moves along the circular arc of its constant body twist
    (a straight line at zero yaw rate). Differential ``(v, w)``; holonomic ``(vx, vy, w)`` in the body frame;
    Ackermann ``(v, steer)`` as a bicycle about the rear axle, yaw rate ``v tan(steer) / wheelbase``.

    Parameters
    ----------
    base : BaseModel
    pose : (3,) or (b, 3) float
        Start ``(x, y, yaw)`` (m, rad), shared or per rollout.
    controls : (b, n, m) float
        Commands (m/s, rad/s, rad); not checked against the base's limits.
    dt : float
        s each command is held.

    Returns
    -------
    (b, n + 1, 3) float
        Poses from the start on, yaw wrapped to [-pi, pi).
    """
    pose = np.asarray(pose, float)
    vx, vy, w = _twist(base, controls)
    turn = w * dt
    yaw = pose[..., None, 2] + np.concatenate([np.zeros_like(turn[..., :1]), np.cumsum(turn, axis=-1)], axis=-1)
    # chord of an arc: length dt |v| sin(turn/2) / (turn/2), direction halfway through the turn
    mid, chord = yaw[..., :-1] + 0.5 * turn, dt * np.sinc(turn / (2.0 * np.pi))
    c, s = np.cos(mid), np.sin(mid)
    dx, dy = chord * (vx * c - vy * s), chord * (vx * s + vy * c)
    zero = np.zeros_like(dx[..., :1])
    x = pose[..., None, 0] + np.concatenate([zero, np.cumsum(dx, axis=-1)], axis=-1)
    y = pose[..., None, 1] + np.concatenate([zero, np.cumsum(dy, axis=-1)], axis=-1)
    return np.stack([x, y, wrap_angle(yaw)], axis=-1)


def simulate(base: BaseModel, pose, controls, dt: float) -> np.ndarray:
    """(n + 1, 3) poses of the commands ``controls`` (n, m) from ``pose`` (3,); see :func:`simulate_batch`."""
    return simulate_batch(base, pose, np.asarray(controls, float)[None], dt)[0]


# ----------------------------------------------------------------------------
# Local refinement


@dataclass(frozen=True)
class DwbParams:
    """The DWB-style refiner's parameters.

    Attributes
    ----------
    dt : float
        s, the control period (each command is held this long).
    sim_time : float
        s, how far each rollout looks ahead, >= dt.
    vx_samples, vy_samples, w_samples : int
        Target samples across the window reachable within ``sim_time`` of the forward speed, the lateral
        speed (holonomic only) and the yaw rate (the steering angle for Ackermann), half on either side of
        the current command, closer together near it; the current command and zero are always added.
    path_weight, goal_weight, obstacle_weight, clearance_weight, smoothness_weight, terminal_weight : float
        Weights of the critics (see :func:`refine`), >= 0.
    clearance : float
        m of gap between the footprint circle and the nearest obstacle below which the clearance critic
        penalises.
    forward_point : float
        m ahead of a rollout's end where the path and goal critics also look (DWB's forward_point_distance),
        so that the base turns towards the path before it moves.
    terminal_distance : float
        m of remaining geodesic distance under which the terminal critic replaces the goal critic.
    yaw_scale : float
        m per rad the terminal critic counts heading error as.
    xy_tolerance, yaw_tolerance : float
        The goal checker: m, rad (nav2's SimpleGoalChecker defaults).
    max_steer_rate : float
        rad/s, how fast an Ackermann base turns its steering.
    shim_angle, shim_lookahead : float
        nav2's RotationShimController: a differential base heading more than ``shim_angle`` (rad) away from
        the coarse path's point ``shim_lookahead`` (m) ahead at the start turns on the spot towards it before
        the rollouts take over (nav2's defaults: 0.785 rad, 0.5 m).
    max_steps : int
        Control periods before giving up (``max_steps``).
    """

    dt: float = 0.1
    sim_time: float = 1.5
    vx_samples: int = 7
    vy_samples: int = 7
    w_samples: int = 9
    path_weight: float = 1.0
    goal_weight: float = 1.0
    obstacle_weight: float = 0.5
    clearance_weight: float = 2.0
    smoothness_weight: float = 0.1
    terminal_weight: float = 2.0
    clearance: float = 0.1
    forward_point: float = 0.325
    terminal_distance: float = 1.0
    yaw_scale: float = 0.5
    xy_tolerance: float = 0.25
    yaw_tolerance: float = 0.25
    max_steer_rate: float = 1.0
    shim_angle: float = 0.785
    shim_lookahead: float = 0.5
    max_steps: int = 1000

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name.endswith("_samples") or f.name == "max_steps":
                least = 1 if f.name in ("vy_samples", "max_steps") else 2
                if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= least):
                    raise ConfigError(f"DwbParams.{f.name} must be an integer >= {least}, got {v!r}")
                continue
            positive = not (f.name.endswith("_weight") or f.name in ("clearance", "forward_point"))
            if not (isinstance(v, (int, float, np.floating)) and not isinstance(v, bool) and math.isfinite(v)
                    and (v > 0 if positive else v >= 0)):
                raise ConfigError(f"DwbParams.{f.name} must be a finite number {'>' if positive else '>='} 0, "
                                  f"got {v!r}")
        if self.sim_time < self.dt:
            raise ConfigError(f"DwbParams.sim_time ({self.sim_time}) must be >= dt ({self.dt})")


@dataclass(frozen=True, eq=False)
class Refined:
    """What :func:`refine` (or :func:`plan`) made of a start and a goal.

    Attributes
    ----------
    controls : (n, m) float
        The commands, each held for ``dt`` (differential ``(v, w)``, holonomic ``(vx, vy, w)``, Ackermann
        ``(v, steer)``; m/s, rad/s, rad). When ``reached`` the last one brings the base to rest.
    poses : (n + 1, 3) float
        ``(x, y, yaw)`` from the start pose on (m, rad).
    dt : float
        s.
    reached : bool
        The goal checker held at the end.
    final_error : (float, float)
        m of position and rad of heading error at the last pose.
    critics : dict
        Critic name (:data:`CRITICS`) -> its weighted score summed over the chosen commands.
    min_clearance : float
        m, the least gap between the footprint circle and the nearest obstacle over ``poses``
        (:meth:`Costmap.distance_at` less the radius).
    reason : str
        "" when reached, else one of :data:`REASONS`.
    """

    controls: np.ndarray
    poses: np.ndarray
    dt: float
    reached: bool
    final_error: Tuple[float, float]
    critics: Dict[str, float]
    min_clearance: float
    reason: str


def _limits(base: BaseModel, p: DwbParams):
    """(m,) lower and upper command bounds and the most each may change in one period (m/s, rad/s, rad);
    without ``reverse`` the forward speed (a holonomic base's vx too) stays >= 0."""
    vmin = -base.max_speed if base.reverse else 0.0
    v, w, a, aw = base.max_speed, base.max_yaw_rate, base.max_accel * p.dt, base.max_yaw_accel * p.dt
    if base.drive == "differential":
        return np.array([vmin, -w]), np.array([v, w]), np.array([a, aw])
    if base.drive == "holonomic":
        return np.array([vmin, -v, -w]), np.array([v, v, w]), np.array([a, a, aw])
    s = base.max_steer
    return np.array([vmin, -s]), np.array([v, s]), np.array([a, p.max_steer_rate * p.dt])


def _feasible(base: BaseModel, p: DwbParams, u: np.ndarray, prev: np.ndarray) -> np.ndarray:
    """(b,) bool: commands ``u`` (b, m) respect every limit of the base following ``prev`` (m,)."""
    lo, hi, rate = _limits(base, p)
    du = u - prev
    ok = np.all((u >= lo - _EPS) & (u <= hi + _EPS) & (np.abs(du) <= rate + _EPS), axis=-1)
    if base.drive == "holonomic":
        ok &= np.hypot(u[:, 0], u[:, 1]) <= base.max_speed + _EPS
        ok &= np.hypot(du[:, 0], du[:, 1]) <= base.max_accel * p.dt + _EPS
    elif base.drive == "ackermann":
        w, w0 = _twist(base, u)[2], _twist(base, prev)[2]
        ok &= (np.abs(w) <= base.max_yaw_rate + _EPS) & (np.abs(w - w0) <= base.max_yaw_accel * p.dt + _EPS)
    return ok


def _targets(base: BaseModel, p: DwbParams, prev: np.ndarray, rotate: bool) -> np.ndarray:
    """(b, m) target commands reachable from ``prev`` within ``sim_time``: per command, ``prev``, 0 and a grid
    on either side of ``prev`` out to the window's edge. With ``rotate`` the translation's target is rest and
    only the yaw rate is sampled."""
    lo, hi, rate = _limits(base, p)
    reach = rate * p.sim_time / p.dt
    counts = (p.vx_samples, p.vy_samples, p.w_samples) if base.drive == "holonomic" else (p.vx_samples,
                                                                                          p.w_samples)
    axes = []
    for i, n in enumerate(counts):
        a, b = max(lo[i], prev[i] - reach[i]), min(hi[i], prev[i] + reach[i])
        # cubic spacing: fine steps about the current command for precise stops, coarse ones out to the reach
        x = np.linspace(0.0, 1.0, n // 2 + 1)[1:] ** 3
        axes.append(np.unique(np.r_[prev[i] + (a - prev[i]) * x, prev[i], prev[i] + (b - prev[i]) * x,
                                    min(max(0.0, a), b)]))
    if rotate:
        axes[:-1] = [[0.0]] * (len(counts) - 1)
    u = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(counts))
    if base.drive == "holonomic":
        u = u[np.hypot(u[:, 0], u[:, 1]) <= base.max_speed + _EPS]
    elif base.drive == "ackermann":
        u = u[np.abs(_twist(base, u)[2]) <= base.max_yaw_rate + _EPS]
    return u


def _ramp(base: BaseModel, p: DwbParams, prev: np.ndarray, targets: np.ndarray, n: int) -> np.ndarray:
    """(b, n, m) commands moving from ``prev`` towards ``targets`` (b, m) as fast as the limits allow (a
    holonomic base's velocity along the straight line between them)."""
    rate = _limits(base, p)[2]
    steps = np.arange(1, n + 1)[None, :, None] * rate
    d = (targets - prev)[:, None, :]
    u = prev + np.clip(d, -steps, steps)
    if base.drive == "holonomic":
        dist = np.maximum(np.linalg.norm(d[..., :2], axis=-1, keepdims=True), 1e-12)
        u[..., :2] = prev[:2] + d[..., :2] * np.minimum(1.0, steps[..., :1] / dist)
    return u


def _rest(base: BaseModel, u: np.ndarray) -> np.ndarray:
    """The command that holds the base still after ``u``: zero speeds, an Ackermann's steering kept."""
    stop = np.zeros_like(u)
    if base.drive == "ackermann":
        stop[1] = u[1]
    return stop


def _path_field(cmap: Costmap, path: np.ndarray) -> _Field:
    """m from each cell centre to the nearest cell the polyline ``path`` (k, 2) crosses."""
    on = np.zeros(cmap.shape, bool)
    rc = cmap.grid.cell_of(np.concatenate([path[:1]] + [_line(a, b, cmap.grid.resolution)
                                                         for a, b in zip(path[:-1], path[1:])]))
    rc = rc[cmap.grid.inside(rc)]
    on[rc[:, 0], rc[:, 1]] = True
    d = ndimage.distance_transform_edt(~on) * cmap.grid.resolution
    return _Field(d, cmap.grid, float(d.max()))


def _path_heading(path: np.ndarray, along: np.ndarray, xy: np.ndarray, lookahead: float) -> float:
    """Heading from ``xy`` to the point ``lookahead`` m along the polyline ``path`` (k, 2) past its vertex nearest
    ``xy`` (``along``: the vertices' arc lengths)."""
    k = int(np.argmin(np.linalg.norm(path - xy, axis=1)))
    s = min(along[k] + lookahead, along[-1])
    ahead = np.array([np.interp(s, along, path[:, 0]), np.interp(s, along, path[:, 1])])
    d = ahead - xy
    return float(math.atan2(d[1], d[0]))


def _goal_field(cmap: Costmap, goal_xy: np.ndarray) -> _Field:
    """m of the shortest 8-connected drive over non-lethal cells from each cell centre to the goal's cell
    (DWB's goal distance); cells it cannot reach get more than any reachable one, the farthest's value plus the
    straight distance to the nearest (DWB scores them unreachable): a point ahead poking through a thin
    obstacle towards the goal must not look nearer than the way round it, while rollouts poking into
    obstacles still compare."""
    rows, cols = cmap.shape
    free = ~cmap.lethal
    index = np.arange(rows * cols).reshape(rows, cols)
    src, dst, length = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = (slice(0, rows - dr), slice(max(0, -dc), cols - max(0, dc)))
        b = (slice(dr, rows), slice(max(0, dc), cols - max(0, -dc)))
        ok = free[a] & free[b]
        if dr and dc:
            ok &= free[a[0], b[1]] & free[b[0], a[1]]
        src.append(index[a][ok])
        dst.append(index[b][ok])
        length.append(np.full(int(ok.sum()), math.hypot(dr, dc) * cmap.grid.resolution))
    graph = coo_matrix((np.concatenate(length), (np.concatenate(src), np.concatenate(dst))),
                       shape=(rows * cols, rows * cols)).tocsr()
    r, c = cmap.grid.cell_of(goal_xy)
    g = dijkstra(graph, directed=False, indices=int(r * cols + c)).reshape(rows, cols)
    reached = np.isfinite(g)
    d = ndimage.distance_transform_edt(~reached)
    g = np.where(reached, g, g[reached].max() + d * cmap.grid.resolution)
    return _Field(g, cmap.grid, float(g.max()))


def _outcome(cmap: Costmap, goal: np.ndarray, poses, controls, m: int, dt: float, totals: Dict[str, float],
             reached: bool, reason: str) -> Refined:
    xs = np.array(poses, float)
    err = (float(np.linalg.norm(xs[-1, :2] - goal[:2])), float(abs(wrap_angle(xs[-1, 2] - goal[2]))))
    return Refined(np.array(controls, float).reshape(-1, m), xs, dt, reached, err, dict(totals),
                   float(cmap.distance_at(xs[:, :2]).min() - cmap.radius), reason)


def _terminal(base: BaseModel, p: DwbParams, pose: np.ndarray, end: np.ndarray, goal: np.ndarray,
              rotate: bool) -> np.ndarray:
    """(b,) the terminal critic of rollout ends ``end`` (b, 3) from the base's ``pose`` (3,): the position error
    plus ``yaw_scale`` x a heading error, which is

    * while rotating at the goal: the heading error;
    * for an Ackermann base: the error of the heading it would arrive with along the arc tangent to its
      heading through the goal (of its heading within ``xy_tolerance``, where that arc is ill-defined);
    * for a holonomic base closing in: how far it turned (it closes in sideways if need be and turns at the
      goal, and nothing else would stop it spinning on the spot);
    * for a differential base closing in: none (it has to turn to aim at the goal).
    """
    d = goal[:2] - end[:, :2]
    dist = np.linalg.norm(d, axis=1)
    if rotate:
        turn = end[:, 2] - goal[2]
    elif base.drive == "ackermann":
        bearing = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - end[:, 2])
        turn = np.where(dist > p.xy_tolerance, end[:, 2] + 2.0 * bearing, end[:, 2]) - goal[2]
    elif base.drive == "holonomic":
        turn = end[:, 2] - pose[2]
    else:
        return dist
    return dist + p.yaw_scale * np.abs(wrap_angle(turn))


def refine(base: BaseModel, cmap: Costmap, path, start_pose, goal_pose, params: DwbParams = DwbParams()
           ) -> Refined:
    """Commands that drive ``base`` from ``start_pose`` to ``goal_pose`` (3,) near the coarse ``path`` (k, 2).

    Every period ``params.dt`` it samples target commands reachable from the current one within ``sim_time``
    (the base starts at rest) and rolls each out for ``sim_time``, the command moving towards its target as
    fast as the acceleration (and steering rate) limits allow (base_local_planner's trajectory rollout;
    :func:`simulate_batch`). A rollout whose first command breaks a limit of the base or that touches a lethal
    cell is discarded, the others are scored by the weighted sum of the critics below and the first command
    of the best is applied for one period. Notation: p the rollout's end pose, p_k its poses; G the geodesic
    distance (m) to the goal over non-lethal cells; D the distance (m) to ``path``; "near" while
    ``G(base) <= terminal_distance``; f the point ``forward_point`` ahead of p (p itself when near).

    * path: ``(D(p) + D(f)) / 2``
    * goal: ``(G(p) + G(f)) / 2``, 0 when near
    * obstacle: ``max_k cost(p_k)`` (dimensionless, [0, 1]); when near, only what exceeds the goal cell's cost
    * clearance: ``max(0, clearance - min_k (distance(p_k) - radius))``, distance of the cell holding p_k; when
      near, the clearance asked for is at most the goal's own (a goal 0.35 m from a cabinet is reachable only
      by coming that close: the two critics would otherwise hold the base off it, circling)
    * smoothness: ``|(u - u_prev) / u_max|`` (dimensionless; u the first command, u_max each command's upper
      limit)
    * terminal: when near or rotating, ``|p - goal| + yaw_scale |heading error|`` (see :func:`_terminal`),
      else 0

    A differential base heading more than ``shim_angle`` away from the path at the start first turns on the
    spot towards it (nav2's RotationShimController). Within ``xy_tolerance`` a differential or holonomic
    base brakes its translation and only turns (nav2's RotateToGoal), from then on (latched). The goal
    checker holds within ``xy_tolerance`` and ``yaw_tolerance`` once the base can stop in one period; a last
    command brings it to rest. It gives up ``stuck`` when no rollout survives or the base has neither moved
    :data:`STUCK_MOVE` m nor turned :data:`STUCK_TURN` rad in :data:`STUCK_TIME` s, and ``max_steps`` after
    ``max_steps`` periods.

    Returns
    -------
    Refined
        ``reason`` ``no_path`` (and no commands) when an end is lethal or the two are not connected.
    """
    p = params
    start, goal = np.asarray(start_pose, float), np.asarray(goal_pose, float)
    m = 3 if base.drive == "holonomic" else 2
    weights = {k: getattr(p, f"{k}_weight") for k in CRITICS}
    totals = dict.fromkeys(CRITICS, 0.0)
    poses, controls = [start], []
    if not connected(cmap, start[:2], goal[:2]):
        return _outcome(cmap, goal, poses, controls, m, p.dt, totals, False, "no_path")
    path = np.asarray(path, float).reshape(-1, 2)
    path_d, goal_d = _path_field(cmap, path), _goal_field(cmap, goal[:2])
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    goal_cost, goal_room = float(cmap.cost_at(goal[:2])), float(cmap._cells_at(goal[:2])[2])
    u_max = _limits(base, p)[1]
    n_sim = max(1, int(round(p.sim_time / p.dt)))
    pose, u = start, np.zeros(m)
    still, still_step = start, 0
    # the shim turns the base towards the path once, at the start (as nav2's does for each new path)
    rotate, aligning = False, True
    for step in range(p.max_steps):
        xy_err, yaw_err = float(np.linalg.norm(pose[:2] - goal[:2])), float(abs(wrap_angle(pose[2] - goal[2])))
        rest = _rest(base, u)
        if xy_err <= p.xy_tolerance and yaw_err <= p.yaw_tolerance and _feasible(base, p, rest[None], u)[0]:
            if np.any(rest != u):
                controls.append(rest)
                poses.append(pose)
            return _outcome(cmap, goal, poses, controls, m, p.dt, totals, True, "")
        if np.linalg.norm(pose[:2] - still[:2]) >= STUCK_MOVE or abs(wrap_angle(pose[2] - still[2])) >= STUCK_TURN:
            still, still_step = pose, step
        elif (step - still_step) * p.dt >= STUCK_TIME:
            return _outcome(cmap, goal, poses, controls, m, p.dt, totals, False, "stuck")
        near = float(goal_d(pose[:2])) <= p.terminal_distance
        # latched, as nav2's stateful goal checker does: once there the base turns on the spot, and the few mm
        # it drifts while braking do not send it back to closing in (where it would circle the goal)
        rotate = rotate or (base.drive != "ackermann" and xy_err <= p.xy_tolerance)
        shim = None
        if aligning:
            heading = _path_heading(path, along, pose[:2], p.shim_lookahead)
            aligning = (base.drive == "differential" and not near
                        and abs(wrap_angle(heading - pose[2])) > p.shim_angle)
            shim = heading if aligning else None
        ramps = _ramp(base, p, u, _targets(base, p, u, rotate or shim is not None), n_sim)
        cand = ramps[:, 0]
        traj = simulate_batch(base, pose, ramps, p.dt)
        ahead, end = traj[:, 1:, :2], traj[:, -1]
        free, cost, distance = cmap._cells_at(ahead)
        valid = free.all(axis=1) & _feasible(base, p, cand, u)
        if not valid.any():
            return _outcome(cmap, goal, poses, controls, m, p.dt, totals, False, "stuck")
        heading = np.stack([np.cos(end[:, 2]), np.sin(end[:, 2])], axis=1)
        fwd = end[:, :2] + (0.0 if near else p.forward_point) * heading
        none = np.zeros(len(cand))
        # near the goal the base may come as close to obstacles as the goal itself is: asking for more would
        # hold it off the goal where the pull of the terminal critic balances the push of these two
        keep = min(p.clearance + cmap.radius, goal_room) if near else p.clearance + cmap.radius
        values = {
            "path": 0.5 * (path_d(end[:, :2]) + path_d(fwd)),
            "goal": none if near else 0.5 * (goal_d(end[:, :2]) + goal_d(fwd)),
            "obstacle": np.maximum(0.0, cost.max(axis=1) - goal_cost) if near else cost.max(axis=1),
            "clearance": np.maximum(0.0, keep - distance.min(axis=1)),
            "smoothness": np.linalg.norm((cand - u) / u_max, axis=1),
            "terminal": _terminal(base, p, pose, end, goal, rotate) if near or rotate else none,
        }
        if shim is not None:
            # turning on the spot towards the path: only how far from its heading a rollout ends counts
            values = dict.fromkeys(values, none)
            values["terminal"] = np.abs(wrap_angle(end[:, 2] - shim))
            values["smoothness"] = np.linalg.norm((cand - u) / u_max, axis=1)
        score = sum(weights[k] * v for k, v in values.items())
        k = int(np.argmin(np.where(valid, score, np.inf)))
        for name, v in values.items():
            totals[name] += weights[name] * float(v[k])
        u, pose = cand[k], traj[k, 1]
        controls.append(u)
        poses.append(pose)
    return _outcome(cmap, goal, poses, controls, m, p.dt, totals, False, "max_steps")


def plan(base: BaseModel, cmap: Costmap, start_pose, goal_pose, params: DwbParams = DwbParams()) -> Refined:
    """:func:`astar` from ``start_pose`` to ``goal_pose`` (3,) then :func:`refine` along its path.

    An Ackermann base's path ends with a straight run along the goal's heading over its turning radius
    (``wheelbase / tan(max_steer)``) when that run is free. ``reason`` ``no_path`` (no commands) when A* finds
    no path.
    """
    start, goal = np.asarray(start_pose, float), np.asarray(goal_pose, float)
    path = None
    if base.drive == "ackermann":
        # a car cannot turn on the spot: a path arriving from the side would leave it facing the wrong way
        lead = goal[:2] - base.wheelbase / math.tan(base.max_steer) * np.array([math.cos(goal[2]), math.sin(goal[2])])
        if _swept(cmap, _line(lead, goal[:2], cmap.grid.resolution))[0]:
            path = astar(cmap, start[:2], lead)
            path = None if path is None else np.vstack([path, goal[None, :2]])
    if path is None:
        path = astar(cmap, start[:2], goal[:2])
    if path is None:
        return _outcome(cmap, goal, [start], [], 3 if base.drive == "holonomic" else 2, params.dt,
                        dict.fromkeys(CRITICS, 0.0), False, "no_path")
    return refine(base, cmap, path, start, goal, params)
