"""A client session with the graph: the action clients, a private graph when none runs, batches of goals.

What ``aa annotate``, ``aa rollout`` and ``aa bench`` share; the commands
themselves are :mod:`aa_cli.main` and :mod:`aa_cli.bench`.
"""
from __future__ import annotations

import math
import os
import pathlib
import sys
import threading
import time

from .graph import NODE_MODULES, POOLS, Graph, random_domain
from .summary import (annotation_summary, candidate_records, figures_json, part_figures, format_annotation, format_asset,
                      pair_figures)

GRAPH_START_TIMEOUT = 60.0


# s after a goal's last feedback (fraction 1) before its result is requested again
RESULT_RETRY_AFTER = 30.0


# s a goal may go without any process of the server that accepted it on the graph before it
# counts as lost (a restarted node is back in a few seconds)
SERVER_GONE_TIMEOUT = 60.0


# s to look for a graph on a --domain given on the command line before starting one there
DISCOVERY_WAIT = 5.0


# s between result requests to a server that replaced the one holding a goal: a request sent
# before the new server's endpoints are matched is dropped by DDS, not queued
REASK_EVERY = 5.0


def progress(line: str) -> None:
    if sys.stderr.isatty():
        sys.stderr.write("\r\033[K" + line)
    else:
        sys.stderr.write(line + "\n")
    sys.stderr.flush()


class GoalLost(RuntimeError):
    """A goal that will get no result: rejected, or its server went away while it ran."""


class ServerWatch:
    """The processes serving an action, told apart by the GIDs of their status publishers.

    A restarted server is a new process with new GIDs; a server that drops out
    of discovery for a while (a loaded machine) comes back with the same ones.
    """

    def __init__(self, node, action_name: str, refresh: float = 0.5):
        self.node, self.topic, self.refresh = node, f"{action_name}/_action/status", refresh
        self._gids, self._at = frozenset(), -math.inf

    def servers(self) -> frozenset:
        now = time.monotonic()
        if now - self._at > self.refresh:
            self._gids = frozenset(bytes(i.endpoint_gid) for i in self.node.get_publishers_info_by_topic(self.topic))
            self._at = now
        return self._gids


class TrackedGoal:
    """A goal and its result, from an action server that may die or be restarted meanwhile.

    rclpy's ActionServer answers a result request for a goal id it does not
    hold with STATUS_UNKNOWN at once, and a restarted server holds none of the
    old goals. So once every server process that could hold the goal has left
    the graph, the result is asked again of the servers there now:
    STATUS_UNKNOWN, or no answer for SERVER_GONE_TIMEOUT s, means it is lost.

    ``server`` and ``doing`` name the server and the request in messages
    ("the coordinator", "annotating mug.urdf").
    """

    def __init__(self, client, watch: ServerWatch, goal, feedback_callback, server: str, doing: str):
        self.watch, self.server, self.doing = watch, server, doing
        self.holders = watch.servers()  # the holder is one of these, or answers the goal request
        self.handle = None
        self.results = []  # get_result futures: the first request and the ones asked again
        self.finished_at = None  # when feedback said fraction 1
        self.gone_since = None
        self.asked_at = -math.inf

        def on_feedback(msg):
            if msg.feedback.fraction >= 1.0 and self.finished_at is None:
                self.finished_at = time.monotonic()
            feedback_callback(msg)

        self.sent = client.send_goal_async(goal, feedback_callback=on_feedback)

    def _ask(self, now: float) -> None:
        self.asked_at = now
        self.results.append(self.handle.get_result_async())

    def poll(self):
        """The GetResult response (``.status``, ``.result``) once there is one, else None.

        Raises
        ------
        GoalLost
            The server rejected the goal, or it went away with it.
        """
        from action_msgs.msg import GoalStatus

        now = time.monotonic()
        if self.handle is None and self.sent.done():
            self.handle = self.sent.result()
            if not self.handle.accepted:
                raise GoalLost(f"{self.server} rejected the request")
            self.holders |= self.watch.servers()
            self._ask(now)
        for future in self.results:
            if future.done():
                response = future.result()
                if response.status == GoalStatus.STATUS_UNKNOWN:
                    raise GoalLost(f"{self.server} went away (restarted?) while {self.doing}; the request was lost")
                return response
        current = self.watch.servers()
        if self.holders & current:
            self.gone_since = None
        else:
            self.gone_since = self.gone_since or now
            if now - self.gone_since > SERVER_GONE_TIMEOUT:
                why = ("the new one did not answer for it" if current else "it did not come back")
                raise GoalLost(f"{self.server} went away (restarted?) while {self.doing} and {why} within "
                               f"{SERVER_GONE_TIMEOUT:.0f} s; the request was lost")
            if self.handle is not None and current and now - self.asked_at > REASK_EVERY:
                self._ask(now)
        finished = self.finished_at is not None and now - self.finished_at > RESULT_RETRY_AFTER
        if self.handle is not None and finished:
            # The server said it was done, but its answer has not come. A reply is not
            # resent once DDS has lost it (a client dropped from discovery on a loaded
            # machine); the server keeps the result, so ask for it again.
            self.finished_at = now
            sys.stderr.write(f"\n{self.doing}: no result {RESULT_RETRY_AFTER:.0f} s after it finished; "
                             "asking again\n")
            self._ask(now)
        return None


