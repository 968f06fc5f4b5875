# All candidates for one (asset, anchor, skill, embodiment).
# header.frame_id is the asset frame the poses are expressed in.

std_msgs/Header header
string bank_id
string asset_id
string asset_uri
string anchor_id            # "" when the bank spans several anchors of the asset
string skill
string embodiment
string ee_link              # link whose pose CandidateParams.ee_poses give
geometry_msgs/Pose tcp_offset  # tool-centre point in the ee_link frame
uint64 seed
FunnelCounts funnel
Metric[] metrics            # per-bank figures: pass_rate, clusters, separation_m, ... (named, extensible)
StageTiming[] timing
float64 wall_time           # s, candidate generation through serialization
ActionCandidate[] candidates  # retained candidates, best first
string[] notes
