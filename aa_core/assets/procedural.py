"""Seeded articulated assets from scene-synthesizer's procedural classes, exported to URDF.

Each kind (:data:`KINDS`) is one of scene-synthesizer's procedural assets
with its outer dimensions drawn from a seed, within :data:`SPREAD` of the
class's own defaults (scene-synthesizer's defaults are real kitchen furniture
sizes); drawer/door layouts and handle sides are drawn from the same seed.
:func:`export` writes ``<folder>/<kind>_<seed>/<kind>_<seed>.urdf`` with the
meshes it needs beside it. The same (kind, seed) writes the same file.
"""
from __future__ import annotations

import inspect
import pathlib
from typing import Dict

import numpy as np

from aa_core.errors import ConfigError

# outer dimensions are the class default times a factor drawn in [1 - SPREAD, 1 + SPREAD]
SPREAD = 0.15
# (width, depth, height) of the classes that have no defaults: kitchen cabinet sizes
BASE = {"CabinetAsset": (0.5, 0.45, 0.6), "RecursivelyPartitionedCabinetAsset": (0.8, 0.45, 0.9)}


def _cabinet(pa, rng, dims):
    doors = ("door_left", "door_right")
    lower = str(rng.choice(("drawer",) + doors))
    return pa.CabinetAsset(**dims, compartment_mask=[[0], [1]], compartment_types=["drawer", lower])


def _partitioned(pa, rng, dims):
    return pa.RecursivelyPartitionedCabinetAsset(**dims, seed=int(rng.integers(2 ** 31)))


def _microwave(pa, rng, dims):
    return pa.MicrowaveAsset(**dims, handle_left=bool(rng.integers(2)))


def _refrigerator(pa, rng, dims):
    return pa.RefrigeratorAsset(**dims, handle_left=bool(rng.integers(2)))


def _dishwasher(pa, rng, dims):
    # the class refuses a handle longer than the door is wide (its default handle is 0.66 m)
    return pa.DishwasherAsset(**dims, handle_length=0.8 * dims["width"])


def _plain(name):
    return lambda pa, rng, dims: getattr(pa, name)(**dims)


# kind -> (scene-synthesizer class, builder); classes without default dimensions get BASE's (m)
KINDS: Dict[str, tuple] = {
    "cabinet": ("CabinetAsset", _cabinet),
    "partitioned_cabinet": ("RecursivelyPartitionedCabinetAsset", _partitioned),
    "microwave": ("MicrowaveAsset", _microwave),
    "refrigerator": ("RefrigeratorAsset", _refrigerator),
    "dishwasher": ("DishwasherAsset", _dishwasher),
    "wall_cabinet": ("WallCabinetAsset", _plain("WallCabinetAsset")),
    "base_cabinet": ("BaseCabinetAsset", _plain("BaseCabinetAsset")),
    "range": ("RangeAsset", _plain("RangeAsset")),                  # an oven door above a drawer
    "sink_cabinet": ("SinkCabinetAsset", _plain("SinkCabinetAsset")),
}


def _dimensions(cls, rng: np.random.Generator) -> dict:
    defaults = dict(zip(("width", "depth", "height"), BASE.get(cls.__name__, ())))
    defaults.update({k: p.default for k, p in inspect.signature(cls.__init__).parameters.items()
                     if k in ("width", "depth", "height") and isinstance(p.default, (int, float))})
    return {k: float(v) * float(rng.uniform(1.0 - SPREAD, 1.0 + SPREAD)) for k, v in sorted(defaults.items())}


def export(kind: str, seed: int, folder) -> pathlib.Path:
    """Write the (``kind``, ``seed``) asset under ``folder``; its URDF path.

    Raises
    ------
    ConfigError
        Unknown kind.
    """
    if kind not in KINDS:
        raise ConfigError(f"unknown procedural kind {kind!r}; kinds: {', '.join(KINDS)}")
    import scene_synthesizer as synth
    import scene_synthesizer.procedural_assets as pa

    class_name, build = KINDS[kind]
    rng = np.random.default_rng([int(seed), sum(map(ord, kind))])
    name = f"{kind}_{seed}"
    out = pathlib.Path(folder) / name
    out.mkdir(parents=True, exist_ok=True)
    asset = build(pa, rng, _dimensions(getattr(pa, class_name), rng))
    scene = synth.Scene()
    scene.add_object(asset, obj_id=kind)
    path = out / f"{name}.urdf"
    scene.export(str(path))
    return path
