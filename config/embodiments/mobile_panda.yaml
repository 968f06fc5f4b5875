# ManiSkill's single-arm mobile Panda: a Franka Panda arm on the side of a column (RT Corporation's Sciurus17
# body on a 0.3 x 0.2 x 1.6 m box) over a holonomic base, as modelled in the mani-skill 3.0.1 wheel's
# assets/robots/panda/mobile_panda_single_arm.urdf. `make setup` extracts it into
# .venv/share/aa_assets/mobile_panda (tools/fetch_assets.py; the Panda's visual meshes, named as .dae files the
# wheel does not ship, are OBJ conversions of the .glb files it does).
# The base is three virtual joints from the URDF's root link to mobile_base: root_x_axis_joint and
# root_y_axis_joint (prismatic, +-10 m) and root_z_rotation_joint (continuous). They stay at 0 (they are in
# neither list below): the navigation world places the root link at the base pose, as for the other robots,
# so a base pose means the same thing whichever URDF models the base.
# linear_actuator_height (prismatic, 0..1.6 m) raises the column: the 1.6 m box hangs below the body and rises
# with it, so whatever part of it is below z = 0 is inside the floor (ManiSkill's model; the floor is not
# checked). It is the robot's torso, in arm_joints like Fetch's.
# Measurements: the URDF's collision geometry, in PyBullet at the home joints below (each mesh taken as
# PyBullet takes it, its convex hull). Drive limits: ManiSkill2's MobilePandaSingleArm base controller
# (mani_skill2/agents/robots/mobile_panda.py, PDBaseVelControllerConfig bounds); the robot is fictional and
# has no maker's figures, so the accelerations are chosen (full speed in one second).
# ROS 2 parameter file: every AnnotateAnything node reads the same file; each skill reads its own block under
# skills: and the end effector that lists it. Units: metres, seconds, radians.
/**:
  ros__parameters:
    end_effectors:
      mobile_panda_base:                   # the whole robot as a mobile manipulator
        kind: mobile_base
        skills: [navigation]
        # "aa_assets://" resolves inside .venv/share/aa_assets.
        urdf: aa_assets://mobile_panda/mobile_panda_single_arm.urdf
        drive: holonomic
        # farthest collision vertex from the base origin: the arm's shoulder links, 0.3672 (the arm is mounted 0.30 m
        # to the right)
        radius: 0.368
        # the root frame is on the floor (body_base_link's mesh starts at z = 0 with the column down)
        base_height: 0.0
        base_yaw: 0.0                      # mobile_base x is forward (the arm on its -y side reaches forward along +x)
        max_speed: 0.5                     # m/s, ManiSkill2's base velocity bound along x and y
        max_yaw_rate: 3.14                 # rad/s, ManiSkill2's base yaw-rate bound
        max_accel: 0.5                     # m/s^2, chosen: full speed in 1 s
        max_yaw_accel: 3.14                # rad/s^2, chosen: full yaw rate in 1 s
        wheelbase: 0.0                     # not an ackermann base
        max_steer: 0.0
        reverse: true
        # column down; the arm folded inside the circle its shoulder already needs (found by a search minimising
        # the footprint radius, every collision pair of non-adjacent links at least 2 cm apart, 5 cm inside the
        # joint limits; the lowest arm point 0.29 m up); the gripper closed
        home_joints: [linear_actuator_height, right_panda_joint1, right_panda_joint2, right_panda_joint3, right_panda_joint4, right_panda_joint5, right_panda_joint6, right_panda_joint7, right_panda_finger_joint1, right_panda_finger_joint2]
        home_positions: [0.0, -0.01, -1.71, 2.73, -2.2, -1.23, 1.83, -2.46, 0.0, 0.0]
        arm_joints: [linear_actuator_height, right_panda_joint1, right_panda_joint2, right_panda_joint3, right_panda_joint4, right_panda_joint5, right_panda_joint6, right_panda_joint7]
        arm_ee_link: right_panda_hand_tcp  # ManiSkill's TCP: between the fingertips, 0.1034 m beyond the hand
        arm_approach_axis: [0.0, 0.0, 1.0] # the Panda TCP's z: the fingers point along it
        reach_tolerance: 0.02              # m between the TCP and the target that counts as reached
    skills:
      navigation:                          # approach poses in room-scale scenes (aa_core/skills/navigation)
        maps:                                  # aa_core/skills/navigation/maps.py
          resolution: 0.05                     # m per cell
          subsamples: 2                        # vertical rays per cell side
          base_band: [0.05, 0.45]              # m above the floor the base sweeps
          arm_band: [0.45, 1.30]               # a tucked arm's heights
          head_band: [1.30, 2.00]
          inflation: 0.30                      # m: costmap cost decays over this beyond the base radius
          body: [base, arm, head]              # bands the robot takes up driving (the column and the folded arm)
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
