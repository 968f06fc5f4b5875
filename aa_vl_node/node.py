"""aa_vl_node: /aa/ground_asset -> normalised asset + anchors."""
from __future__ import annotations

from rclpy.node import Node

from aa_core.asset_loading import load_asset
from aa_interfaces.srv import GroundAsset
from aa_ros import qos
from aa_ros.conversions import anchor_msg, asset_msg
from aa_ros.spin import answer_errors, run_node

from .anchors import part_anchors


class VlNode(Node):
    def __init__(self):
        super().__init__("aa_vl_node")
        self.create_service(GroundAsset, qos.GROUND_SERVICE, answer_errors(self, self._ground))
        self.get_logger().info("ready")

    def _ground(self, request: GroundAsset.Request, response: GroundAsset.Response):
        asset = load_asset(request.asset_uri)
        anchors = part_anchors(asset)
        response.success = True
        response.message = f"{asset.name}: {len(asset.collision_parts)} parts" + (
            f"; warnings: {'; '.join(asset.warnings)}" if asset.warnings else "")
        response.asset = asset_msg(asset)
        response.anchors = [anchor_msg(a) for a in anchors]
        return response


def main(args=None):
    run_node(VlNode, args=args)


if __name__ == "__main__":
    main()
