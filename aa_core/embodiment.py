"""Embodiment parameter files (ROS 2 parameter YAML) read into validated dataclasses."""
from __future__ import annotations

import pathlib
from dataclasses import dataclass, fields
from typing import Tuple

import yaml

from .errors import ConfigError

CONFIG_DIR = pathlib.Path(__file__).resolve().parent.parent / "config"


@dataclass(frozen=True)
class Gripper:
    name: str
    urdf: str
    ee_link: str
    finger_joints: Tuple[str, ...]
    tcp_offset: Tuple[float, float, float]
    approach_axis: Tuple[float, float, float]
    closing_axis: Tuple[float, float, float]
    max_width: float
    finger_length: float
    finger_force: float


@dataclass(frozen=True)
class LiftProtocol:
    protocol: str
    lateral_friction: float
    time_step: float
    finger_open: float
    pregrasp_distance: float
    approach_steps: int
    close_steps: int
    hold_steps: int
    lift_height: float
    lift_steps: int
    pass_lift: float


@dataclass(frozen=True)
class GraspGeneration:
    surface_samples: int
    local_frame_k: int
    max_anchors: int
    nms_radius: float
    rolls: int
    friction_cone_deg: float
    min_width: float
    width_margin: float


@dataclass(frozen=True)
class Augmentation:
    max_parents: int
    perturbations_per_grasp: int
    symmetry_copies: int


@dataclass(frozen=True)
class Embodiment:
    gripper: Gripper
    validation: LiftProtocol
    generation: GraspGeneration
    augmentation: Augmentation
    source: str

    @property
    def name(self) -> str:
        return self.gripper.name


def read_ros_params(path: pathlib.Path) -> dict:
    """Merge the ``ros__parameters`` blocks of every node section in a ROS 2 parameter file."""
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read parameter file {path}: {exc}") from exc
    if not isinstance(doc, dict):
        raise ConfigError(f"parameter file {path} is not a mapping of node names")
    params: dict = {}
    for node_name, section in doc.items():
        if not isinstance(section, dict) or "ros__parameters" not in section:
            raise ConfigError(f"{path}: section {node_name!r} has no ros__parameters")
        params.update(section["ros__parameters"] or {})
    return params


def _build(cls, block: dict, where: str):
    if not isinstance(block, dict):
        raise ConfigError(f"{where}: expected a mapping")
    names = {f.name: f for f in fields(cls)}
    missing = sorted(set(names) - set(block))
    unknown = sorted(set(block) - set(names))
    if missing or unknown:
        raise ConfigError(f"{where}: missing {missing}, unknown {unknown}")
    values = {}
    for name, f in names.items():
        value = block[name]
        try:
            if f.type in ("float",):
                value = float(value)
            elif f.type in ("int",):
                if float(value) != int(value):
                    raise ValueError("not an integer")
                value = int(value)
            elif f.type.startswith("Tuple"):
                value = tuple(float(v) if "float" in f.type else str(v) for v in value)
            else:
                value = str(value)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}.{name}: bad value {value!r} ({exc})") from exc
        values[name] = value
    return cls(**values)


def _check(emb: Embodiment) -> None:
    g, v, gen = emb.gripper, emb.validation, emb.generation
    where = emb.source
    positive = {
        "embodiment.max_width": g.max_width, "embodiment.finger_force": g.finger_force,
        "embodiment.finger_length": g.finger_length, "validation.time_step": v.time_step,
        "validation.lateral_friction": v.lateral_friction, "validation.lift_height": v.lift_height,
        "validation.lift_steps": v.lift_steps, "validation.close_steps": v.close_steps,
        "generation.surface_samples": gen.surface_samples, "generation.max_anchors": gen.max_anchors,
        "generation.rolls": gen.rolls, "generation.nms_radius": gen.nms_radius,
    }
    for name, value in positive.items():
        if not value > 0:
            raise ConfigError(f"{where}: {name} must be > 0, got {value}")
    for name, vec in (("approach_axis", g.approach_axis), ("closing_axis", g.closing_axis)):
        if len(vec) != 3 or abs(sum(c * c for c in vec) - 1.0) > 1e-6:
            raise ConfigError(f"{where}: embodiment.{name} must be a unit 3-vector, got {vec}")
    a = emb.augmentation
    if min(a.max_parents, a.perturbations_per_grasp, a.symmetry_copies) < 0:
        raise ConfigError(f"{where}: augmentation counts must be >= 0")
    if gen.local_frame_k < 3:
        raise ConfigError(f"{where}: generation.local_frame_k must be >= 3, got {gen.local_frame_k}")
    if len(g.tcp_offset) != 3:
        raise ConfigError(f"{where}: embodiment.tcp_offset must have 3 values")
    if not 0 < v.pass_lift <= v.lift_height:
        raise ConfigError(f"{where}: validation.pass_lift must be in (0, lift_height]")
    if not 0 < 2 * v.finger_open <= g.max_width + 1e-9:
        raise ConfigError(f"{where}: validation.finger_open must be in (0, max_width / 2]")


def load_embodiment(name: str, config_dir: pathlib.Path = CONFIG_DIR) -> Embodiment:
    """Read ``config_dir/embodiments/<name>.yaml``.

    Raises
    ------
    ConfigError
        Unknown embodiment name or a malformed / out-of-range file.
    """
    emb_dir = pathlib.Path(config_dir) / "embodiments"
    known = sorted(p.stem for p in emb_dir.glob("*.yaml"))
    if name not in known:
        raise ConfigError(f"unknown embodiment {name!r}; known: {', '.join(known) or 'none'}")
    path = emb_dir / f"{name}.yaml"
    params = read_ros_params(path)
    for key in ("embodiment", "validation", "generation", "augmentation"):
        if key not in params:
            raise ConfigError(f"{path}: no {key!r} block")
    emb = Embodiment(
        gripper=_build(Gripper, params["embodiment"], f"{path}: embodiment"),
        validation=_build(LiftProtocol, params["validation"], f"{path}: validation"),
        generation=_build(GraspGeneration, params["generation"], f"{path}: generation"),
        augmentation=_build(Augmentation, params["augmentation"], f"{path}: augmentation"),
        source=str(path),
    )
    _check(emb)
    return emb


def resolve_data_uri(uri: str) -> pathlib.Path:
    """Turn ``pybullet_data://rel/path`` into a file path; other strings are paths."""
    prefix = "pybullet_data://"
    if uri.startswith(prefix):
        import pybullet_data

        return pathlib.Path(pybullet_data.getDataPath()) / uri[len(prefix):]
    return pathlib.Path(uri)
