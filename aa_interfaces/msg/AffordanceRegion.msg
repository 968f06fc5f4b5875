string region_id
string affordance            # grasp-for-use, grasp-for-stability, support, opening, hook-able loop
int32 part_id              # the part segment it lies on; -1: a movable part (articulated assets)
string[] skills              # skill families that act on this region
geometry_msgs/Point center
geometry_msgs/Vector3 normal # outward direction an action comes from; zero when none
uint32[] face_indices
float64 area
float64 score
