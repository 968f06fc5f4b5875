# The language and visual annotations of one asset, in the asset frame (header.frame_id).
std_msgs/Header header
string asset_id
string asset_uri
LanguageAnnotation language
SceneLanguage scene           # a room-scale scene's room type, zones, relations, navigation structure
Part[] parts
Keypoint[] keypoints
AffordanceRegion[] regions
Symmetry[] symmetries
Anchor[] anchors
ArticulatedJoint[] joints     # movable joints of an articulated asset (its movable_part anchors say more)
# the fused multi-view cloud: x y z, normal_x/y/z, part (int32)
sensor_msgs/PointCloud2 cloud
float64 coverage             # fraction of mesh samples within coverage_eps of the cloud
float64 coverage_eps         # m
float64 voxel_iou
uint32 views                 # rendered views, the extra next-best views included
uint32 extra_views