def split_item(item) -> tuple:
    """(active asset, partner or None) of a batch item: a path, or an ``(active, partner)`` pair."""
    if isinstance(item, (tuple, list)):
        active, partner = item
        return str(active), (str(partner) if partner else None)
    return str(item), None


def uri_of(path_text: str) -> str:
    """What a request names: the resolved path of an existing file, else the text as given (a URI)."""
    path = pathlib.Path(path_text).expanduser()
    return str(path.resolve()) if path.exists() else path_text


def item_skills(skills, partner) -> list:
    """The skills a batch item asks for: ``skills`` (``--skills``) if given, else the first
    implemented skill, or for an item with a partner the pairwise ones (the first if none is
    implemented yet: the coordinator then says that a partner needs a pairwise skill)."""
    from aa_core import skills as registry

    if skills:
        return list(skills)
    first = [registry.implemented()[0]]
    if partner is None:
        return first
    return [name for name, s in registry.REGISTRY.items() if s.pairwise] or first


def asset_folders(inputs) -> list:
    """The folders of the assets and bags a command was given, and of the assets a bag's banks name.

    An input may be an ``(active, partner)`` pair (see :class:`BatchRunner`): both count.
    """
    from aa_core.assets.roots import file_uri_path
    from aa_core.errors import AssetError
    from aa_ros import qos
    from aa_ros.bag import read_messages

    folders = []
    flat = [p for item in inputs for p in split_item(item) if p]
    for item in flat:
        path = pathlib.Path(item).expanduser().resolve()
        bag = as_bag(item)
        if bag is None:
            folders.append(path.parent)
            continue
        folders.append(bag if bag.is_dir() else bag.parent)
        for _, _, _, msg in read_messages(str(bag), topics=[qos.BANK_TOPIC]):
            try:
                folders.append(file_uri_path(msg.asset_uri).resolve().parent)
            except AssetError:  # not a local file: nothing to allow
                pass
    return folders


def private_asset_roots(args, inputs) -> list:
    """The asset roots of a graph a command starts for itself.

    The folders of its ``inputs`` (assets, bags), pybullet_data's, ``--out``
    (the graph reads back the bags it writes) and every ``--asset-root``;
    folders that do not exist are left out (their assets fail as unreadable).
    """
    import pybullet_data

    folders = [*asset_folders(inputs), pathlib.Path(pybullet_data.getDataPath()), pathlib.Path(args.out),
               *(pathlib.Path(r) for r in args.asset_root or [])]
    resolved = (f.expanduser().resolve() for f in folders)
    return [str(f) for f in dict.fromkeys(resolved) if f.is_dir()]


def ros_argv(ros_args) -> list | None:
    """What rclpy.init takes for a command's own node: its ROS arguments (after --ros-args), if any."""
    return ["aa", "--ros-args", *ros_args] if ros_args else None


def session_domain(arg_domain, environ) -> tuple:
    """(ROS domain, given on purpose) of a command: ``--domain``, else ``$ROS_DOMAIN_ID``, else a random one.

    A random domain is for a private graph; a given one may hold a graph to use.

    Raises
    ------
    RuntimeError
        ``$ROS_DOMAIN_ID`` is set but not a domain id (0..232).
    """
    if arg_domain is not None:
        return int(arg_domain), True
    text = environ.get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return random_domain(), False
    try:
        domain = int(text)
    except ValueError:
        domain = -1
    if not 0 <= domain <= 232:
        raise RuntimeError(f"ROS_DOMAIN_ID={text!r} is not a ROS domain id (0..232)")
    return domain, True


