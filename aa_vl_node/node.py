"""aa_vl_node: /aa/ground_asset -> normalised asset, language and visual annotations, anchors."""
from __future__ import annotations

import logging


from aa_core.assets.isolated import load_untrusted
from aa_core.grounding.fused_cloud import CloudConfig
from aa_core.grounding.ground import GroundingConfig, ground
from aa_core.grounding.language import backend_from_config
from aa_interfaces.msg import AssetAnnotation
from aa_interfaces.srv import GroundAsset
from aa_ros import params, qos
from aa_ros.base import AANode
from aa_ros.conversions import (anchor_msg, asset_msg, cloud_msg, keypoint_msg, language_msg, part_msg,
                                region_msg, scene_language_msg, symmetry_msg, joint_msg)
from aa_ros.spin import answer_errors, run_node


class VlNode(AANode):
    def __init__(self):
        super().__init__("aa_vl_node")
        p = self.param
        self._backend = backend_from_config({
            "backend": p("vlm.backend", "offline", "offline (no network, no weights) or openai"),
            "endpoint": p("vlm.endpoint", "", "OpenAI-compatible base URL, e.g. http://localhost:8000/v1"),
            "model": p("vlm.model", "", "model name the server serves, e.g. Qwen/Qwen2.5-VL-7B-Instruct"),
            "api_key_env": p("vlm.api_key_env", "", "environment variable holding the API key, if any"),
            "timeout": p("vlm.timeout", 60.0, "s per VLM request"),
        })
        cloud = CloudConfig(
            views=p("grounding.views", 8, "orbit views"),
            width=p("grounding.width", 320, "view width (px)"),
            height=p("grounding.height", 240, "view height (px)"),
            min_coverage=p("grounding.min_coverage", 0.95, "wanted fraction of mesh samples near the cloud"),
            coverage_eps=p("grounding.coverage_eps", 0.01, "coverage radius, fraction of the diagonal"),
            min_voxel_iou=p("grounding.min_voxel_iou", 0.8, "wanted voxel IoU of cloud and mesh"),
            max_extra_views=p("grounding.max_extra_views", 8, "next-best views added at most"),
            max_points=p("grounding.max_points", 80000, "fused cloud size after farthest point sampling"))
        self._roots = params.asset_roots(self, "folders assets may be read from; empty: any readable path")
        self._limits = params.load_limits(self)
        self._cfg = GroundingConfig(cloud=cloud, keypoints=p("grounding.keypoints", 32, "keypoints per asset"))
        self._core_log = logging.getLogger("aa_vl_node")
        self.create_service(GroundAsset, qos.GROUND_SERVICE, answer_errors(self, self._ground))
        self.get_logger().info(f"ready; language backend {self._backend.name}; asset roots "
                               f"{', '.join(map(str, self._roots.roots)) or 'any'}")

    def _ground(self, request: GroundAsset.Request, response: GroundAsset.Response):
        asset = load_untrusted(request.asset_uri, self._roots, self._limits, self._core_log)
        g = ground(asset, self._cfg, self._backend, logger=self._core_log)
        stamp = self.get_clock().now().to_msg()
        a = AssetAnnotation(asset_id=asset.asset_id, asset_uri=asset.uri,
                            language=language_msg(g.language), scene=scene_language_msg(g.scene),
                            parts=[part_msg(x) for x in g.parts],
                            keypoints=[keypoint_msg(x) for x in g.keypoints],
                            regions=[region_msg(x) for x in g.regions],
                            symmetries=[symmetry_msg(x) for x in g.symmetries],
                            anchors=[anchor_msg(x) for x in g.anchors],
                            joints=[joint_msg(j) for j in asset.joints],
                            cloud=cloud_msg(g.cloud.points, g.cloud.normals, g.labels, asset.frame_id, stamp),
                            coverage=float(g.cloud.coverage), coverage_eps=float(g.cloud.eps),
                            voxel_iou=float(g.cloud.voxel_iou), views=len(g.cloud.views),
                            extra_views=int(g.cloud.extra_views))
        a.header.frame_id, a.header.stamp = asset.frame_id, stamp
        response.success = True
        response.message = (f"{asset.name}: {len(g.parts)} parts ({', '.join(x.label for x in g.parts)}), "
                            f"{len(g.regions)} affordance regions, {len(g.keypoints)} keypoints, coverage "
                            f"{g.cloud.coverage:.3f}, language {g.language.backend} "
                            f"({g.language.rejected} answers rejected)"
                            + (f"; a {g.scene.room_type} scene with {len(g.scene.zones)} zones ({g.scene.backend})"
                               if g.scene.room_type else "")
                            + (f"; warnings: {'; '.join(asset.warnings)}" if asset.warnings else ""))
        response.asset = asset_msg(asset)
        response.anchors = a.anchors
        response.annotation = a
        return response


def main(args=None):
    run_node(VlNode, args=args)


if __name__ == "__main__":
    main()
