cmake_minimum_required(VERSION 3.16)
project(aa_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(shape_msgs REQUIRED)
find_package(action_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ArticulatedJoint.msg"
  "msg/Asset.msg"
  "msg/Anchor.msg"
  "msg/CandidateTarget.msg"
  "msg/CandidateParams.msg"
  "msg/Waypoint.msg"
  "msg/Trajectory.msg"
  "msg/Metric.msg"
  "msg/Validation.msg"
  "msg/Diversity.msg"
  "msg/ActionCandidate.msg"
  "msg/FunnelCounts.msg"
  "msg/StageTiming.msg"
  "msg/CandidateBank.msg"
  "msg/Part.msg"
  "msg/Keypoint.msg"
  "msg/AffordanceRegion.msg"
  "msg/Symmetry.msg"
  "msg/LanguageAnnotation.msg"
  "msg/SceneZone.msg"
  "msg/SceneLanguage.msg"
  "msg/AssetAnnotation.msg"
  "msg/RolloutAttempt.msg"
  "msg/Rollout.msg"
  "srv/AnnotateAsset.srv"
  "srv/GroundAsset.srv"
  "srv/OptimizeCandidates.srv"
  "srv/ValidateCandidates.srv"
  "action/Annotate.action"
  "action/CollectRollouts.action"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs shape_msgs sensor_msgs trajectory_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