class GraphSession:
    """An rclpy client on ``domain`` with action clients, and a private graph if none runs there.

    ``annotate``/``rollouts`` say which action servers the command needs: a
    graph on ``--domain`` is used when it serves them; otherwise a private graph
    is started (its rollout node starting its workers right away when
    ``rollouts``), supervised (a node that dies is restarted) and waited for.
    ``inputs`` are the assets and bags the command reads: a private graph may
    read their folders (see :func:`private_asset_roots`).
    """

    def __init__(self, args, annotate: bool = True, rollouts: bool = False, inputs=()):
        self.args = args
        self.annotate = annotate
        self.rollouts = rollouts
        self.inputs = list(inputs)
        self.domain, self.domain_given = session_domain(args.domain, os.environ)
        self.out_dir = pathlib.Path(args.out).resolve()
        self.ros_args = list(getattr(args, "ros_args", None) or [])
        self.graph = None

    def __enter__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from aa_interfaces.action import Annotate, CollectRollouts
        from aa_ros import qos
        from aa_ros.spin import serial_action_client

        lock = threading.Lock()   # requests and spinning take turns (see serial_action_client)
        SerialActionClient = serial_action_client(lock)

        # a private graph and this client see only this machine; rmw reads the range at init,
        # so the setting need not outlive it
        saved = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
        if not self.domain_given:
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        try:
            rclpy.init(args=ros_argv(self.ros_args), domain_id=self.domain)
        finally:
            if saved is None:
                os.environ.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
            else:
                os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = saved
        self.node = rclpy.create_node("aa_cli")
        self.client = SerialActionClient(self.node, Annotate, qos.ANNOTATE_ACTION)
        self.rollout_client = SerialActionClient(self.node, CollectRollouts, qos.COLLECT_ROLLOUTS_ACTION)
        self.annotate_watch = ServerWatch(self.node, qos.ANNOTATE_ACTION)
        self.rollout_watch = ServerWatch(self.node, qos.COLLECT_ROLLOUTS_ACTION)
        wanted = [(c, name) for c, name, want in ((self.client, qos.ANNOTATE_ACTION, self.annotate),
                                                  (self.rollout_client, qos.COLLECT_ROLLOUTS_ACTION, self.rollouts))
                  if want]
        needed = [c for c, _ in wanted]
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._stop = threading.Event()

        def spin():
            while not self._stop.is_set():
                # a message wakes the wait at once; the timeout only bounds how long a request
                # waits for the lock (at 0.01 s the loop woke 100 times a second through a batch)
                with lock:
                    self.executor.spin_once(timeout_sec=0.05)
                time.sleep(0.0005)  # a waiting request gets the lock

        self.spinner = threading.Thread(target=spin, daemon=True)
        self.spinner.start()
        try:
            # a domain given on purpose likely has a graph: give discovery time to find it (on
            # a loaded machine 1 s was too little, and a second graph started beside the first)
            wait = DISCOVERY_WAIT if self.domain_given else 0.0
            found = [c.wait_for_server(timeout_sec=wait) for c in needed]
            if not all(found) and self._graph_nodes():
                # a graph is starting on this domain (its nodes are up, their servers not yet):
                # wait for it, never start a second graph beside it
                deadline = time.monotonic() + GRAPH_START_TIMEOUT
                found = [ok or c.wait_for_server(timeout_sec=max(0.1, deadline - time.monotonic()))
                         for c, ok in zip(needed, found)]
            if any(found) and not all(found):  # a graph is there: give its other nodes a moment
                found = [ok or c.wait_for_server(timeout_sec=10.0) for c, ok in zip(needed, found)]
            if any(found) and not all(found):
                # a graph runs there but lacks a node this command needs: never start a second one
                missing = ", ".join(name for (_, name), ok in zip(wanted, found) if not ok)
                raise RuntimeError(f"the graph on ROS domain {self.domain} has no {missing}")
            if not all(found):
                sys.stderr.write(f"starting the graph on ROS domain {self.domain} "
                                 f"({self.args.validators} validators, {self.args.optimizers} optimizers)\n")
                self.out_dir.mkdir(parents=True, exist_ok=True)  # an asset root must exist
                self.graph = Graph(self.domain, self.args.validators, self.out_dir,
                                   log_dir=self.out_dir / "logs" if self.args.logs else None,
                                   rollout_workers=getattr(self.args, "workers", None) or 2,
                                   prestart_rollouts=self.rollouts,
                                   asset_roots=private_asset_roots(self.args, self.inputs),
                                   localhost_only=not self.domain_given, extra_params=self.ros_args,
                                   log=log_line, optimizers=self.args.optimizers).start()
                self.graph.start_supervisor()
                deadline = time.monotonic() + GRAPH_START_TIMEOUT
                for c in needed:
                    while not c.wait_for_server(timeout_sec=0.5):
                        broken = self.graph.broken()
                        if broken or time.monotonic() > deadline:
                            raise RuntimeError(f"the graph did not come up ({broken or 'timed out'}; "
                                               "run with --logs to see why)")
                if self.annotate:
                    wait_for_pools(self.node, deadline)
            else:
                ignored = [flag for flag, used in
                           (("--workers", self.rollouts and getattr(self.args, "workers", None) is not None),
                            ("--asset-root", getattr(self.args, "asset_root", None))) if used]
                if ignored:
                    sys.stderr.write(f"using the graph running on ROS domain {self.domain}; "
                                     f"{' and '.join(ignored)} apply to graphs this command starts\n")
        except BaseException:
            self.__exit__()
            raise
        return self

    def _graph_nodes(self) -> list:
        """Names of this project's nodes in this namespace of the domain (a graph may be starting there)."""
        ours = {m.split(".")[0] for m in NODE_MODULES}
        workers = tuple(f"aa_{word}" for word, _ in POOLS.values())
        here = self.node.get_namespace()
        return [n for n, ns in self.node.get_node_names_and_namespaces()
                if ns == here and (n in ours or n.startswith(workers))]

    def __exit__(self, *exc):
        import rclpy

        if self.graph is not None:
            self.graph.stop()
        self._stop.set()
        self.spinner.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown()


