# x: the concrete target of an action candidate.

string kind                       # contact_pair | handle_point | opening_frame | base_pose | hole_frame ...
geometry_msgs/Point[] points      # contact points / target points
geometry_msgs/Vector3[] normals   # outward surface normals at points (same length or empty)
geometry_msgs/Pose frame          # target frame (e.g. grasp centre, hole frame, base pose)
