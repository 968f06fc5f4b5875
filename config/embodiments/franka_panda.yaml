# Franka Emika Panda hand as modelled in pybullet_data's franka_panda/panda.urdf,
# used as a floating gripper (panda_hand and its two fingers, no arm).
# ROS 2 parameter file: every AnnotateAnything node reads the same file; each skill reads its
# own block under skills: and the end effector that lists it.
# Units: metres, seconds, newtons, kilograms; angles in radians.
/**:
  ros__parameters:
    end_effectors:
      panda_hand:                          # the Panda hand as a floating parallel-jaw gripper
        kind: parallel_jaw
        skills: [grasp, bi_grasp, articulation, insertion, hanging]  # bi_grasp: two copies of this hand
        # "pybullet_data://" resolves inside the installed pybullet_data package.
        urdf: pybullet_data://franka_panda/panda.urdf
        ee_link: panda_hand                  # link whose pose a grasp gives
        finger_joints: [panda_finger_joint1, panda_finger_joint2]
        tcp_offset: [0.0, 0.0, 0.105]        # grasp centre in ee_link frame (panda_grasptarget)
        approach_axis: [0.0, 0.0, 1.0]       # ee_link axis pointing from palm to fingertips
        closing_axis: [0.0, 1.0, 0.0]        # ee_link axis the fingers close along
        max_width: 0.08                      # fingers fully open: 2 x 0.04
        finger_length: 0.045                 # usable finger pad length along the approach axis
        finger_force: 70.0                   # N per finger (Panda: 70 continuous)
    skills:
      grasp:                               # one floating hand (aa_core/skills/grasp)
        validation:
          protocol: floating_gripper_lift
          lateral_friction: 2.0                # object and fingers
          time_step: 0.004166666666666667      # 240 Hz
          finger_open: 0.04                    # per-finger joint position at approach
          pregrasp_distance: 0.10              # start of the approach, along -approach_axis
          approach_steps: 80                   # gravity off
          close_steps: 32                      # gravity off
          hold_steps: 50                       # gravity on from here
          lift_height: 1.0
          lift_steps: 200
          pass_lift: 0.95                      # pass when z_lift - z_close >= this
        robustness:                            # re-tests of a grasp that passed the lift (aa_core/skills/grasp/protocol.py)
          gravity_directions: 8                # random load directions (K)
          gravity_scale: 1.5                   # load in g along each direction
          gravity_steps: 60                    # steps per direction, ramp included
          gravity_ramp_steps: 20               # the load turns from the last direction over these steps
          slip_tol: 0.02                       # m the object may move in the hand frame
          penetration_tol: 0.005               # m hand-object interpenetration at a sub-test's end
          shake_steps: 60                      # one smooth shake cycle about the grasp centre
          shake_translation: 0.005             # m peak
          shake_rotation: 0.08726646259971647  # rad peak (5 deg)
          grip_factor: 0.5                     # finger force multiplier of the reduced-grip hold
          grip_steps: 60
          coupling_force: 1000.0               # N, the finger coupling standing in for the URDF mimic
          coupling_erp: 0.2
          non_contact_iterations: 4            # solver passes over the hand's joint constraints
          settle_tol: 0.0001                   # m per 10 steps: a hold this still ends early, as held
        generation:
          surface_samples: 100000              # area-weighted samples on the surface
          local_frame_k: 64                    # neighbours of each sample for its PCA frame and curvature (>= 3)
          max_anchors: 800                     # contact points kept after NMS
          nms_radius: 0.005                    # non-maximum suppression radius
          rolls: 16                            # approach directions per contact pair (about the closing axis)
          friction_cone_deg: 20.0              # max angle between closing axis and contact normals
          min_width: 0.004                     # thinner contact pairs are rejected
          width_margin: 0.005                  # required clearance on each side when open
        augmentation:                          # physics-aware augmentation of validated grasps
          max_parents: 300                     # best validated grasps per bank that get augmented
          perturbations_per_grasp: 1           # local perturbations (contact shift, yaw, width) each
          symmetry_copies: 4                   # copies about a detected rotational symmetry axis (0: off)
      bi_grasp:                            # two floating hands lifting together (aa_core/skills/bi_grasp)
        validation:
          protocol: floating_gripper_lift
          lateral_friction: 2.0                # object and fingers
          time_step: 0.004166666666666667      # 240 Hz
          finger_open: 0.04                    # per-finger joint position at approach
          pregrasp_distance: 0.10              # start of the approach, along -approach_axis
          approach_steps: 80                   # gravity off
          close_steps: 32                      # gravity off
          hold_steps: 50                       # gravity on from here
          lift_height: 1.0
          lift_steps: 200
          pass_lift: 0.95                      # pass when z_lift - z_close >= this
        generation:
          surface_samples: 100000              # area-weighted samples on the surface
          local_frame_k: 64                    # neighbours of each sample for its PCA frame and curvature (>= 3)
          max_anchors: 800                     # contact points kept after NMS
          nms_radius: 0.005                    # non-maximum suppression radius
          rolls: 16                            # approach directions per contact pair (about the closing axis)
          friction_cone_deg: 20.0              # max angle between closing axis and contact normals
          min_width: 0.004                     # thinner contact pairs are rejected
          width_margin: 0.005                  # required clearance on each side when open
      articulation:                        # open and close movable parts of articulated URDFs (aa_core/skills/articulation)
        validation:                            # one trial (aa_core/physics/articulation_world.py)
          protocol: floating_gripper_articulation
          lateral_friction: 2.0                # hand and articulated body
          time_step: 0.004166666666666667      # 240 Hz
          finger_open: 0.04                    # per-finger joint position at approach
          density: 600.0                       # kg/m^3 of furniture (wood, 1 cm shells)
          joint_friction: 0.3                  # N m (revolute) or N (prismatic) of Coulomb friction
          joint_damping: 0.5                   # viscous, PyBullet's jointDamping
          pregrasp_distance: 0.10              # approach start when a candidate gives none
          approach_steps: 80
          close_steps: 40                      # fingers closed in half of them (grasps only)
          motion_steps: 160                    # following the waypoints
          settle_steps: 30
          pull_force: 150.0                    # N at most from the gripper's carrier
          pass_fraction: 0.95                  # pass: |q_T - q_start| >= this x |q* - q_start|, right way
          margin_scale: 1.25                   # a pass is re-run with parts this much heavier, stiffer, more damped
        generation:                            # the grasp skill's antipodal sampler, on the handles
          surface_samples: 20000
          local_frame_k: 64
          max_anchors: 800
          nms_radius: 0.003
          rolls: 16
          friction_cone_deg: 20.0
          min_width: 0.004
          width_margin: 0.005
        primitives:                            # aa_core/skills/articulation/config.py
          open_fraction: 0.7                   # q* = q0 + 0.7 (q_open - q0)
          close_overshoot: 0.05                # of the range past the closed limit, then clamped
          approach_cone: 0.5                   # rad about the part's inward normal
          push_inset: 0.04                     # m from the panel's edges
          push_grid: 4                         # push points per panel side
          edge_ajar: 0.25                      # an edge grasp starts this of the way to q*
          edge_band: 0.03                      # m from the panel's outer edge its contacts may lie
          waypoints: 20
          approach_min: 0.08                   # m back from the contact an approach starts
          approach_max: 0.20
          collision_checks: 6                  # waypoints per trajectory checked against the parts that stay
        augmentation:
          max_parents: 24                      # best validated trajectories per movable part
          per_parent: 2
          position_sigma: 0.01                 # m along the handle or panel
          rotation_sigma: 0.15                 # rad about the approach
          pull_sigma: 0.10                     # rad of pull direction tilt
          range_scale: 0.85                    # joint change x U[0.85, 1.15], clipped to the limits
      insertion:                           # a held peg into a fixed hole (aa_core/skills/insertion)
        validation:                            # one trial (aa_core/physics/pair_world.py)
          protocol: floating_gripper_insertion
          lateral_friction: 0.5                # hand, peg and hole (a machined part, not a rubber pad)
          time_step: 0.004166666666666667      # 240 Hz
          finger_open: 0.04                    # per-finger joint position before closing on the peg
          close_steps: 40                      # gravity off
          hold_steps: 30
          motion_steps: 240                    # the whole path: pre-insertion, entry, depth
          motion_force: 40.0                   # N at most from the gripper's carrier: a jammed peg stalls
          lower_steps: 0
          release_steps: 30
          retreat_distance: 0.08               # m back along the approach axis
          retreat_steps: 60
          settle_steps: 120                    # 0.5 s on its own
          perturb_speed: 0.05                  # m/s pushes in four horizontal directions
          perturb_steps: 30
          depth_tolerance: 0.004               # m short of the target depth still passes
          angle_tolerance: 0.26                # rad (15 deg) between peg and hole axes after release
          penetration_tolerance: 0.002         # m the peg may sink into the hole's walls
          drop_tolerance: 0.01                 # m the peg may move out of the hole after release
          coupling_force: 1000.0               # N, the finger coupling standing in for the URDF mimic
          coupling_erp: 0.2
          collision_margin: 0.0001             # m PyBullet keeps around each object (default ~1 mm)
        generation:                            # aa_core/skills/pairwise/config.py
          grasps: 12                           # retained grasps of the peg per pose (those free of the hole block along the path)
          clearance_min: 0.0002                # m: r_act + this <= r_pas (the paper's epsilon_clear)
          angle_max: 0.05                      # rad (the paper's epsilon_angle)
          rolls: 4                             # turns about the axis tried for a round pair
          pre_distance: 0.03                   # m of the tip short of the entry at the start
          depth_fraction: 0.8                  # of min(hole depth, peg length behind the tip)
          lower: 0.0
          collision_checks: 6                  # poses per path checked for the hand against the hole
        augmentation:
          max_parents: 16
          per_parent: 2
          position_sigma: 0.0005               # m across the axis
          axis_sigma: 0.02                     # rad of axis tilt
          depth_scale: 0.7                     # depth x U[0.7, 1]
          release_sigma: 0.0
      hanging:                             # a held loop (mug handle, ring) onto a fixed support (aa_core/skills/hanging)
        validation:
          protocol: floating_gripper_hanging
          lateral_friction: 0.8
          time_step: 0.004166666666666667
          finger_open: 0.04
          close_steps: 40
          hold_steps: 30
          motion_steps: 240                    # in front of the tip, threading the loop onto the support
          motion_force: 40.0
          lower_steps: 60                      # lowering the loop onto the support
          release_steps: 30
          retreat_distance: 0.08
          retreat_steps: 60
          settle_steps: 240                    # 1 s hanging on its own
          perturb_speed: 0.05                  # m/s pushes in four horizontal directions
          perturb_steps: 60
          depth_tolerance: 0.004
          angle_tolerance: 0.6                 # rad: a hanging mug swings to its own rest
          penetration_tolerance: 0.002
          drop_tolerance: 0.03                 # m the object may sag between release and the end
          coupling_force: 1000.0
          coupling_erp: 0.2
          collision_margin: 0.0001
        generation:
          grasps: 12
          clearance_min: 0.003                 # m: r_loop >= r_support + this
          angle_max: 0.05
          rolls: 3                             # turns of the object about the support's axis
          pre_distance: 0.04                   # m of the loop in front of the support's tip at the start
          depth_fraction: 0.6                  # rest point: this of the support's free length from its root
          lower: 0.01                          # m the loop is lowered onto the support before release
          collision_checks: 6
        augmentation:
          max_parents: 16
          per_parent: 2
          position_sigma: 0.002
          axis_sigma: 0.03
          depth_scale: 0.8
          release_sigma: 0.005                 # m of release height
    # The full arm for rollouts (aa_rollout_node): the hand's URDF, ee_link and tcp_offset,
    # fixed at arm.base_* on a table whose top is the plane z = 0.
    arm:
      base_position: [0.0, 0.0, 0.0]
      base_quat: [0.0, 0.0, 0.0, 1.0]      # x, y, z, w
      arm_joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
      home: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
      joint_margin: 0.01                   # rad kept from each URDF position limit
      acceleration_limits: [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]  # rad/s^2 (Franka datasheet)
      velocity_scale: 0.5                  # of the URDF velocity limits
      acceleration_scale: 0.3              # of acceleration_limits
      position_gain: 0.3                   # PyBullet position control gains (0, 1]
      velocity_gain: 1.0
    execution:
      pregrasp_distance: 0.10              # m back along the approach axis, as in validation
      lift_height: 0.20                    # m straight up after closing
      success_height: 0.15                 # m the object must have risen after the hold
      close_steps: 120
      hold_steps: 240                      # at the top of the lift
      settle_steps: 240                    # the scene settles under gravity before the robot moves
      collision_margin: 0.005              # m between robot and scene while planning
      planning_time: 1.0                   # s OMPL may search per path
      planning_resolution: 0.01            # rad between collision-checked states
      max_attempts: 5                      # candidates executed per episode
      max_candidates: 60                   # candidates considered per episode (infeasible ones included)
      drop_after: 2                        # failed executions, without a success, that drop a candidate
    scene:
      table_size: [1.6, 1.6, 0.05]         # m
      table_center: [0.4, 0.0]             # m; the top is at z = 0
      object_x: [0.45, 0.65]               # m, object placement in front of the robot
      object_y: [-0.20, 0.20]
      mass_scale: [0.8, 1.2]               # of the asset's mass
      max_distractors: 2                   # boxes on the table, 0..max per episode
      distractor_size: [0.03, 0.06]        # m edge
      distractor_clearance: 0.06           # m kept between a distractor and the object's footprint
