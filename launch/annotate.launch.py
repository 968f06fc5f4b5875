"""The AnnotateAnything graph under ros2 launch: the nodes `aa up` starts, respawned when they die.

    ros2 launch annotate_anything annotate.launch.py validators:=4 optimizers:=4 out:=/data/annotations
    ros2 launch annotate_anything annotate.launch.py params_file:=my_overrides.yaml namespace:=left

The node list is aa_cli.graph.node_specs, the one `aa up` starts, so the two cannot drift apart.
"""
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from aa_cli.graph import node_specs
from aa_core.embodiment import CONFIG_DIR

PACKAGE = "annotate_anything"
ARGUMENTS = (
    ("validators", str(os.cpu_count() or 1), "validator processes"),
    ("optimizers", str(os.cpu_count() or 1), "optimizer processes"),
    ("out", "annotations", "folder the bags go to"),
    ("rollout_workers", "2", "PyBullet worker processes of the rollout node"),
    ("asset_roots", "", "comma-separated folders assets may be read from (empty: any readable path)"),
    ("config_dir", str(CONFIG_DIR), "folder holding common.yaml and embodiments/<name>.yaml"),
    ("params_file", "", "a parameter file applied after common.yaml (overrides)"),
    ("namespace", "", "namespace of every node (a second graph beside the first)"),
)


def _nodes(context):
    arg = lambda name: LaunchConfiguration(name).perform(context)  # noqa: E731
    config_dir = os.path.abspath(arg("config_dir"))
    roots = [os.path.abspath(r) for r in arg("asset_roots").split(",") if r.strip()]
    files = [os.path.join(config_dir, "common.yaml")] + ([arg("params_file")] if arg("params_file") else [])
    return [Node(package=PACKAGE, executable=spec.executable, name=spec.name, namespace=arg("namespace"),
                 parameters=[*files, spec.params], respawn=True, respawn_delay=1.0, output="screen")
            for spec in node_specs(int(arg("validators")), os.path.abspath(arg("out")), config_dir, roots,
                                   int(arg("rollout_workers")), optimizers=int(arg("optimizers")))]


def generate_launch_description():
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, default, text in ARGUMENTS),
        # the graph's discovery settings unless the user has their own (a dead validator then
        # leaves the graph in 3 s, not 20 s), as `aa up` does
        SetEnvironmentVariable("FASTRTPS_DEFAULT_PROFILES_FILE", os.environ.get(
            "FASTRTPS_DEFAULT_PROFILES_FILE", os.path.join(str(CONFIG_DIR), "fastdds.xml"))),
        OpaqueFunction(function=_nodes),
    ])
