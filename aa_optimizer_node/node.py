"""aa_optimizer_node: one worker of the optimizer pool -> templated, collision-checked candidates.

Serves /aa/optimizers/<worker_id>/optimize_candidates; the coordinator shards
candidates over every worker on the ROS domain by that name pattern, as it does
over the validators, so optimizers started on other hosts join the pool by
starting this node. Each candidate goes through its skill's template
(``Skill.optimize``; a pairwise skill's also gets the request's passive partner);
what a skill needs per embodiment (its collision model) is built once and kept.
"""
from __future__ import annotations

import logging
import threading

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup

from aa_core import skills
from aa_core.errors import ConfigError
from aa_interfaces.srv import OptimizeCandidates
from aa_ros import qos
from aa_ros.base import AANode
from aa_ros.conversions import asset_from_msg, candidates_from_msg, candidates_msg, partner_from_msg
from aa_ros.spin import answer_errors, run_node


class OptimizerNode(AANode):
    def __init__(self):
        super().__init__("aa_optimizer_node")
        self.worker_id = self.worker_id_parameter()
        self.config_dir = self.config_dir_parameter()
        self._models = {}
        self._log = logging.getLogger(self.get_name())
        self._lock = threading.Lock()
        # One optimization at a time: the pool counts a worker as one core. Its own group keeps
        # the parameter services answering meanwhile.
        self.create_service(OptimizeCandidates, qos.optimizer_service(self.worker_id),
                            answer_errors(self, self._optimize),
                            callback_group=MutuallyExclusiveCallbackGroup())
        self.get_logger().info(f"optimizer {self.worker_id} ready")

    def _model(self, skill, emb):
        with self._lock:
            key = (skill.name, emb.name)
            if key not in self._models:
                self._models[key] = skill.optimizer_model(emb)
            return self._models[key]

    def _optimize(self, request, response):
        emb_file = self.embodiment(request.embodiment)
        candidates = candidates_from_msg(request.candidates)
        asset = asset_from_msg(request.asset)
        partner = partner_from_msg(request.partner)
        plan = [(skills.get(name), name) for name in dict.fromkeys(c.skill for c in candidates)]
        for skill, name in plan:
            if skill.pairwise and partner is None:
                raise ConfigError(f"skill {name} is pairwise: the request carries no partner")
        out = [None] * len(candidates)
        for skill, name in plan:
            emb = skill.configure(emb_file)
            idx = [i for i, c in enumerate(candidates) if c.skill == name]
            mine = [candidates[i] for i in idx]
            if skill.pairwise:
                done = skill.optimize(mine, asset, emb, self._model(skill, emb), self._log, partner=partner)
            else:
                # called exactly as before pairwise skills existed: their signature need not change
                done = skill.optimize(mine, asset, emb, self._model(skill, emb), self._log)
            for i, c in zip(idx, done):
                out[i] = c
        response.success = True
        response.candidates = candidates_msg(out)
        return response


def main(args=None):
    run_node(OptimizerNode, args=args)


if __name__ == "__main__":
    main()
