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
COLLECT_ROLLOUTS_ACTION = f"{NAMESPACE}/collect_rollouts"
# s an action server keeps a finished goal's result for clients asking late. rclpy keeps 900 s,
# and an annotate result holds every bank of its asset: over a long batch that is tens of results.
ACTION_RESULT_TIMEOUT = 120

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
# Rollouts are the data a collection produces (one message per episode), not telemetry, so every
# one must arrive: RELIABLE. TRANSIENT_LOCAL on purpose: a trainer, recorder or test that
# subscribes after a collection started (or after `aa replay` published a bag) still gets the
# episodes so far, a subscriber created just before a goal is sent cannot lose the first episodes
# to discovery, and VOLATILE subscribers still match. The cost is the publisher's cache: up to
# depth x message size (the joint samples dominate); the bag holds every episode regardless.
ROLLOUT_QOS = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

# What each recorded topic is published with (replay uses the same profiles).
TOPIC_QOS = {BANK_TOPIC: BANK_QOS, MARKER_TOPIC: MARKER_QOS, ANNOTATION_TOPIC: ANNOTATION_QOS,
             ROLLOUT_TOPIC: ROLLOUT_QOS}


def topic_qos(topic: str) -> QoSProfile:
    """The graph's QoS for ``topic``; latched BANK_QOS for topics the graph does not know."""
    return TOPIC_QOS.get(topic, BANK_QOS)


def validator_service(worker: str) -> str:
    return f"{VALIDATOR_PREFIX}/{worker}/{VALIDATOR_SERVICE_SUFFIX}"
