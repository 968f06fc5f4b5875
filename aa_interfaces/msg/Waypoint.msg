# One waypoint of a candidate trajectory.

string label                      # pregrasp | grasp | close | retreat | ...
float64 time_from_start           # s
geometry_msgs/Pose[] ee_poses     # per end effector, same order as CandidateParams.end_effectors
float64[] gripper_commands        # opening width per end effector (m)
float64[] joint_positions         # optional joint-space waypoint
