# Clearpath Robotics' Husky, a skid-steer (differential-drive) outdoor base without an arm, as modelled in
# pybullet_data's husky/husky.urdf (Clearpath's husky_description, BSD). Its root link is base_footprint, on
# the ground under the robot; the navigation world places it at the base pose.
# Measurements: the URDF's collision geometry, in PyBullet. Sources of the drive limits: Clearpath's Husky
# specification (1.0 m/s top speed) and husky_control/config/control.yaml (husky/husky), the limits its
# velocity controller applies.
# ROS 2 parameter file: every AnnotateAnything node reads the same file; each skill reads its own block under
# skills: and the end effector that lists it. Units: metres, seconds, radians.
/**:
  ros__parameters:
    end_effectors:
      husky_base:                          # a bare base: candidates are judged by the base's distance to the target
        kind: mobile_base
        skills: [navigation]
        # "pybullet_data://" resolves inside the installed pybullet_data package.
        urdf: pybullet_data://husky/husky.urdf
        drive: differential
        # corner of base_link's 1.0074 x 0.5709 m collision box, (0.5037, 0.2855) from the origin (the wheels reach
        # 0.553)
        radius: 0.579
        # wheel axles at 0.14493 + 0.03282 = 0.17775 m = the wheel radius: base_footprint is on the floor
        base_height: 0.0
        # base_footprint x is the driving direction (REP 103, as husky_description lays it out)
        base_yaw: 0.0
        max_speed: 1.0                     # m/s, Clearpath's specified top speed (control.yaml caps at 3.0)
        max_yaw_rate: 2.0                  # rad/s, control.yaml angular.z.max_velocity
        max_accel: 3.0                     # m/s^2, control.yaml linear.x.max_acceleration
        max_yaw_accel: 6.0                 # rad/s^2, control.yaml angular.z.max_acceleration
        wheelbase: 0.0                     # not an ackermann base
        max_steer: 0.0
        reverse: true
        home_joints: []                    # only the four wheel joints move, and they do not change the footprint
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
          body: [base]                         # bands the robot takes up driving (Husky's top plate is 0.38 m up)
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
