"""launch/annotate.launch.py starts the nodes `aa up` starts, with the same parameters.

launch and launch_ros are not on PyPI: the launch file runs here against stand-ins that record
what it asks launch_ros for, which is all a LaunchDescription is until `ros2 launch` executes it.
"""
import importlib.metadata
import importlib.util
import pathlib
import sys
import types

import pytest

from aa_cli.graph import Graph, param_text

LAUNCH_FILE = pathlib.Path(__file__).resolve().parents[2] / "launch" / "annotate.launch.py"


class Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class LaunchConfiguration:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context.launch_configurations[self.name]


@pytest.fixture
def launch_file(monkeypatch):
    modules = {
        "launch": types.ModuleType("launch"),
        "launch.actions": types.ModuleType("launch.actions"),
        "launch.substitutions": types.ModuleType("launch.substitutions"),
        "launch_ros": types.ModuleType("launch_ros"),
        "launch_ros.actions": types.ModuleType("launch_ros.actions"),
    }
    modules["launch"].LaunchDescription = type("LaunchDescription", (Recorded,), {})
    for name in ("DeclareLaunchArgument", "OpaqueFunction", "SetEnvironmentVariable"):
        setattr(modules["launch.actions"], name, type(name, (Recorded,), {}))
    modules["launch.substitutions"].LaunchConfiguration = LaunchConfiguration
    modules["launch_ros.actions"].Node = type("Node", (Recorded,), {})
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("annotate_launch", LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def launched_nodes(launch_file, **overrides):
    description = launch_file.generate_launch_description()
    entities = description.args[0]
    configs = {e.kwargs.get("name", e.args[0] if e.args else None): e.kwargs["default_value"]
               for e in entities if type(e).__name__ == "DeclareLaunchArgument"}
    configs.update(overrides)
    (opaque,) = [e for e in entities if type(e).__name__ == "OpaqueFunction"]
    return opaque.kwargs["function"](types.SimpleNamespace(launch_configurations=configs))


def test_launch_file_starts_the_nodes_aa_up_starts(launch_file, tmp_path):
    roots = [str(tmp_path / "a"), str(tmp_path / "b")]
    nodes = launched_nodes(launch_file, validators="3", optimizers="2", out=str(tmp_path / "out"),
                           asset_roots=",".join(roots), rollout_workers="4")
    graph = Graph(0, 3, tmp_path / "out", asset_roots=roots, rollout_workers=4, optimizers=2)

    assert [n.kwargs["name"] for n in nodes] == [m.name for m in graph.members]
    scripts = {ep.name: ep.value for ep in importlib.metadata.distribution("annotate_anything").entry_points
               if ep.group == "console_scripts"}
    for node, member in zip(nodes, graph.members):
        kw = node.kwargs
        assert kw["package"] == "annotate_anything"
        # ros2 run runs the console script; `aa up` runs python -m on the same module
        assert scripts[kw["executable"]] == f"{member.module}:main"
        assert kw["respawn"] is True
        files, overrides = kw["parameters"][:-1], kw["parameters"][-1]
        assert files == [str(graph.config_dir / "common.yaml")]
        cmd = member.cmd
        assert cmd[cmd.index("--params-file") + 1] == files[0]
        given = [cmd[i + 1] for i, a in enumerate(cmd) if a == "-p"]
        assert given == [f"{k}:={param_text(v)}" for k, v in overrides.items()], member.name
    rollout = next(n for n in nodes if n.kwargs["name"] == "aa_rollout_node").kwargs["parameters"][-1]
    assert rollout["rollout_workers"] == 4 and rollout["asset_roots"] == roots


def test_launch_arguments_reach_the_nodes(launch_file, tmp_path):
    extra = tmp_path / "mine.yaml"
    nodes = launched_nodes(launch_file, validators="1", optimizers="3", params_file=str(extra), namespace="left")
    assert sum(n.kwargs["executable"] == "aa_validator_node" for n in nodes) == 1
    optimizers = [n.kwargs for n in nodes if n.kwargs["executable"] == "aa_optimizer_node"]
    assert [o["name"] for o in optimizers] == ["aa_optimizer_0", "aa_optimizer_1", "aa_optimizer_2"]
    # each serves aa/optimizers/<worker_id>/optimize_candidates: the ids must differ from the validators'
    assert [o["parameters"][-1]["worker_id"] for o in optimizers] == ["optimizer_0", "optimizer_1", "optimizer_2"]
    for n in nodes:
        assert n.kwargs["namespace"] == "left"
        assert n.kwargs["parameters"][1] == str(extra)  # after common.yaml: it overrides it
        assert "asset_roots" not in n.kwargs["parameters"][-1]  # empty: any readable path
