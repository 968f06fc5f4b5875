# A part segment of the asset's fused point cloud (segment ids are what a VLM answer must name).
uint32 part_id
string label                 # geometric name: body, handle, appendage_1, piece_3 ...
geometry_msgs/Point center
geometry_msgs/Vector3 axis   # principal direction of its points
geometry_msgs/Vector3 extent # size (m) along its three principal directions
uint32 point_count
uint32[] face_indices        # faces of Asset.surface in this part
float64 area                 # m^2