def log_line(line: str) -> None:
    """A line on stderr that does not run into the progress line."""
    sys.stderr.write(("\n" if sys.stderr.isatty() else "") + line + "\n")
    sys.stderr.flush()


def progress_bar(finished: int, fractions, total: int, width: int = 30) -> str:
    """``width`` characters, ``#`` for the done part of ``total`` assets.

    Assets in flight count by their stage fraction, so a single asset's bar
    fills as it goes instead of jumping from empty to full.
    """
    done = (finished + sum(min(max(float(f), 0.0), 1.0) for f in fractions)) / max(total, 1)
    filled = min(width, int(width * done))
    return "#" * filled + "-" * (width - filled)


class BatchRunner:
    """Keeps up to ``--parallel`` annotate goals in flight and shows one progress line.

    ``assets`` are batch items: an asset path, or an ``(active, partner)`` pair whose partner
    (the passive object of pairwise skills) goes with the goal as ``partner_uri``. A goal is
    sent only while the coordinator is on the graph; one whose coordinator goes away is
    reported failed (see :class:`TrackedGoal`) and the batch goes on once a coordinator is back.
    Each report names its ``asset`` (the active one, as given) and ``partner`` (None without one).
    """

    def __init__(self, session, args, assets):
        self.client, self.watch, self.args, self.assets = session.client, session.annotate_watch, args, assets
        self.status = {}
        self.finished = 0
        self._last_draw = 0.0

    def _draw(self, force=False):
        """The progress line: the bar filled by finished assets plus the fractions of those in flight."""
        now = time.monotonic()
        if not force and now - self._last_draw < 0.25:
            return
        self._last_draw = now
        n = len(self.assets)
        bar = progress_bar(self.finished, [frac for _, frac in self.status.values()], n)
        active = "  ".join(f"{name} {stage} {100 * frac:.0f}%" for name, (stage, frac) in
                           list(self.status.items())[:3])
        progress(f"[{bar}] {self.finished}/{n}  {active}")

    def run(self) -> list:
        queue = list(enumerate(self.assets))
        inflight = {}
        reports = [None] * len(self.assets)
        no_server_since = None
        while queue or inflight:
            now = time.monotonic()
            ready = self.client.server_is_ready()
            while queue and ready and len(inflight) < max(1, self.args.parallel):
                i, item = queue.pop(0)
                goal, name = self.goal(item)
                self.status[name] = ("queued", 0.0)

                def on_feedback(msg, name=name):
                    self.status[name] = (msg.feedback.stage, msg.feedback.fraction)
                    self._draw()

                asset, partner = split_item(item)
                doing = f"annotating {asset}" + (f" with partner {partner}" if partner else "")
                inflight[i] = (item, name, TrackedGoal(self.client, self.watch, goal, on_feedback,
                                                       "the coordinator", doing))
            if queue and not inflight and not ready:
                no_server_since = no_server_since or now
                if now - no_server_since > SERVER_GONE_TIMEOUT:
                    for i, item in queue:
                        reports[i] = self._report(item, False, f"no coordinator on the graph for "
                                                  f"{SERVER_GONE_TIMEOUT:.0f} s; not annotated", None)
                    queue.clear()
            else:
                no_server_since = None
            for i, (item, name, tracked) in list(inflight.items()):
                try:
                    response = tracked.poll()
                except GoalLost as exc:
                    reports[i] = self._report(item, False, str(exc), None)
                else:
                    if response is None:
                        continue
                    result = response.result
                    reports[i] = self._report(item, bool(result.success), result.message, result)
                del inflight[i]
                self.status.pop(name, None)
                self.finished += 1
                self._draw(force=True)
            time.sleep(0.02)
        if sys.stderr.isatty():
            sys.stderr.write("\n")
        return reports

    def goal(self, item) -> tuple:
        """(Annotate goal, progress name) of a batch item."""
        from aa_interfaces.action import Annotate

        asset, partner = split_item(item)
        name = pathlib.Path(asset).name + (f"+{pathlib.Path(partner).name}" if partner else "")
        goal = Annotate.Goal(asset_uri=uri_of(asset), skills=item_skills(self.args.skills, partner),
                             embodiment=self.args.embodiment or "", seed=self.args.seed,
                             candidate_budget=self.args.budget, partner_uri=uri_of(partner) if partner else "")
        return goal, name

    def _report(self, item, success, message, result) -> dict:
        asset, partner = split_item(item)
        banks = list(result.banks) if result is not None else []
        # the skills asked for, then any the coordinator ran for them (a pairwise skill's holding skill)
        skills = list(dict.fromkeys([*item_skills(self.args.skills, partner), *(b.skill for b in banks)]))
        pairs = pair_figures(asset, skills, success, banks)
        report = {"asset": asset, "partner": partner, "success": success, "message": message,
                  "bag_path": result.bag_path if result is not None else "",
                  "skills": figures_json(pairs), "_pairs": pairs,
                  "_table": format_asset(asset + (f" (partner {partner})" if partner else ""), pairs)}
        if result is not None and success:
            report["movable_parts"] = part_figures(result, skills)
            report["annotation"] = annotation_summary(result.annotation, result.bag_path)
            report["_table"] += "\n" + format_annotation(report["annotation"])
        if self.args.json:
            report["candidates"] = candidate_records(banks)
            report.pop("_table")
        return report


