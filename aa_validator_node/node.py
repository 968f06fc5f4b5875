"""aa_validator_node: one PyBullet worker of the validator pool.

Serves /aa/validators/<worker_id>/validate_candidates; the coordinator finds
every worker on the ROS domain by that name pattern, so workers started on
other hosts join the pool by starting this node. Each candidate is simulated
in its skill's world (``Skill.world`` / ``Skill.validate``), kept per
(skill, embodiment) between requests; a pairwise skill's world also gets the
request's passive partner (``set_partner``).
"""
from __future__ import annotations

import logging
import threading

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup

from aa_core import skills
from aa_core.errors import ConfigError
from aa_interfaces.srv import ValidateCandidates
from aa_ros import qos
from aa_ros.base import AANode
from aa_ros.conversions import asset_from_msg, candidates_from_msg, candidates_msg, partner_from_msg
from aa_ros.spin import answer_errors, run_node


class ValidatorNode(AANode):
    def __init__(self):
        super().__init__("aa_validator_node")
        self.worker_id = self.worker_id_parameter()
        self.config_dir = self.config_dir_parameter()
        self._worlds = {}
        # One simulation per process: requests are served one at a time.
        self._lock = threading.Lock()
        self.create_service(ValidateCandidates, qos.validator_service(self.worker_id),
                            answer_errors(self, self._validate),
                            callback_group=MutuallyExclusiveCallbackGroup())
        self.get_logger().info(f"validator {self.worker_id} ready")

    def _world(self, skill, emb):
        """One world per (skill, embodiment), reused across requests."""
        key = (skill.name, emb.name)
        if key not in self._worlds:
            self._worlds[key] = skill.world(emb, logging.getLogger(self.get_name()))
        return self._worlds[key]

    def _validate(self, request, response):
        with self._lock:
            emb_file = self.embodiment(request.embodiment)
            candidates = candidates_from_msg(request.candidates)
            plan = [(skills.get(name), name) for name in dict.fromkeys(c.skill for c in candidates)]
            asset = asset_from_msg(request.asset)
            partner = partner_from_msg(request.partner)
            # refused before any skill simulates: a request that cannot be served wastes no work
            for skill, name in plan:
                if skill.pairwise and partner is None:
                    raise ConfigError(f"skill {name} is pairwise: the request carries no partner")
            out = [None] * len(candidates)
            for skill, name in plan:
                emb = skill.configure(emb_file)
                idx = [i for i, c in enumerate(candidates) if c.skill == name]
                world = self._world(skill, emb)
                world.set_object(asset)
                if skill.pairwise:
                    world.set_partner(partner)
                for i, c in zip(idx, skill.validate(world, [candidates[i] for i in idx], self.worker_id, emb)):
                    out[i] = c
        response.success = True
        response.candidates = candidates_msg(out)
        return response

    def destroy_node(self):
        for world in self._worlds.values():
            world.close()
        super().destroy_node()


def main(args=None):
    run_node(ValidatorNode, threads=2, args=args)


if __name__ == "__main__":
    main()
