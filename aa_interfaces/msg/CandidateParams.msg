# theta: skill parameters. One pose per end effector, named by end_effectors[i].

string[] end_effectors            # e.g. ["panda_hand"] or ["left", "right"]
geometry_msgs/Pose[] ee_poses     # pose of each end-effector link in the asset frame
float64[] widths                  # opening width per end effector (m)
string[] joint_names              # hand / articulation joints (dexterous hands)
float64[] joint_positions
geometry_msgs/Point[] contacts    # expected contact points
geometry_msgs/Vector3[] directions  # approach / push / pull directions
float64[] joint_range             # articulation range [lower, upper] when relevant
Metric[] values                   # any further named scalar parameter
