"""Start, supervise and stop the node processes of the graph on one ROS domain."""
from __future__ import annotations

import collections
import os
import pathlib
import random
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable, Deque, Dict, Iterable, List, Optional

from aa_core.embodiment import CONFIG_DIR

# one of each; the validators and optimizers are pools of their own, started N at a time
NODE_MODULES = ("aa_vl_node.node", "aa_candidate_node.node", "aa_rollout_node.node")
# nodes that write bags and take the graph's output_dir
RECORDING_NODES = ("aa_candidate_node.node", "aa_rollout_node.node")
# nodes that open asset files and take the graph's asset_roots
ASSET_READING_NODES = ("aa_vl_node.node", "aa_candidate_node.node", "aa_rollout_node.node")
ROLLOUT_MODULE = "aa_rollout_node.node"
VALIDATOR_MODULE = "aa_validator_node.node"
OPTIMIZER_MODULE = "aa_optimizer_node.node"
# module -> (word, worker id prefix) of the pools: worker i is the node aa_<word>_<i> with the
# worker_id <prefix>_<i>; the prefixes differ so that a worker_id names one process of the graph
POOLS = {VALIDATOR_MODULE: ("validator", "worker"), OPTIMIZER_MODULE: ("optimizer", "optimizer")}

# A node that dies more than MAX_RESTARTS times within RESTART_WINDOW s is given up on:
# it is broken (bad config, a crash at start), not unlucky.
MAX_RESTARTS = 5
RESTART_WINDOW = 60.0
SUPERVISE_EVERY = 0.5  # s between checks of the supervisor thread


def _die_with_parent() -> None:
    """Child-side: get SIGTERM when the launching thread dies, even by SIGKILL."""
    import ctypes

    PR_SET_PDEATHSIG = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def random_domain() -> int:
    # 1..101 keeps every participant port of Fast DDS below 65535 on loopback.
    return random.SystemRandom().randint(1, 101)


def exit_text(returncode: int) -> str:
    """``-9`` as "signal SIGKILL", ``1`` as "code 1"."""
    if returncode < 0:
        try:
            return f"signal {signal.Signals(-returncode).name}"
        except ValueError:
            return f"signal {-returncode}"
    return f"code {returncode}"


def yaml_string_list(items: Iterable[str]) -> str:
    """A ROS parameter value (YAML flow sequence) of strings, each single-quoted.

    Single quotes keep spaces, commas, ``#`` and ``:`` literal; a quote inside is doubled.
    """
    return "[" + ", ".join("'" + str(s).replace("'", "''") + "'" for s in items) + "]"


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph: its module (``python -m``), ROS name and parameters."""
    module: str
    name: str
    params: Dict[str, object]

    @property
    def executable(self) -> str:
        """The console script (``ros2 run annotate_anything <executable>``)."""
        return self.module.split(".")[0]


def node_specs(validators: int, output_dir, config_dir, asset_roots: Iterable[str] = (),
               rollout_workers: int = 2, prestart_rollouts: bool = False,
               optimizers: int = 1) -> List[NodeSpec]:
    """The graph's nodes; `aa up` and launch/annotate.launch.py both start exactly these."""
    specs = []
    for module in NODE_MODULES:
        params: Dict[str, object] = {"config_dir": str(config_dir)}
        if module in RECORDING_NODES:
            params["output_dir"] = str(output_dir)
        if module in ASSET_READING_NODES and asset_roots:
            params["asset_roots"] = [str(r) for r in asset_roots]
        if module == ROLLOUT_MODULE:
            params.update(rollout_workers=int(rollout_workers), prestart_workers=bool(prestart_rollouts))
        specs.append(NodeSpec(module, module.split(".")[0], params))
    for module, count in ((VALIDATOR_MODULE, validators), (OPTIMIZER_MODULE, optimizers)):
        word, worker = POOLS[module]
        specs += [NodeSpec(module, f"aa_{word}_{i}", {"config_dir": str(config_dir), "worker_id": f"{worker}_{i}"})
                  for i in range(count)]
    return specs


