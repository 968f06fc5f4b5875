# One episode of full-robot execution (aa_core.rollout.types.Rollout): a randomised table scene,
# the candidates tried on the arm and what happened.
# Poses are world poses: header.frame_id is "world", the frame the embodiment file's arm.base_*
# places the robot base in; the table top is the plane z = 0. SI units, quaternions x, y, z, w.

# policy: bank = ranked candidates of the asset's banks; baseline = grasps sampled without them
string POLICY_BANK=bank
string POLICY_BASELINE=baseline

std_msgs/Header header                  # stamp: when the episode was recorded
string collection_id                    # the collection (bag name) this episode belongs to
string asset_id
string asset_uri
string asset_name
string skill
string embodiment
string policy                           # POLICY_BANK or POLICY_BASELINE
uint32 episode                          # index within the collection
uint64 seed                             # the scene was drawn from this seed
bool success
uint32 attempts                         # candidates executed on the arm
uint32 considered                       # candidates looked at (executed or skipped)
string candidate_id                     # last executed candidate (the successful one); "" if none
string anchor_id
string affordance
string approach_side                    # top | bottom | front | back | left | right (robot's view) | ""
geometry_msgs/Pose object_pose          # asset frame after the scene settled
geometry_msgs/Pose grasp_pose           # ee_link pose the last executed candidate asked for
float64[] ik_solution                   # rad (or m), arm joints at the grasp, joint_samples order
# Measured joint positions of every executed attempt back to back: joint_names are the arm
# joints then the finger joints; time_from_start is from the episode start (1 ns resolution).
trajectory_msgs/JointTrajectory joint_samples
Metric[] randomization                  # scene parameters drawn: object_x (m), object_y (m),
                                        # object_yaw (rad), mass_scale, distractors (count) ...
geometry_msgs/Pose[] distractor_poses
RolloutAttempt[] attempt_log            # every candidate considered, in order
float64 wall_time                       # s the episode took
uint64 physics_steps
string message                          # human-readable summary (why it failed)
# The fields below came later and are last so the ones above keep their layout; bags recorded
# before them hold none (read back as empty).
# What the arm was commanded at each joint sample (the episode's actions): the same joint_names
# and time_from_start as joint_samples; positions are the targets last sent to the position
# controllers (rad or m), arm joints then fingers.
trajectory_msgs/JointTrajectory joint_commands
# World pose of the object's asset frame at each joint sample's time, joint_samples order.
geometry_msgs/Pose[] object_poses
string part_joint                       # articulation: the joint of the part moved, "" otherwise
float64[] part_positions                # articulation: that joint's position (rad or m) per joint sample
