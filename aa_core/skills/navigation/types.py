"""The data the navigation skill's parts hand each other: grid maps, base models, robot descriptions.

Pure data (numpy arrays and frozen dataclasses), no ROS and no PyBullet: the
maps (:mod:`.maps`), the planners (:mod:`.planning`), the candidate
construction (:mod:`.candidates`) and the PyBullet world (:mod:`.world`)
all speak in these. Conventions: the scene's frame is the map frame (REP
103: x forward, y left, z up, metres, radians); a base pose is
``(x, y, yaw)``; grids are indexed ``[row, col]`` with row along +y and col
along +x, cell ``(r, c)`` covering ``[x0 + c res, x0 + (c + 1) res) x
[y0 + r res, y0 + (r + 1) res)``, as ``nav_msgs/OccupancyGrid`` lays out its data.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Tuple

import numpy as np

from aa_core.errors import ConfigError

FREE, OCCUPIED, UNKNOWN = 0, 100, -1          # nav_msgs/OccupancyGrid cell values
DRIVES = ("differential", "holonomic", "ackermann")


def wrap_angle(a):
    """``a`` (rad, scalar or array) wrapped into [-pi, pi)."""
    return (np.asarray(a, float) + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True, eq=False)
class GridMap:
    """A 2D grid over the scene's floor (an occupancy grid, or a label image for the layout map).

    Attributes
    ----------
    name : str
        What it shows: ``"base"``, ``"arm"``, ``"head"`` (occupancy within a
        height band), ``"layout"`` (object instance per cell), ``"floor_plan"``
        (walls and fixed structure only), ``"walls"``.
    data : (rows, cols) int array
        Occupancy maps: :data:`FREE`, :data:`OCCUPIED` or :data:`UNKNOWN`
        (int8). The layout map: the instance index per cell (into
        ``labels``), -1 for none (int16).
    resolution : float
        m per cell side.
    origin : (2,) float
        ``(x0, y0)``: the map-frame corner of cell (0, 0).
    band : (2,) float
        ``(z_low, z_high)`` m of the geometry an occupancy map counts; (0, 0) for label maps.
    labels : tuple of str
        The layout map's instance names (index = cell value); empty otherwise.
    """

    name: str
    data: np.ndarray
    resolution: float
    origin: Tuple[float, float]
    band: Tuple[float, float] = (0.0, 0.0)
    labels: Tuple[str, ...] = ()

    def __post_init__(self):
        if self.resolution <= 0 or np.ndim(self.data) != 2:
            raise ConfigError(f"GridMap {self.name!r}: needs a 2D array and a positive resolution")

    @property
    def shape(self) -> Tuple[int, int]:
        return tuple(np.shape(self.data))

    def cell_of(self, xy) -> np.ndarray:
        """(..., 2) int ``(row, col)`` of map-frame points ``xy`` (..., 2); may be outside the grid."""
        xy = np.asarray(xy, float)
        cr = np.floor((xy - np.asarray(self.origin, float)) / self.resolution).astype(np.int64)
        return cr[..., ::-1]

    def centre_of(self, rc) -> np.ndarray:
        """(..., 2) float map-frame centres of cells ``rc`` (..., 2) ``(row, col)``."""
        rc = np.asarray(rc, float)
        return np.asarray(self.origin, float) + (rc[..., ::-1] + 0.5) * self.resolution

    def inside(self, rc) -> np.ndarray:
        rc = np.asarray(rc)
        rows, cols = self.shape
        return (rc[..., 0] >= 0) & (rc[..., 0] < rows) & (rc[..., 1] >= 0) & (rc[..., 1] < cols)


@dataclass(frozen=True)
class BaseModel:
    """How a mobile base moves and how much room it takes.

    Attributes
    ----------
    drive : str
        One of :data:`DRIVES`. Controls: differential ``(v, w)``, holonomic
        ``(vx, vy, w)`` (body frame), Ackermann ``(v, steer)``.
    radius : float
        m, the circle about the base origin that holds the base's footprint
        (what the maps are inflated by).
    max_speed, max_yaw_rate : float
        m/s along the body's x (and |v| of a holonomic base), rad/s.
    max_accel, max_yaw_accel : float
        m/s^2, rad/s^2.
    wheelbase, max_steer : float
        Ackermann only: m between the axles (the base origin on the rear
        axle), rad of the steering angle's limit; 0 for the other drives.
    reverse : bool
        Whether the base may drive backwards.
    """

    drive: str
    radius: float
    max_speed: float
    max_yaw_rate: float
    max_accel: float
    max_yaw_accel: float
    wheelbase: float = 0.0
    max_steer: float = 0.0
    reverse: bool = True

    def __post_init__(self):
        if self.drive not in DRIVES:
            raise ConfigError(f"base drive must be one of {', '.join(DRIVES)}, got {self.drive!r}")
        for name in ("radius", "max_speed", "max_yaw_rate", "max_accel", "max_yaw_accel"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"base {name} must be > 0, got {getattr(self, name)}")
        if self.drive == "ackermann" and not (self.wheelbase > 0 and 0 < self.max_steer < np.pi / 2):
            raise ConfigError("an ackermann base needs wheelbase > 0 and 0 < max_steer < pi/2")


@dataclass(frozen=True)
class ArmReach:
    """The arm a mobile manipulator reaches its target with from a base pose (None for a bare base).

    Attributes
    ----------
    joints : tuple of str
        The URDF's joints IK may move (torso and arm), in order.
    ee_link : str
        The link whose position must reach the target.
    tolerance : float
        m between the end effector and the target that counts as reached.
    approach_axis : tuple of float
        The end-effector link's axis a hand acts along (a gripper's fingers point along it), unit; reaches
        try it pointing the way the target asks first. Empty: position only.
    """

    joints: Tuple[str, ...]
    ee_link: str
    tolerance: float = 0.02
    approach_axis: Tuple[float, ...] = ()


@dataclass(frozen=True)
class Robot:
    """A mobile robot as the validation world loads it.

    Attributes
    ----------
    name : str
    urdf : str
        Path (or ``pybullet_data://`` / ``aa_assets://`` URI) of the whole robot.
    base : BaseModel
    base_height : float
        m, z of the base origin when it stands on the floor.
    base_yaw : float
        rad, the URDF base frame's yaw relative to the direction the base drives (x forward: 0).
    arm : ArmReach, optional
    """

    name: str
    urdf: str
    base: BaseModel
    base_height: float = 0.0
    base_yaw: float = 0.0
    arm: Optional[ArmReach] = None
    home: Tuple[Tuple[str, float], ...] = field(default=())   # (joint, position) set before driving