def param_text(value) -> str:
    """A parameter value as ``-p name:=VALUE`` takes it (YAML)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return yaml_string_list(value)
    return str(value)


class _Member:
    """One node process of the graph, and what it takes to start it again."""

    def __init__(self, module: str, name: str, cmd: List[str]):
        self.module, self.name, self.cmd = module, name, cmd
        self.proc: Optional[subprocess.Popen] = None
        self.restarts = 0
        self.exits: Deque[float] = collections.deque()  # monotonic times of unexpected exits
        self.given_up = False


class Graph:
    """The node processes, each its own Python process talking over DDS.

    ``rollout_workers`` is the number of PyBullet worker processes the
    rollout node owns (it starts them itself); ``prestart_rollouts`` has it
    start them with the node instead of at its first goal. ``asset_roots``
    are the folders the nodes may read assets (and bags) from; empty: any
    readable path. ``optimizers`` is the number of optimizer processes (a pool,
    like the ``validators``). ``localhost_only`` keeps the nodes' DDS discovery on this
    machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), as for a private graph.

    A node process that exits while the graph is not stopping is restarted
    with the same command line (like ros2 launch's ``respawn``), by
    :meth:`supervise` or the thread :meth:`start_supervisor` runs; one that
    keeps dying is given up on. A dead process's ``Popen`` stays inspectable;
    its replacement is a new object in :attr:`procs`.
    """

    def __init__(self, domain: int, validators: int, output_dir: pathlib.Path,
                 config_dir: pathlib.Path = CONFIG_DIR, log_dir: Optional[pathlib.Path] = None,
                 extra_params: Optional[List[str]] = None, rollout_workers: int = 2,
                 prestart_rollouts: bool = False, asset_roots: Iterable = (),
                 localhost_only: bool = False, log: Optional[Callable[[str], None]] = None,
                 optimizers: int = 1):
        self.domain = domain
        self.localhost_only = localhost_only
        self.validators = validators
        self.optimizers = optimizers
        self.rollout_workers = rollout_workers
        self.prestart_rollouts = prestart_rollouts
        self.output_dir = pathlib.Path(output_dir).resolve()
        self.config_dir = pathlib.Path(config_dir).resolve()
        self.log_dir = log_dir
        self.extra_params = extra_params or []
        self.asset_roots = [str(pathlib.Path(r).expanduser().resolve()) for r in asset_roots]
        self.log = log or (lambda line: print(line, file=sys.stderr, flush=True))
        self.members: List[_Member] = self._members()
        self._lock = threading.Lock()  # supervise() against stop()
        self._stopping = False
        self._supervisor: Optional[threading.Thread] = None

    @property
    def procs(self) -> List[subprocess.Popen]:
        return [m.proc for m in self.members if m.proc is not None]

    def env(self) -> dict:
        env = dict(os.environ)
        env["ROS_DOMAIN_ID"] = str(self.domain)
        if self.localhost_only:
            # a private graph must not adopt (or lend) validators of another host on the same domain
            env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(self.config_dir / "fastdds.xml"))
        env["PYTHONUNBUFFERED"] = "1"
        return env

    def _command(self, spec: "NodeSpec") -> List[str]:
        params = [a for k, v in spec.params.items() for a in ("-p", f"{k}:={param_text(v)}")]
        rename = ["-r", f"__node:={spec.name}"] if spec.name != spec.executable else []
        return [sys.executable, "-m", spec.module, "--ros-args",
                "--params-file", str(self.config_dir / "common.yaml"), *rename, *params, *self.extra_params]

    def _members(self) -> List[_Member]:
        return [_Member(spec.module, spec.name, self._command(spec))
                for spec in node_specs(self.validators, self.output_dir, self.config_dir, self.asset_roots,
                                       self.rollout_workers, self.prestart_rollouts, self.optimizers)]

    def _log_path(self, member: _Member) -> Optional[pathlib.Path]:
        return self.log_dir / f"{member.name}.log" if self.log_dir is not None else None

    def _spawn(self, member: _Member) -> None:
        path = self._log_path(member)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            # appended to, so a restarted node's log follows the dead one's
            with open(path, "ab") as out:
                member.proc = subprocess.Popen(member.cmd, env=self.env(), stdout=out, stderr=subprocess.STDOUT,
                                               start_new_session=True, preexec_fn=_die_with_parent)
        else:
            member.proc = subprocess.Popen(member.cmd, env=self.env(), stdout=subprocess.DEVNULL,
                                           stderr=subprocess.STDOUT, start_new_session=True,
                                           preexec_fn=_die_with_parent)

    def start(self) -> "Graph":
        for member in self.members:
            self._spawn(member)
        return self

    def alive(self) -> bool:
        """Every node process is running right now."""
        return all(p.poll() is None for p in self.procs)

    def supervise(self) -> List[str]:
        """Restart the node processes that exited; the names of those given up on in this step."""
        given_up = []
        with self._lock:
            if self._stopping:
                return given_up
            now = time.monotonic()
            for m in self.members:
                if m.given_up or m.proc is None or m.proc.poll() is None:
                    continue
                how = exit_text(m.proc.returncode)
                m.exits.append(now)
                while m.exits and now - m.exits[0] > RESTART_WINDOW:
                    m.exits.popleft()
                if len(m.exits) > MAX_RESTARTS:
                    m.given_up = True
                    given_up.append(m.name)
                    path = self._log_path(m)
                    self.log(f"{m.name} exited with {how}, {len(m.exits)} exits within "
                             f"{RESTART_WINDOW:.0f} s; giving up on it "
                             f"({'its log: ' + str(path) if path else 'run with --logs to see why'})")
                    continue
                m.restarts += 1
                self.log(f"{m.name} exited with {how}; restarting (restart {m.restarts})")
                self._spawn(m)
        return given_up

    def broken(self) -> Optional[str]:
        """Why the graph cannot serve any more, or None.

        Every node but the validators and optimizers is needed; those are pools
        (others may join from other hosts), so only losing all of one pool breaks it.
        """
        single = [m.name for m in self.members if m.module not in POOLS and m.given_up]
        if single:
            return f"{', '.join(single)} could not be kept up"
        for module, (word, _) in POOLS.items():
            pool = [m for m in self.members if m.module == module]
            if pool and all(m.given_up for m in pool):
                return f"no {word} could be kept up"
        return None

    def start_supervisor(self) -> None:
        """Run :meth:`supervise` in a thread until :meth:`stop`.

        Restarted processes get SIGTERM when this thread ends (PDEATHSIG follows
        the forking thread), which is only in stop(), where they are stopped anyway.
        """
        def loop():
            while not self._stopping:
                self.supervise()
                time.sleep(SUPERVISE_EVERY)

        self._supervisor = threading.Thread(target=loop, name="aa-graph-supervisor", daemon=True)
        self._supervisor.start()

    def stop(self, timeout: float = 20.0) -> None:
        with self._lock:
            self._stopping = True  # no restarts from here on
        procs = self.procs
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout
        for p in procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if self._supervisor is not None:
            self._supervisor.join(timeout=5.0)
        for m in self.members:
            m.proc = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
