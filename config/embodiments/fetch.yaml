# Fetch Robotics' Fetch mobile manipulator: a differential-drive base, a 0.386 m torso lift, a 7-DoF arm and
# a parallel gripper, as modelled in the mani-skill 3.0.1 wheel's assets/robots/fetch/fetch.urdf (Fetch's
# fetch_description meshes). `make setup` extracts it into .venv/share/aa_assets/fetch (tools/fetch_assets.py).
# The URDF puts three virtual joints ahead of base_link (root_x_axis_joint, root_y_axis_joint,
# root_z_rotation_joint: ManiSkill drives the base through them); they stay at 0, so base_link is the URDF's
# root frame, and the navigation world places that root at the base pose.
# Measurements: the URDF's collision geometry, in PyBullet at the home joints below (each mesh taken as
# PyBullet takes it, its convex hull). Sources of the drive limits: fetch_ros (ZebraDevs/fetch_ros),
# fetch_navigation/config/fetch/move_base.yaml, the limits Fetch's own navigation drives with.
# ROS 2 parameter file: every AnnotateAnything node reads the same file; each skill reads its own block under
# skills: and the end effector that lists it. Units: metres, seconds, radians.
/**:
  ros__parameters:
    end_effectors:
      fetch_base:                          # the whole robot as a mobile manipulator
        kind: mobile_base
        skills: [navigation]
        # "aa_assets://" resolves inside .venv/share/aa_assets.
        urdf: aa_assets://fetch/fetch.urdf
        drive: differential
        # farthest collision vertex from the base origin: base_link's shell, 0.2877 (the tucked arm stays inside)
        radius: 0.288
        # the drive wheels' collision meshes reach 4.98 mm below base_link (the casters in base_link's mesh 0)
        base_height: 0.005
        # base_link x is the driving direction (laser_link sits at x = +0.235 facing +x)
        base_yaw: 0.0
        # m/s, move_base.yaml max_vel_x (the base controller's max_velocity_x is 1.0 too)
        max_speed: 1.0
        max_yaw_rate: 1.5                  # rad/s, move_base.yaml max_vel_theta (the base controller allows 4.5)
        max_accel: 0.35                    # m/s^2, move_base.yaml acc_lim_x (the base controller allows 0.75)
        max_yaw_accel: 0.8                 # rad/s^2, move_base.yaml acc_lim_theta
        wheelbase: 0.0                     # not an ackermann base
        max_steer: 0.0
        reverse: true
        # torso down, the arm in fetch_teleop/scripts/tuck_arm.py's tuck pose (that script leaves the torso at
        # 0.05), the gripper closed and the head straight
        home_joints: [torso_lift_joint, shoulder_pan_joint, shoulder_lift_joint, upperarm_roll_joint, elbow_flex_joint, forearm_roll_joint, wrist_flex_joint, wrist_roll_joint, head_pan_joint, head_tilt_joint, r_gripper_finger_joint, l_gripper_finger_joint]
        home_positions: [0.0, 1.32, 1.40, -0.2, 1.72, 0.0, 1.66, 0.0, 0.0, 0.0, 0.0, 0.0]
        # fetch_ros' arm_with_torso group; limits as the URDF gives them (upperarm, forearm and wrist roll are
        # continuous)
        arm_joints: [torso_lift_joint, shoulder_pan_joint, shoulder_lift_joint, upperarm_roll_joint, elbow_flex_joint, forearm_roll_joint, wrist_flex_joint, wrist_roll_joint]
        arm_ee_link: gripper_link          # ManiSkill's Fetch end-effector link, between the two fingers
        arm_approach_axis: [1.0, 0.0, 0.0] # gripper_link's x: the fingers point along it (gripper_axis joint)
        reach_tolerance: 0.02              # m between gripper_link and the target that counts as reached
    skills:
      navigation:                          # approach poses in room-scale scenes (aa_core/skills/navigation)
        maps:                                  # aa_core/skills/navigation/maps.py
          resolution: 0.05                     # m per cell
          subsamples: 2                        # vertical rays per cell side
          base_band: [0.05, 0.45]              # m above the floor the base sweeps
          arm_band: [0.45, 1.30]               # a tucked arm's heights
          head_band: [1.30, 2.00]
          inflation: 0.30                      # m: costmap cost decays over this beyond the base radius
          body: [base, arm, head]              # bands the robot takes up driving (Fetch, 1.1 m tall with its torso down)
        generation:                            # the paper's approach poses (aa_core/skills/navigation/approach.py)
          standoffs: [0.35, 0.55, 0.80]        # rho, m from the face
          yaw_offsets: [0.0, 0.25, -0.25]      # rad added to the face-facing yaw
          sides: 4                             # faces per target, the entered one first
          max_shift: 0.30                      # m a goal in an obstacle may move to free space
          min_height: 0.40                     # m: the arm's target point is clipped into these heights
          max_height: 1.10
        planning:                              # DWB-style refinement (aa_core/skills/navigation/planning.py)
          xy_tolerance: 0.05                   # m: the refinement stops inside the validation's goal checker
          yaw_tolerance: 0.05                  # rad
        validation:                            # driving and reaching in PyBullet (aa_core/skills/navigation/validation.py)
          clearance: 0.02                      # m every robot link keeps from the scene
          xy_tolerance: 0.10                   # m, tighter than nav2's default 0.25
          yaw_tolerance: 0.10                  # rad, tighter than nav2's default 0.25
          stride: 2                            # path poses checked: every other one and the last
          reach_distance: 1.0                  # m: a bare base's origin within this of the target point
