"""``navigation``: base poses from which a mobile manipulator can act on each object and movable part of a scene.

Stages: the paper's approach poses per scene anchor (:mod:`.generation`,
:mod:`.approach`), an A* path on the inflated base map refined by a
DWB-style rollout optimizer under the embodiment's base model
(:mod:`.optimization`, :mod:`.planning`), the robot driven along the refined
path in PyBullet and its arm's IK at the goal (:mod:`.validation`,
:mod:`.world`). A bank is per scene anchor (``<prefix>/scene/<object>[/<joint>]``),
its poses in the scene's frame (the map frame).
"""
from __future__ import annotations

import logging
import pathlib
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from aa_core.embodiment import EmbodimentFile
from aa_core.grounding.anchoring import AnchorLabels
from aa_core.schema import Asset, Candidate, Pose
from aa_core.skills.navigation.config import NavView, nav_view
from aa_core.skills.navigation.generation import (AFFORDANCE, goal_of, generate_navigation, objective, path_poses,
                                                  value)
from aa_core.skills.navigation.optimization import optimize_navigation
from aa_core.skills.skill import PaperFigures, RolloutRobot, Skill, finite_metric


class Navigation(Skill):
    name = "navigation"
    end_effectors = 1
    affordances = (AFFORDANCE,)
    # the paper's audited-suite row; it gives no cluster count
    paper = PaperFigures(pass_rate=58.7, ready_rate=94.2, ann_per_min=300, accept_per_ready=950, exec_rate=96.5)
    # a base pose turned 180 deg faces away from its target: not the same candidate
    symmetric_hand = False
    on_scenes = True
    # a plan is tens of milliseconds: a batch of 64 is a few seconds
    optimize_batch = 64
    executor = "aa_core.skills.navigation.executor:EpisodeRunner"

    def configure(self, emb: EmbodimentFile) -> NavView:
        return nav_view(emb, self.name)

    def generate(self, asset: Asset, emb: NavView, budget: int, seed: int, anchors: Optional[AnchorLabels],
                 logger: logging.Logger) -> List[Candidate]:
        return generate_navigation(asset, emb, budget, seed, anchors.anchor_ids if anchors else (), logger)

    def optimizer_model(self, emb: NavView) -> None:
        # the scene's maps are cached per asset (generation.scene_of); nothing per embodiment to build
        return None

    def optimize(self, candidates: Sequence[Candidate], asset: Asset, emb: NavView, model: Any,
                 logger: logging.Logger) -> List[Candidate]:
        return optimize_navigation(candidates, asset, emb, logger)

    def world(self, emb: NavView, logger: logging.Logger):
        from aa_core.skills.navigation.validation import NavSkillWorld

        return NavSkillWorld(emb, logger)

    def validate(self, world, candidates: Sequence[Candidate], validator: str, emb: NavView) -> List[Candidate]:
        from aa_core.skills.navigation.validation import validate_navigation

        return validate_navigation(world, candidates, validator, emb)

    def rollout_robot(self, emb: NavView) -> RolloutRobot:
        """The whole mobile manipulator, its URDF's root at the world origin (the executor drives its base joints)."""
        from aa_core.errors import ConfigError
        from aa_core.skills.navigation.executor import DROP_AFTER, root_pose

        if emb.robot.arm is None:
            raise ConfigError(f"embodiment {emb.name!r} ({emb.source}): the base {emb.robot.name!r} has no arm, so "
                              "there is nothing to reach from its poses: it cannot run rollouts")
        return RolloutRobot(urdf=emb.robot.urdf, root=root_pose(emb.robot), drop_after=DROP_AFTER)

    def ee_frame(self, emb: NavView) -> Tuple[str, Tuple[float, ...], Tuple[float, ...]]:
        """The base: its pose is the candidate's, x forward."""
        return emb.effector, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)

    def dedup_poses(self, c: Candidate) -> Tuple[Pose, ...]:
        return (c.params.ee_poses[0],)

    def rank_score(self, c: Candidate) -> float:
        """Room to spare along the way and a short drive; a close goal match and a reached target break ties."""
        clearance = min(finite_metric(c, "min_clearance"), 0.3)
        return float(clearance - 0.02 * finite_metric(c, "path_length") - finite_metric(c, "goal_xy_err")
                     - 0.1 * finite_metric(c, "goal_yaw_err") + 0.1 * finite_metric(c, "reached"))

    def published(self, asset: Asset, emb: NavView, banks: Sequence) -> List[Tuple[str, Any]]:
        """The scene's maps (``aa/maps/<name>``), then each retained candidate's goal and path."""
        from aa_core.skills.navigation.generation import scene_of

        _, maps, _ = scene_of(asset, emb)
        out: List[Tuple[str, Any]] = [(f"aa/maps/{name}", grid) for name, grid in maps.items()]
        for bank in banks:
            for c in bank.candidates:
                out.append(("aa/navigation/approach_poses", c.params.ee_poses[0]))
                out.append(("aa/navigation/paths", tuple(w.ee_poses[0] for w in c.trajectory)))
        return out

    def pictures(self, asset: Asset, emb: NavView, banks: Sequence, folder) -> List[Any]:
        """Each map of the scene (the layout with its objects named), and the retained poses and paths on the
        costmap's occupancy (what the base's body sweeps)."""
        from aa_core.skills.navigation.generation import body_map, scene_of
        from aa_core.skills.navigation.maps import approach_picture, map_pictures

        objects, maps, _ = scene_of(asset, emb)
        kept = [c for b in banks for c in b.candidates]
        return map_pictures(maps, objects, folder) + [approach_picture(
            body_map(maps, emb.maps.body), np.array([goal_of(c) for c in kept]).reshape(-1, 3),
            [path_poses(c)[:, :2] for c in kept], pathlib.Path(folder) / "approach_poses.png")]

    def record(self, c: Candidate) -> Dict[str, Any]:
        v = c.validation
        goal = goal_of(c)
        return {"primitive": c.sub_skill, "goal": {"x": goal[0], "y": goal[1], "yaw": goal[2]},
                "approach_face": int(value(c, "side")), "face_centre": list(c.target.points[1]),
                "face_normal": list(c.target.normals[0]), "target_point": list(c.target.points[2]),
                "standoff": value(c, "standoff"), "yaw_offset": value(c, "yaw_offset"),
                "projected_by": value(c, "shift"), "path": path_poses(c)[:, :2].tolist(),
                "objective": objective(c),
                **{k: v.metric(k, None) for k in ("min_clearance", "goal_xy_err", "goal_yaw_err", "reach_err",
                                                  "reached", "path_length")}}

    def sketch(self, c: Candidate, emb: NavView) -> List[np.ndarray]:
        """An arrow at the goal pose (the base's heading), and the refined path, a little above the floor."""
        x, y, yaw = goal_of(c)
        z = 0.02
        head = np.array([x + 0.3 * np.cos(yaw), y + 0.3 * np.sin(yaw), z])
        barbs = [head - 0.1 * np.array([np.cos(yaw + s), np.sin(yaw + s), 0.0]) for s in (0.5, -0.5)]
        lines = [np.array([[x, y, z], head]), np.array([barbs[0], head, barbs[1]])]
        path = path_poses(c)
        if len(path):
            lines.append(np.column_stack([path[:, :2], np.full(len(path), z)]))
        return lines


SKILL = Navigation()
