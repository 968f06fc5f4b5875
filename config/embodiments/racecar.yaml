# The MIT RACECAR, a 1/10-scale car with Ackermann steering and no arm, as modelled in pybullet_data's
# racecar/racecar.urdf (mit-racecar's racecar_description). Its root link base_link sits on the rear axle,
# the base origin an Ackermann base model expects; the navigation world places it at the base pose.
# The URDF's chassis has a visual mesh but no collision geometry: the world sees the four wheels, the laser
# box and the camera box only.
# Measurements: the URDF's joints and collision geometry, in PyBullet. The car reaches 7 m/s
# (mit-racecar/racecar_simulator params.yaml max_speed); the limits below are cautious indoor choices.
# ROS 2 parameter file: every AnnotateAnything node reads the same file; each skill reads its own block under
# skills: and the end effector that lists it. Units: metres, seconds, radians.
/**:
  ros__parameters:
    end_effectors:
      racecar_base:                        # a bare base: candidates are judged by the base's distance to the target
        kind: mobile_base
        skills: [navigation]
        # "pybullet_data://" resolves inside the installed pybullet_data package.
        urdf: pybullet_data://racecar/racecar.urdf
        drive: ackermann
        # corner of the camera box (zed_camera_link) at (0.4065, 0.0875) from the rear axle: 0.4158 (the chassis mesh
        # reaches 0.367)
        radius: 0.416
        # wheel axles 0.05 m above base_link, wheel radius 0.05: base_link is on the floor
        base_height: 0.0
        base_yaw: 0.0                      # base_link x points to the front axle (the steering hinges at x = +0.325)
        max_speed: 1.0                     # m/s, indoor choice (the car does 7)
        max_yaw_rate: 2.0                  # rad/s, indoor choice (1 m/s at full lock would turn at 4.8)
        max_accel: 1.0                     # m/s^2, indoor choice (racecar_simulator allows 7.51)
        max_yaw_accel: 4.0                 # rad/s^2, indoor choice
        # the steering hinges (front wheel joints) at x = 0.325, the rear wheel joints at x = 0
        wheelbase: 0.325
        # left_steering_hinge_joint's limit, +-1.0 (the right one is a continuous joint; the real servo stops at
        # 0.4189, racecar_simulator max_steering_angle)
        max_steer: 1.0
        reverse: true
        home_joints: []                    # wheels and steering at 0: straight ahead
        home_positions: []
        arm_joints: []                     # no arm
        arm_ee_link: ""
        arm_approach_axis: []
        reach_tolerance: 0.02
    skills:
      navigation:                          # approach poses in room-scale scenes (aa_core/skills/navigation)
        maps:                                  # aa_core/skills/navigation/maps.py
          resolution: 0.05                     # m per cell
          subsamples: 2                        # vertical rays per cell side
          base_band: [0.05, 0.45]              # m above the floor the base sweeps
          arm_band: [0.45, 1.30]               # a tucked arm's heights
          head_band: [1.30, 2.00]
          inflation: 0.30                      # m: costmap cost decays over this beyond the base radius
          body: [base]                         # bands the robot takes up driving (the racecar is 0.2 m tall)
        generation:                            # the paper's approach poses (aa_core/skills/navigation/approach.py)
          standoffs: [0.35, 0.55, 0.80]        # rho, m from the face
          yaw_offsets: [0.0, 0.25, -0.25]      # rad added to the face-facing yaw
          sides: 4                             # faces per target, the entered one first
          max_shift: 0.30                      # m a goal in an obstacle may move to free space
          min_height: 0.40                     # m: the arm's target point is clipped into these heights
          max_height: 1.10
        planning:                              # DWB-style refinement (aa_core/skills/navigation/planning.py)
          xy_tolerance: 0.20                   # m: an Ackermann base cannot turn on the spot, so it stops
          yaw_tolerance: 0.20                  # rad  within nav2's default goal checker, not a tighter one
        validation:                            # driving and reaching in PyBullet (aa_core/skills/navigation/validation.py)
          clearance: 0.02                      # m every robot link keeps from the scene
          xy_tolerance: 0.25                   # m, nav2's default goal checker
          yaw_tolerance: 0.25                  # rad
          stride: 2                            # path poses checked: every other one and the last
          reach_distance: 1.0                  # m: a bare base's origin within this of the target point
