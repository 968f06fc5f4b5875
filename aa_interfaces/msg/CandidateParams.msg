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
# The fields below came later and are last so the ones above keep their layout; bags recorded
# before them hold none (read back as empty).
# Multi-finger hands: one entry per expected contact (contacts order), the hand link that makes
# it and the hand collision sphere it is modelled by (names of the embodiment file; with two
# hands of one kind prefixed "<end effector>/").
string[] contact_links
string[] contact_spheres