def wait_for_pools(node, deadline):
    """Until a validator and an optimizer are on the graph (or ``deadline``)."""
    from aa_ros import qos

    while time.monotonic() < deadline:
        prefixes = [node.resolve_service_name(p) + "/" for p in (qos.VALIDATOR_PREFIX, qos.OPTIMIZER_PREFIX)]
        names = [n for n, _ in node.get_service_names_and_types()]
        if all(any(n.startswith(p) for n in names) for p in prefixes):
            return
        time.sleep(0.2)


def as_bag(target: str):
    """``target`` as a bag path (a rosbag2 directory or an .mcap file), or None for an asset."""
    path = pathlib.Path(target).expanduser()
    if path.is_dir() and ((path / "metadata.yaml").is_file() or any(path.glob("*.mcap"))):
        return path.resolve()
    if path.is_file() and path.suffix == ".mcap":
        return path.resolve()
    return None


def collect_rollouts(session, goal, target: str):
    """Send a CollectRollouts goal on ``target``, show its feedback, return (status, result).

    Ctrl-C cancels it. Raises GoalLost when it is rejected or the rollout node goes away with it.
    """
    def on_feedback(msg):
        f = msg.feedback
        progress(f"rollouts: {f.episodes_done}/{f.episodes_total} episodes ({100 * f.fraction:.0f}%), "
                  f"{f.policy} successes {f.successes}")

    tracked = TrackedGoal(session.rollout_client, session.rollout_watch, goal, on_feedback,
                          "the rollout node", f"collecting rollouts on {target}")
    try:
        while (answer := tracked.poll()) is None:
            time.sleep(0.05)
    except KeyboardInterrupt:
        if tracked.handle is None:
            raise
        sys.stderr.write("\ncancelling the collection\n")
        tracked.handle.cancel_goal_async()
        future = tracked.handle.get_result_async()
        deadline = time.monotonic() + 60.0
        while not future.done():
            if time.monotonic() > deadline:
                raise RuntimeError("the rollout node did not answer the cancel")
            time.sleep(0.05)
        answer = future.result()
    if sys.stderr.isatty():
        sys.stderr.write("\n")
    return answer.status, answer.result
