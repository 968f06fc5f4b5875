string keypoint_id
string name                  # handle_center, top_center, bottom_center, rim_0 ...
geometry_msgs/Point position
geometry_msgs/Vector3 normal
int32 part_id
