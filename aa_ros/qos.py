"""Every QoS profile and name of the graph, chosen in one place."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

NAMESPACE = "/aa"
ANNOTATE_SERVICE = f"{NAMESPACE}/annotate_asset"
ANNOTATE_ACTION = f"{NAMESPACE}/annotate"
GROUND_SERVICE = f"{NAMESPACE}/ground_asset"
OPTIMIZE_SERVICE = f"{NAMESPACE}/optimize_candidates"
# Each validator serves VALIDATOR_PREFIX/<worker>/validate_candidates; the
# coordinator discovers the pool from the ROS graph by this pattern.
VALIDATOR_PREFIX = f"{NAMESPACE}/validators"
VALIDATOR_SERVICE_SUFFIX = "validate_candidates"
BANK_TOPIC = f"{NAMESPACE}/candidate_banks"
MARKER_TOPIC = f"{NAMESPACE}/markers"
ANNOTATION_TOPIC = f"{NAMESPACE}/annotations"
ROLLOUT_TOPIC = f"{NAMESPACE}/rollouts"

# Banks are latched data: late subscribers still get the recent banks.
BANK_QOS = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Language and visual annotations (one per asset, with the fused cloud): latched, fewer kept.
ANNOTATION_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
MARKER_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


def validator_service(worker: str) -> str:
    return f"{VALIDATOR_PREFIX}/{worker}/{VALIDATOR_SERVICE_SUFFIX}"
