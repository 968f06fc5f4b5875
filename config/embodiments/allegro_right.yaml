# Allegro Hand (right), Wonik Robotics' four-fingered 16-joint hand, as modelled in the mani-skill
# 3.0.1 wheel's assets/robots/allegro/allegro_hand_right.urdf (DexSuite's dex-urdf edition of SimLab's
# description, BSD-2-Clause), used as a floating hand. `make setup` extracts the URDF and its meshes
# into .venv/share/aa_assets/allegro (tools/fetch_assets.py).
# Frames, in base_link: the fingers point along +z, stand in a row along y with the index on the
# thumb's side (+y on this hand), and curl towards +x, so +x points out of the palm face. The
# palm spans z = -95..0 mm; the URDF's `wrist` frame (z = -95 mm) is its bottom face, where an arm's
# flange mounts it.
# Collision spheres: derived from the URDF's collision geometry by tools/allegro_spheres.py (the rules
# are in its docstring): each collision box holds a grid of equal spheres of radius half its thinnest
# edge, spaced so the union dips at most 2 mm between neighbours and stops at most 4 mm short of the
# box ends; each fingertip is one sphere fitted to its hemispherical cap. Every sphere lies inside its
# link's collision shape. Labels: finger_tip / thumb_tip, finger_pad / thumb_pad (proximal, middle
# and distal phalanges; a pad sphere fills its phalanx, the pad side is pad_normal), palm_support (the
# palm blocks), avoid (knuckles, thumb base, the wrist plate).
# ROS 2 parameter file: every AnnotateAnything node reads the same file; each skill reads its own
# block under skills: and the end effector that lists it.
# Units: metres, seconds, newtons, kilograms; angles in radians.
/**:
  ros__parameters:
    end_effectors:
      allegro_right:                       # the Allegro hand as a floating multi-finger hand
        kind: multi_finger
        skills: [dex_grasp, bi_dex_grasp]  # bi_dex_grasp: this hand and a second one, paired by the skill
        # "aa_assets://" resolves inside .venv/share/aa_assets.
        urdf: aa_assets://allegro/allegro_hand_right.urdf
        ee_link: wrist                       # link whose pose a grasp gives (the wrist, x = [t, w, q])
        palm_link: base_link                 # the palm; frame of palm_normal
        palm_normal: [1.0, 0.0, 0.0]         # palm_link axis out of the palm face
        pad_normal: [1.0, 0.0, 0.0]          # axis out of the pads in every phalanx and fingertip frame
        # The 16 actuated joints, in the order of every hand joint vector; limits as the URDF gives them.
        joints: [joint_0.0, joint_1.0, joint_2.0, joint_3.0, joint_4.0, joint_5.0, joint_6.0, joint_7.0, joint_8.0, joint_9.0, joint_10.0, joint_11.0, joint_12.0, joint_13.0, joint_14.0, joint_15.0]
        joint_lower: [-0.47, -0.196, -0.174, -0.227, -0.47, -0.196, -0.174, -0.227, -0.47, -0.196, -0.174, -0.227, 0.263, -0.105, -0.189, -0.162]
        joint_upper: [0.47, 1.61, 1.709, 1.618, 0.47, 1.61, 1.709, 1.618, 0.47, 1.61, 1.709, 1.618, 1.396, 1.163, 1.644, 1.719]
        joint_effort: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0]   # N m, the URDF's <limit effort>
        joint_velocity: [3.14, 3.14, 3.14, 3.14, 3.14, 3.14, 3.14, 3.14, 3.14, 3.14, 3.14, 3.14, 3.14, 3.14, 3.14, 3.14]  # rad/s, the URDF's
        # each finger's joints, palm outwards; named by anatomy (the index finger is beside the thumb)
        fingers:
          index: [joint_0.0, joint_1.0, joint_2.0, joint_3.0]
          middle: [joint_4.0, joint_5.0, joint_6.0, joint_7.0]
          ring: [joint_8.0, joint_9.0, joint_10.0, joint_11.0]
          thumb: [joint_12.0, joint_13.0, joint_14.0, joint_15.0]
        # fingers: and collision_spheres: are the output of `tools/allegro_spheres.py right`
        collision_spheres:
          palm_0_0: {link: base_link, center: [-0.009, 0.0313, -0.023], radius: 0.0207, label: palm_support}
          palm_0_1: {link: base_link, center: [-0.009, 0.0156, -0.023], radius: 0.0207, label: palm_support}
          palm_0_2: {link: base_link, center: [-0.009, 0.0, -0.023], radius: 0.0207, label: palm_support}
          palm_0_3: {link: base_link, center: [-0.009, -0.0156, -0.023], radius: 0.0207, label: palm_support}
          palm_0_4: {link: base_link, center: [-0.009, -0.0313, -0.023], radius: 0.0207, label: palm_support}
          palm_1_0: {link: base_link, center: [-0.009, -0.0231, -0.0667], radius: 0.0207, label: palm_support}
          palm_1_1: {link: base_link, center: [-0.009, -0.0275, -0.0667], radius: 0.0207, label: palm_support}
          wrist_0: {link: base_link, center: [-0.0195, 0.0199, -0.0887], radius: 0.0065, label: avoid}
          wrist_1: {link: base_link, center: [-0.0195, 0.0114, -0.0887], radius: 0.0065, label: avoid}
          wrist_2: {link: base_link, center: [-0.0195, 0.0029, -0.0887], radius: 0.0065, label: avoid}
          wrist_3: {link: base_link, center: [-0.0195, -0.0056, -0.0887], radius: 0.0065, label: avoid}
          wrist_4: {link: base_link, center: [-0.0195, -0.0141, -0.0887], radius: 0.0065, label: avoid}
          wrist_5: {link: base_link, center: [-0.0195, -0.0226, -0.0887], radius: 0.0065, label: avoid}
          wrist_6: {link: base_link, center: [-0.0195, -0.0311, -0.0887], radius: 0.0065, label: avoid}
          wrist_7: {link: base_link, center: [-0.0127, 0.0199, -0.0887], radius: 0.0065, label: avoid}
          wrist_8: {link: base_link, center: [-0.0127, 0.0114, -0.0887], radius: 0.0065, label: avoid}
          wrist_9: {link: base_link, center: [-0.0127, 0.0029, -0.0887], radius: 0.0065, label: avoid}
          wrist_10: {link: base_link, center: [-0.0127, -0.0056, -0.0887], radius: 0.0065, label: avoid}
          wrist_11: {link: base_link, center: [-0.0127, -0.0141, -0.0887], radius: 0.0065, label: avoid}
          wrist_12: {link: base_link, center: [-0.0127, -0.0226, -0.0887], radius: 0.0065, label: avoid}
          wrist_13: {link: base_link, center: [-0.0127, -0.0311, -0.0887], radius: 0.0065, label: avoid}
          wrist_14: {link: base_link, center: [-0.0059, 0.0199, -0.0887], radius: 0.0065, label: avoid}
          wrist_15: {link: base_link, center: [-0.0059, 0.0114, -0.0887], radius: 0.0065, label: avoid}
          wrist_16: {link: base_link, center: [-0.0059, 0.0029, -0.0887], radius: 0.0065, label: avoid}
          wrist_17: {link: base_link, center: [-0.0059, -0.0056, -0.0887], radius: 0.0065, label: avoid}
          wrist_18: {link: base_link, center: [-0.0059, -0.0141, -0.0887], radius: 0.0065, label: avoid}
          wrist_19: {link: base_link, center: [-0.0059, -0.0226, -0.0887], radius: 0.0065, label: avoid}
          wrist_20: {link: base_link, center: [-0.0059, -0.0311, -0.0887], radius: 0.0065, label: avoid}
          wrist_21: {link: base_link, center: [0.0009, 0.0199, -0.0887], radius: 0.0065, label: avoid}
          wrist_22: {link: base_link, center: [0.0009, 0.0114, -0.0887], radius: 0.0065, label: avoid}
          wrist_23: {link: base_link, center: [0.0009, 0.0029, -0.0887], radius: 0.0065, label: avoid}
          wrist_24: {link: base_link, center: [0.0009, -0.0056, -0.0887], radius: 0.0065, label: avoid}
          wrist_25: {link: base_link, center: [0.0009, -0.0141, -0.0887], radius: 0.0065, label: avoid}
          wrist_26: {link: base_link, center: [0.0009, -0.0226, -0.0887], radius: 0.0065, label: avoid}
          wrist_27: {link: base_link, center: [0.0009, -0.0311, -0.0887], radius: 0.0065, label: avoid}
          index_knuckle_0: {link: link_0.0, center: [0.0, 0.0015, 0.0082], radius: 0.0082, label: avoid}
          index_knuckle_1: {link: link_0.0, center: [0.0, -0.0015, 0.0082], radius: 0.0082, label: avoid}
          index_proximal_0: {link: link_1.0, center: [0.0, 0.0, 0.0138], radius: 0.0098, label: finger_pad}
          index_proximal_1: {link: link_1.0, center: [0.0, 0.0, 0.0226], radius: 0.0098, label: finger_pad}
          index_proximal_2: {link: link_1.0, center: [0.0, 0.0, 0.0314], radius: 0.0098, label: finger_pad}
          index_proximal_3: {link: link_1.0, center: [0.0, 0.0, 0.0402], radius: 0.0098, label: finger_pad}
          index_middle_0: {link: link_2.0, center: [0.0, 0.0, 0.0138], radius: 0.0098, label: finger_pad}
          index_middle_1: {link: link_2.0, center: [0.0, 0.0, 0.0246], radius: 0.0098, label: finger_pad}
          index_distal: {link: link_3.0, center: [0.0, 0.0, 0.0047], radius: 0.0098, label: finger_pad}
          index_tip: {link: link_3.0_tip, center: [0.0, 0.0, 0.0], radius: 0.012, label: finger_tip}
          middle_knuckle_0: {link: link_4.0, center: [0.0, 0.0015, 0.0082], radius: 0.0082, label: avoid}
          middle_knuckle_1: {link: link_4.0, center: [0.0, -0.0015, 0.0082], radius: 0.0082, label: avoid}
          middle_proximal_0: {link: link_5.0, center: [0.0, 0.0, 0.0138], radius: 0.0098, label: finger_pad}
          middle_proximal_1: {link: link_5.0, center: [0.0, 0.0, 0.0226], radius: 0.0098, label: finger_pad}
          middle_proximal_2: {link: link_5.0, center: [0.0, 0.0, 0.0314], radius: 0.0098, label: finger_pad}
          middle_proximal_3: {link: link_5.0, center: [0.0, 0.0, 0.0402], radius: 0.0098, label: finger_pad}
          middle_middle_0: {link: link_6.0, center: [0.0, 0.0, 0.0138], radius: 0.0098, label: finger_pad}
          middle_middle_1: {link: link_6.0, center: [0.0, 0.0, 0.0246], radius: 0.0098, label: finger_pad}
          middle_distal: {link: link_7.0, center: [0.0, 0.0, 0.0047], radius: 0.0098, label: finger_pad}
          middle_tip: {link: link_7.0_tip, center: [0.0, 0.0, 0.0], radius: 0.012, label: finger_tip}
          ring_knuckle_0: {link: link_8.0, center: [0.0, 0.0015, 0.0082], radius: 0.0082, label: avoid}
          ring_knuckle_1: {link: link_8.0, center: [0.0, -0.0015, 0.0082], radius: 0.0082, label: avoid}
          ring_proximal_0: {link: link_9.0, center: [0.0, 0.0, 0.0138], radius: 0.0098, label: finger_pad}
          ring_proximal_1: {link: link_9.0, center: [0.0, 0.0, 0.0226], radius: 0.0098, label: finger_pad}
          ring_proximal_2: {link: link_9.0, center: [0.0, 0.0, 0.0314], radius: 0.0098, label: finger_pad}
          ring_proximal_3: {link: link_9.0, center: [0.0, 0.0, 0.0402], radius: 0.0098, label: finger_pad}
          ring_middle_0: {link: link_10.0, center: [0.0, 0.0, 0.0138], radius: 0.0098, label: finger_pad}
          ring_middle_1: {link: link_10.0, center: [0.0, 0.0, 0.0246], radius: 0.0098, label: finger_pad}
          ring_distal: {link: link_11.0, center: [0.0, 0.0, 0.0047], radius: 0.0098, label: finger_pad}
          ring_tip: {link: link_11.0_tip, center: [0.0, 0.0, 0.0], radius: 0.012, label: finger_tip}
          thumb_base_0: {link: link_12.0, center: [-0.0179, 0.009, 0.0128], radius: 0.017, label: avoid}
          thumb_base_1: {link: link_12.0, center: [-0.0179, 0.009, 0.0163], radius: 0.017, label: avoid}
          thumb_knuckle_0: {link: link_13.0, center: [0.0, 0.0009, 0.0089], radius: 0.0089, label: avoid}
          thumb_knuckle_1: {link: link_13.0, center: [0.0, -0.0009, 0.0089], radius: 0.0089, label: avoid}
          thumb_proximal_0: {link: link_14.0, center: [0.0, 0.0, 0.0138], radius: 0.0098, label: thumb_pad}
          thumb_proximal_1: {link: link_14.0, center: [0.0, 0.0, 0.0217], radius: 0.0098, label: thumb_pad}
          thumb_proximal_2: {link: link_14.0, center: [0.0, 0.0, 0.0297], radius: 0.0098, label: thumb_pad}
          thumb_proximal_3: {link: link_14.0, center: [0.0, 0.0, 0.0376], radius: 0.0098, label: thumb_pad}
          thumb_distal_0: {link: link_15.0, center: [0.0, 0.0, 0.005], radius: 0.0098, label: thumb_pad}
          thumb_distal_1: {link: link_15.0, center: [0.0, 0.0, 0.0112], radius: 0.0098, label: thumb_pad}
          thumb_distal_2: {link: link_15.0, center: [0.0, 0.0, 0.0175], radius: 0.0098, label: thumb_pad}
          thumb_tip: {link: link_15.0_tip, center: [0.0, 0.0, 0.0], radius: 0.012, label: thumb_tip}
    skills:
      dex_grasp:                           # one floating hand
        sdf:                                   # object signed distance field, outside positive
          resolution: 0.005                    # m per voxel
          padding_voxels: 8                    # voxels added around the object's bounds
        proposals:                             # category-conditioned starts (aa_core/hand/proposals.py)
          samples: 3000                        # surface points sampled per anchor
          candidates: 600                      # thumb points tried per category
          nms_radius: 0.015                    # m between the thumb targets of one category
          nms_angle: 0.35                      # rad: within nms_radius, wrists turned less than this are one proposal
          max_per_category: 150                # the budget takes a share of them across anchors
          approaches: 3                        # convex holds: most accessible approach directions kept per pair
          standoff: 0.01                       # m palm clearance from the object along the approach
          footprint: 0.04                      # m radius around the approach line the palm covers
          min_width: 0.003                     # m between thumb and finger contacts
          max_width: 0.0                       # m; 0: the relaxed hand's span less two tip radii
          antipodal_cos: 0.85                  # thumb and finger normals at least this opposed (-n_i . n_j)
          axis_cos: 0.9                        # contact normals this aligned with the pair axis
          rim_band: 0.015                      # m below the top holding rim contacts (above the bottom: lower edges)
          perimeter_band: 0.03                 # m inside the outline a lower-edge finger contact may lie
          horizontal_tol: 0.35                 # |n_z| below this counts as horizontal
          edge_dot: 0.7                        # neighbour normals below this mark a sharp edge
          edge_radius: 0.005                   # m
          finger_spacing: 0.04                 # m between neighbouring fingertips on the far side (about the hand's own)
          finger_snap: 0.008                   # m a fingertip target may move to a surface sample
          max_backoff: 0.04                    # m the wrist may retreat before the fingers stop reaching
          fingers: [index, middle]             # fingertips opposite the thumb
        optimization:                          # bounded L-BFGS-B (scipy) over x = [t, w, q] per hand
          stages: [pregrasp, grasp, squeeze]   # contact, target and collision weights increase stage by stage
          max_iterations: 140
          ftol: 1.0e-8
          gtol: 1.0e-8
          finite_difference_step: 1.0e-4       # where a term has no analytic gradient
          max_line_search_steps: 80
          inactive_clearance: 0.004            # m kept from the object by spheres not in contact
          palm_clearance: 0.010                # m kept from the object by palm spheres
          self_collision_margin: 0.002         # m kept between spheres of different fingers
          contact_gap: 0.002                   # m the optimized contacts stand off the surface; the squeeze closes it
        validation:                            # floating hand in PyBullet
          protocol: floating_hand_lift
          time_step: 0.004166666666666667      # 240 Hz
          # phase lengths in steps: starting values (the protocol names the phases, not their lengths)
          pregrasp_steps: 60                   # gravity off: to the pregrasp pose and joints
          grasp_steps: 60                      # gravity off: to the grasp pose and joints
          squeeze_steps: 30                    # gravity off: joints driven past contact
          settle_steps: 30                     # gravity off
          hold_steps: 60                       # gravity on, hand still
          lift_height: 0.3
          lift_steps: 120
          max_drop: 0.02                       # m the object may fall behind the hand during lift and hold
          penetration_tol: 0.005               # m initial hand-object penetration rejected beyond this
        robustness:                            # re-tests of a grasp that passed the lift
          gravity_directions: 8                # random load directions
          gravity_scale: 1.5                   # load in g along each direction
          gravity_steps: 60                    # steps per direction
          slip_tol: 0.02                       # m the object may move in the hand frame
        augmentation:                          # jittered copies of validated grasps, optimized and validated again
          max_parents: 60                      # best validated grasps per asset that get augmented (0: off)
          per_parent: 4                        # jittered starts each
          position_sigma: 0.005                # m, wrist position jitter (per axis)
          rotation_sigma: 0.1                  # rad, wrist rotation jitter (per rotation-vector axis)
          joint_sigma: 0.05                    # rad, joint offsets (clipped to the limits)
          contact_sigma: 0.003                 # m, contact targets moved in their tangent plane
      bi_dex_grasp:                        # two floating hands lifting together
        sdf:                                   # object signed distance field, outside positive
          resolution: 0.005                    # m per voxel
          padding_voxels: 8                    # voxels added around the object's bounds
        proposals:                             # category-conditioned starts (aa_core/hand/proposals.py)
          samples: 3000                        # surface points sampled per anchor
          candidates: 600                      # thumb points tried per category
          nms_radius: 0.015                    # m between the thumb targets of one category
          nms_angle: 0.35                      # rad: within nms_radius, wrists turned less than this are one proposal
          max_per_category: 12
          approaches: 3                        # convex holds: most accessible approach directions kept per pair
          standoff: 0.01                       # m palm clearance from the object along the approach
          footprint: 0.04                      # m radius around the approach line the palm covers
          min_width: 0.003                     # m between thumb and finger contacts
          max_width: 0.0                       # m; 0: the relaxed hand's span less two tip radii
          antipodal_cos: 0.85                  # thumb and finger normals at least this opposed (-n_i . n_j)
          axis_cos: 0.9                        # contact normals this aligned with the pair axis
          rim_band: 0.015                      # m below the top holding rim contacts (above the bottom: lower edges)
          perimeter_band: 0.03                 # m inside the outline a lower-edge finger contact may lie
          horizontal_tol: 0.35                 # |n_z| below this counts as horizontal
          edge_dot: 0.7                        # neighbour normals below this mark a sharp edge
          edge_radius: 0.005                   # m
          finger_spacing: 0.04                 # m between neighbouring fingertips on the far side (about the hand's own)
          finger_snap: 0.008                   # m a fingertip target may move to a surface sample
          max_backoff: 0.04                    # m the wrist may retreat before the fingers stop reaching
          fingers: [index, middle]             # fingertips opposite the thumb
        optimization:                          # bounded L-BFGS-B (scipy) over x = [t, w, q] per hand
          stages: [pregrasp, grasp, squeeze]   # contact, target and collision weights increase stage by stage
          max_iterations: 140
          ftol: 1.0e-8
          gtol: 1.0e-8
          finite_difference_step: 1.0e-4       # where a term has no analytic gradient
          max_line_search_steps: 80
          inactive_clearance: 0.004            # m kept from the object by spheres not in contact
          palm_clearance: 0.010                # m kept from the object by palm spheres
          self_collision_margin: 0.002         # m kept between spheres of different fingers
          contact_gap: 0.004                   # m the optimized contacts stand off the surface; the squeeze closes it
                                               # (a flat side hold lays links along the side whose boxes reach past their spheres)
        validation:                            # floating hand in PyBullet
          protocol: floating_hand_lift
          time_step: 0.004166666666666667      # 240 Hz
          # phase lengths in steps: starting values (the protocol names the phases, not their lengths)
          pregrasp_steps: 60                   # gravity off: to the pregrasp pose and joints
          grasp_steps: 60                      # gravity off: to the grasp pose and joints
          squeeze_steps: 30                    # gravity off: joints driven past contact
          settle_steps: 30                     # gravity off
          hold_steps: 60                       # gravity on, hand still
          lift_height: 0.3
          lift_steps: 120
          max_drop: 0.02                       # m the object may fall behind the hand during lift and hold
          penetration_tol: 0.005               # m initial hand-object penetration rejected beyond this
        robustness:                            # re-tests of a grasp that passed the lift
          gravity_directions: 8                # random load directions
          gravity_scale: 1.5                   # load in g along each direction
          gravity_steps: 60                    # steps per direction
          slip_tol: 0.02                       # m the object may move in the hand frame
        augmentation:                          # jittered copies of validated pairs, each hand on its own
          max_parents: 20                      # best validated pairs per asset that get augmented (0: off)
          per_parent: 4                        # jittered starts each
          position_sigma: 0.005                # m, wrist position jitter (per axis)
          rotation_sigma: 0.1                  # rad, wrist rotation jitter (per rotation-vector axis)
          joint_sigma: 0.05                    # rad, joint offsets (clipped to the limits)
          contact_sigma: 0.003                 # m, contact targets moved in their tangent plane
        pairing:                               # the two hands of a pair (aa_core/hand/bimanual.py)
          partner: allegro_left              # embodiment file of the other hand, same config folder
          min_wrist_separation: 0.10           # m between the two wrists
          max_combined_penetration: 0.006      # m, both hands' deepest sphere in the object, added
          height_tol: 0.03                     # m between the two hands' contact heights
          opposite_cos: 0.85                   # opposite sides' outward directions at least this opposed (-n_l . n_r)
          palm_facing_cos: 0.7                 # side holds: optimized palm normals at least this opposed
          min_span: 0.06                       # m between opposite sides; narrower fits one hand
          max_span: 0.8                        # m between opposite sides two arms reach around
          section_ratio: 0.5                   # side holds: the two flat patches' extents at least this ratio
          min_section: 0.02                    # m, smallest extent of a flat side patch under a palm
          finger_tilts: [0.0, 0.5, -0.5]       # rad, side-hold fingers from horizontal about the palm normal
          max_pairs: 24                        # pairs kept per category
    # The full robot for rollouts (aa_rollout_node): pybullet_data's Panda arm with this hand on its
    # flange, fixed at arm.base_* on a table whose top is the plane z = 0. The two URDFs are joined when
    # a rollout starts (aa_core/arm/composition.py): the arm's links panda_link0..panda_link8 (the
    # Panda hand below the flange is left off) and the whole hand, its root fixed so that `wrist` sits
    # at hand_mount.xyz / rpy in panda_link8.
    arm:
      urdf: pybullet_data://franka_panda/panda.urdf
      hand_mount:
        effector: allegro_right              # the end effector whose URDF goes on the flange
        parent: panda_link8                  # the Panda's flange frame (z out of the flange face)
        link: wrist                          # hand link placed at xyz / rpy in parent: the palm's bottom face
        # The wrist face flat on the flange face (no adapter plate modelled), the hand's axes those of the
        # Panda hand (panda_hand_joint: -45 deg about the flange axis): the fingers point out along the
        # flange axis, where the Panda's fingers point, and the palm normal (+x) is the Panda hand's x, so
        # the home pose holds the hand fingers down, palm facing away from the robot.
        xyz: [0.0, 0.0, 0.0]
        rpy: [0.0, 0.0, -0.7853981633974483]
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
    execution:                             # aa_core/skills/dex_grasp/executor.py
      pregrasp_distance: 0.10              # m the wrist starts back from the candidate's pregrasp, against the approach
      lift_height: 0.20                    # m straight up after the squeeze
      success_height: 0.15                 # m the object must have risen after the hold
      close_steps: 120                     # squeeze: joints ramped to the squeeze targets over half, then held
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
