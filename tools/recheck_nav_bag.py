"""Re-check retained navigation poses from bags, independently of the validation that kept them.

    .venv/bin/python tools/recheck_nav_bag.py BAG_FOLDER [PER_BAG] [EMBODIMENT]

For every scene's bags under BAG_FOLDER (what `aa bench --out` or `aa annotate --out` writes), a seeded
random sample of at most PER_BAG (default 20) retained ``navigation`` candidates is read from the bag and
checked in a fresh world built from the scene file the banks name:

- collision-free: the robot at *every* pose of the stored path (the validation checks every other one),
  no link touching and each keeping the validation's clearance;
- connected: the stored path starts at the candidate's start, no step between two of its poses is longer
  than the base can drive in one control period, every pose stands on a traversable cell of a costmap
  computed again from the scene, and it ends within the goal checker's tolerance of the goal;
- reachable: the arm's IK reaches the target point from the path's last pose (a base without an arm: its
  origin within ``reach_distance``).

Prints each criterion's and all three's rate per bag and over all.
"""
import pathlib
import random
import sys

import numpy as np

from aa_core.assets.loading import load_asset
from aa_core.embodiment import load_embodiment
from aa_core.skills import get
from aa_core.skills.navigation.generation import goal_of, path_poses, start_of
from aa_core.skills.navigation.types import wrap_angle
from bag_banks import retained_once

CRITERIA = ("collision_free", "connected", "reachable")


def recheck(candidates, asset, view, world) -> list:
    """(collision_free, connected, reachable) of each candidate, in a world that holds ``asset``."""
    from aa_core.skills.navigation.maps import scene_maps
    from aa_core.skills.navigation.generation import body_map
    from aa_core.skills.navigation.planning import costmap

    m, v, base = view.maps, view.validation, view.robot.base
    # the costmap from the scene again, not from any cache the annotation used
    maps = scene_maps(asset, resolution=m.resolution, bands=m.bands, subsamples=m.subsamples)
    cmap = costmap(body_map(maps, m.body), base.radius, m.inflation)
    dt = view.planning.dt
    step = base.max_speed * dt * 1.01 + 1e-6     # the base origin moves at most max_speed
    out = []
    for c in candidates:
        poses, goal = path_poses(c), goal_of(c)
        drive = world.drive(poses, v.clearance, 1)
        jumps = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)
        end = poses[-1]
        connected = bool(np.allclose(poses[0], start_of(c), atol=1e-6)
                         and (jumps <= step).all() and cmap.free(poses[:, :2]).all()
                         and np.linalg.norm(end[:2] - goal[:2]) <= v.xy_tolerance
                         and abs(float(wrap_angle(end[2] - goal[2]))) <= v.yaw_tolerance)
        target = np.asarray(c.target.points[2], float)
        if view.robot.arm is not None:
            reachable = world.reach(end, target[None, :]).reached
        else:
            reachable = float(np.linalg.norm(end[:2] - target[:2])) <= v.reach_distance
        out.append((not drive.collided and drive.clearance_ok, connected, bool(reachable)))
    return out


def main(folder: str, per_bag: int = 20, embodiment: str = "fetch") -> int:
    from aa_core.skills.navigation.world import NavWorld

    view = get("navigation").configure(load_embodiment(embodiment))
    rows = []
    bags = sorted(p.parent for p in pathlib.Path(folder).rglob("metadata.yaml"))
    with NavWorld(view.robot) as world:
        for bag, banks, retained in retained_once(bags, "navigation", view.name):
            sample = random.Random(0).sample(retained, min(per_bag, len(retained)))
            asset = load_asset(banks[0].asset_uri)
            world.set_scene(asset)
            got = recheck(sample, asset, view, world)
            rows += got
            print(f"{bag.name}: " + ", ".join(f"{name} {sum(g[k] for g in got)}/{len(got)}"
                                              for k, name in enumerate(CRITERIA))
                  + f", all three {sum(all(g) for g in got)}/{len(got)} (of {len(retained)} retained)", flush=True)
    n = max(len(rows), 1)
    for k, name in enumerate(CRITERIA):
        print(f"{name}: {sum(g[k] for g in rows)}/{len(rows)} = {100 * sum(g[k] for g in rows) / n:.1f}%")
    print(f"all three: {sum(all(g) for g in rows)}/{len(rows)} = {100 * sum(all(g) for g in rows) / n:.1f}%")
    return 0 if rows else 1


if __name__ == "__main__":
    args = sys.argv[1:]
    if not args:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    sys.exit(main(args[0], *([int(args[1])] if len(args) > 1 else []), *args[2:3]))
