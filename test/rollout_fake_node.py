"""aa_rollout_node with the fake episode runner of rollout_fakes: `python test/rollout_fake_node.py --ros-args ...`.

The node, its worker pool and the metrics are the real ones; the episodes are
the fake's, so the node's plumbing is tested in seconds.
"""
import functools
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))          # rollout_fakes
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))   # the repository

from aa_rollout_node import node as rollout_node  # noqa: E402
from aa_rollout_node.workers import RolloutPool  # noqa: E402

# the workers are spawned processes: they get the runner by name
rollout_node.RolloutPool = functools.partial(RolloutPool, runner="rollout_fakes:FakeRunner")

if __name__ == "__main__":
    rollout_node.main()
