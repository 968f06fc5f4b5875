"""Start and stop the node processes of the graph on one ROS domain."""
from __future__ import annotations

import os
import pathlib
import random
import signal
import subprocess
import sys
import time
from typing import List, Optional

from aa_core.embodiment import CONFIG_DIR

NODE_MODULES = ("aa_vl_node.node", "aa_optimizer_node.node", "aa_candidate_node.node", "aa_rollout_node.node")
# nodes that write bags and take the graph's output_dir
RECORDING_NODES = ("aa_candidate_node.node", "aa_rollout_node.node")
ROLLOUT_MODULE = "aa_rollout_node.node"
VALIDATOR_MODULE = "aa_validator_node.node"


def _die_with_parent() -> None:
    """Child-side: get SIGTERM when the launching process dies, even by SIGKILL."""
    import ctypes

    PR_SET_PDEATHSIG = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def random_domain() -> int:
    # 1..101 keeps every participant port of Fast DDS below 65535 on loopback.
    return random.SystemRandom().randint(1, 101)


class Graph:
    """The node processes, each its own Python process talking over DDS.

    ``rollout_workers`` is the number of PyBullet worker processes the
    rollout node owns (it starts them itself); ``prestart_rollouts`` has it
    start them with the node instead of at its first goal.
    """

    def __init__(self, domain: int, validators: int, output_dir: pathlib.Path,
                 config_dir: pathlib.Path = CONFIG_DIR, log_dir: Optional[pathlib.Path] = None,
                 extra_params: Optional[List[str]] = None, rollout_workers: int = 2,
                 prestart_rollouts: bool = False):
        self.domain = domain
        self.validators = validators
        self.rollout_workers = rollout_workers
        self.prestart_rollouts = prestart_rollouts
        self.output_dir = pathlib.Path(output_dir).resolve()
        self.config_dir = pathlib.Path(config_dir).resolve()
        self.log_dir = log_dir
        self.extra_params = extra_params or []
        self.procs: List[subprocess.Popen] = []

    def env(self) -> dict:
        env = dict(os.environ)
        env["ROS_DOMAIN_ID"] = str(self.domain)
        env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(self.config_dir / "fastdds.xml"))
        env["PYTHONUNBUFFERED"] = "1"
        return env

    def _spawn(self, module: str, name: str, params: List[str]) -> None:
        cmd = [sys.executable, "-m", module, "--ros-args",
               "--params-file", str(self.config_dir / "common.yaml"),
               "-p", f"config_dir:={self.config_dir}", *params, *self.extra_params]
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            out = open(self.log_dir / f"{name}.log", "ab")
        else:
            out = subprocess.DEVNULL
        self.procs.append(subprocess.Popen(cmd, env=self.env(), stdout=out, stderr=subprocess.STDOUT,
                                           start_new_session=True, preexec_fn=_die_with_parent))

    def start(self) -> "Graph":
        for module in NODE_MODULES:
            params = ["-p", f"output_dir:={self.output_dir}"] if module in RECORDING_NODES else []
            if module == ROLLOUT_MODULE:
                params += ["-p", f"rollout_workers:={self.rollout_workers}",
                           "-p", f"prestart_workers:={'true' if self.prestart_rollouts else 'false'}"]
            self._spawn(module, module.split(".")[0], params)
        for i in range(self.validators):
            self._spawn(VALIDATOR_MODULE, f"aa_validator_{i}",
                        ["-r", f"__node:=aa_validator_{i}", "-p", f"worker_id:=worker_{i}"])
        return self

    def alive(self) -> bool:
        return all(p.poll() is None for p in self.procs)

    def stop(self, timeout: float = 10.0) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout
        for p in self.procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self.procs.clear()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
