"""aa_rollout_node: full-robot execution of ranked bank candidates.

Hosts /aa/collect_rollouts (action). Keeps the latest banks (/aa/candidate_banks)
and annotation (/aa/annotations) of the last CACHED_ASSETS assets, runs randomised episodes on a pool
of PyBullet worker processes (:mod:`aa_rollout_node.workers`), publishes every
rollout on /aa/rollouts as it arrives, records banks, rollouts and the pruned
banks into an mcap bag, writes VQA pairs next to it and answers with the
collection metrics.

Playback: the bag also holds what robot_state_publisher-like tools need to
show each episode in RViz or Foxglove: /robot_description (the URDF of the
robot, latched, once), /tf_static (``world -> <root link>`` at the root pose of
the skill's :meth:`~aa_core.skills.skill.Skill.rollout_robot`: the arm's
``arm.base_*``, a mobile base's origin; once), and per joint sample a
/joint_states message and a /tf message with
``world -> asset/<name>`` where the object was then, both with the sample's
stamp. A rollout without recorded object poses (an executor that records none) puts
the asset frame on /tf_static instead, at the pose its scene settled in, at
its episode's start; the next rollout with poses takes it off /tf_static again
(a new /tf_static message without it), since tf2 wants a frame either static or
moving. Episodes are laid end to end on the bag's clock
(:class:`~aa_rollout_node.collection.PlaybackClock`); each /aa/rollouts
message is stamped with its episode's start.

Faults: an episode whose worker dies or hangs is run again by the pool (up
to ``episode_attempts`` tries). Each rollout is written to the bag (flushed)
before it is published, so a node killed outright leaves every rollout a
subscriber saw in the bag. On SIGTERM/SIGINT the running collection stops
dispatching, its goal is aborted with a "shutting down" message, the bag is
closed (footer written) and only then are the workers stopped.
:func:`aa_ros.spin.run_node` keeps spinning for up to ``SHUTDOWN_GRACE`` seconds
meanwhile, so the client hears the abort.

Paths: with ``asset_roots`` set, a goal's ``bag_path`` must resolve under those
roots or ``output_dir``, and assets (the banks' ``asset_uri``) under the roots;
assets are loaded in a child process (:func:`aa_core.assets.isolated.load_untrusted`).
"""
from __future__ import annotations

import contextlib
import logging
import math
import os
import pathlib
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Dict, List, Optional

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from std_msgs.msg import String

from aa_core.arm.description import robot_description
from aa_core.assets.roots import ANY, AssetRoots, file_uri_path
from aa_core import skills
from aa_core.errors import ConfigError
from aa_core.assets.isolated import LoadLimits, load_untrusted
from aa_core.banks.ranking import ranked_candidates
from aa_core.rollout import metrics as rollout_metrics
from aa_interfaces.action import CollectRollouts
from aa_interfaces.msg import AssetAnnotation, CandidateBank, Rollout
from aa_ros import params, qos
from aa_ros.base import AANode
from aa_ros.bag import BagWriter, read_messages, topic_name
from aa_ros.conversions import (anchor_from_msg, bank_from_msg, bank_msg, keypoint_from_msg, metrics_msg,
                                part_from_msg, region_from_msg, rollout_msg)
from aa_ros.spin import Work, finish_goal, run_node
from aa_ros.tf import WORLD_FRAME, StaticFrames, joint_states, rollout_object_frames, time_msg, transform

from .collection import (PlaybackClock, annotation_of, bank_key, banks_for, complete_part_names, latest_banks,
                         new_bag_dir, part_names, partner_of, prune_bank, vqa_lines)
from .workers import EPISODE_ATTEMPTS, RolloutPool, episode_jobs

SHUTTING_DOWN = "the rollout node is shutting down"
# s without a new bank of an asset after which its banks on the topic count as complete (the
# coordinator publishes one asset's banks back to back)
BANK_SETTLE = 0.5
# assets whose banks from the bank topic are kept for asset_uri goals (the topic itself latches
# only BANK_QOS.depth banks); older ones need bag_path
CACHED_ASSETS = 32


@dataclass(frozen=True)
class RolloutConfig:
    config_dir: pathlib.Path
    output_dir: pathlib.Path
    default_embodiment: str
    rollout_workers: int
    max_episodes: int
    vqa: bool
    episode_timeout: float
    worker_start_timeout: float
    bank_wait: float
    prestart_workers: bool
    episode_attempts: int
    asset_roots: AssetRoots   # empty: any readable path
    load_limits: LoadLimits


class Cancelled(Exception):
    """The client cancelled the goal, or the node is shutting down."""


@dataclass
class _Playback:
    """What a collection's playback topics are built from, episode after episode."""

    clock: PlaybackClock
    frames: StaticFrames      # world -> base link, and world -> the asset frame while it is not moving
    asset_frame: str


@dataclass(frozen=True)
class _Plan:
    """A checked goal: everything a collection needs, decided before any work."""

    asset: object
    skill: str
    emb: object
    robot: object             # the skill's RolloutRobot for emb
    bank_msgs: tuple          # CandidateBank messages used, as received / read
    banks: tuple              # the same as aa_core Banks
    candidates: tuple         # ranked, best first
    names: Dict[str, str]     # anchor_id -> part name for VQA
    episodes: int
    seed: int
    baseline: bool
    partner: object = None    # a pairwise skill's passive object (aa_core Asset), the banks' frame
    note: str = ""            # said in the result's message (a policy asked for that cannot run)


def _uri_key(uri: str) -> str:
    """Comparable form of an asset URI: paths (and file:// URIs) resolved, other URIs as given.

    The coordinator stamps banks with the resolved path (``Asset.uri``).
    """
    if uri.startswith("file://"):
        uri = uri[len("file://"):]
    if "://" in uri or not uri:
        return uri
    return os.path.realpath(os.path.expanduser(uri))


def _keep_latest(cache: OrderedDict, key: str) -> None:
    """Mark ``key`` as the newest entry and drop the oldest beyond CACHED_ASSETS."""
    cache.move_to_end(key)
    while len(cache) > CACHED_ASSETS:
        cache.popitem(last=False)


def _runnable_skills(emb_file) -> List[str]:
    """The skills ``emb_file`` serves that have a full-robot executor, in registry order."""
    return [s for s in skills.implemented() if skills.get(s).executor and s in emb_file.skills]


class RolloutNode(AANode):
    def __init__(self):
        super().__init__("aa_rollout_node")
        self.cfg = self._read_parameters()
        self._group = ReentrantCallbackGroup()
        self._core_log = logging.getLogger("aa_rollout_node")
        self._lock = threading.Lock()     # guards the two maps below
        # the latest assets' banks and annotations, oldest evicted: a long batch must not grow the node
        self._banks: "OrderedDict[str, Dict[tuple, CandidateBank]]" = OrderedDict()
        self._bank_arrived: Dict[str, float] = {}       # asset key -> monotonic time of its latest bank
        self._annotations: "OrderedDict[str, AssetAnnotation]" = OrderedDict()
        self._busy = threading.Lock()     # one collection at a time: the workers are shared
        self._pool: Optional[RolloutPool] = None
        self.work = Work()                 # run_node stops it gracefully on SIGTERM
        self._asset_roots = self.cfg.asset_roots
        self._bag_roots: AssetRoots = ANY
        if self._asset_roots:
            # a goal may also name a bag this node wrote (e.g. to collect on pruned banks)
            self.cfg.output_dir.mkdir(parents=True, exist_ok=True)
            self._bag_roots = AssetRoots([*self._asset_roots.roots, self.cfg.output_dir])
        self._rollout_pub = self.create_publisher(Rollout, qos.ROLLOUT_TOPIC, qos.ROLLOUT_QOS)
        self._bank_pub = self.create_publisher(CandidateBank, qos.BANK_TOPIC, qos.BANK_QOS)
        self.create_subscription(CandidateBank, qos.BANK_TOPIC, self._on_bank, qos.BANK_QOS,
                                 callback_group=self._group)
        self.create_subscription(AssetAnnotation, qos.ANNOTATION_TOPIC, self._on_annotation,
                                 qos.ANNOTATION_QOS, callback_group=self._group)
        self._action = ActionServer(self, CollectRollouts, qos.COLLECT_ROLLOUTS_ACTION, self._on_goal,
                                    goal_callback=lambda _: GoalResponse.ACCEPT,
                                    cancel_callback=lambda _: CancelResponse.ACCEPT,
                                    result_timeout=qos.ACTION_RESULT_TIMEOUT, callback_group=self._group)
        if self.cfg.prestart_workers:
            # only launches the processes; the first goal waits for them to be ready
            emb_file = self.embodiment(self.cfg.default_embodiment)
            runnable = _runnable_skills(emb_file)
            if runnable:
                self._pool_for(emb_file.name, runnable[0])
            else:
                self.get_logger().warning(f"prestart_workers: {emb_file.name} serves no skill with an executor")
        self.get_logger().info(f"ready; {self.cfg.rollout_workers} rollout workers, bags go to "
                               f"{self.cfg.output_dir}")

    def _read_parameters(self) -> RolloutConfig:
        p = self.param
        cfg = RolloutConfig(
            config_dir=self.config_dir_parameter(),
            output_dir=pathlib.Path(p("output_dir", "annotations", "rollout bags are written under this folder")),
            default_embodiment=p("default_embodiment", "franka_panda", "embodiment when a goal gives none"),
            rollout_workers=p("rollout_workers", 2, "worker processes, one PyBullet world each"),
            max_episodes=p("max_episodes", 10000, "goals asking for more episodes per policy are refused"),
            vqa=p("vqa", True, "write VQA pairs (JSON lines) next to each rollout bag"),
            episode_timeout=p("episode_timeout", 600.0,
                              "s an episode may take before its worker is killed and the episode run again"),
            worker_start_timeout=p("worker_start_timeout", 180.0, "s a worker may take to start"),
            bank_wait=p("bank_wait", 5.0,
                        "s an asset_uri goal waits for that asset's banks to arrive on the bank topic"),
            prestart_workers=p("prestart_workers", False,
                               "start the workers (of the default embodiment's first skill with an "
                               "executor) with the node instead of at the first goal"),
            episode_attempts=p("episode_attempts", EPISODE_ATTEMPTS,
                               "tries per episode when its worker dies or hangs; 1 = never re-run"),
            asset_roots=params.asset_roots(self, "folders the assets and the goals' bags must lie in "
                                           "(bags may also be in output_dir); empty: any readable path"),
            load_limits=params.load_limits(self),
        )
        if min(cfg.rollout_workers, cfg.max_episodes, cfg.episode_attempts) < 1:
            raise ConfigError("rollout_workers, max_episodes and episode_attempts must be >= 1")
        if min(cfg.episode_timeout, cfg.worker_start_timeout) <= 0 or cfg.bank_wait < 0:
            raise ConfigError("episode_timeout and worker_start_timeout must be > 0, bank_wait >= 0")
        return cfg

    # ------------------------------------------------------------ topics

    def _on_bank(self, msg: CandidateBank) -> None:
        with self._lock:
            key = _uri_key(msg.asset_uri)
            self._banks.setdefault(key, {})[bank_key(msg)] = msg
            self._bank_arrived[key] = time.monotonic()
            _keep_latest(self._banks, key)

    def _on_annotation(self, msg: AssetAnnotation) -> None:
        with self._lock:
            key = _uri_key(msg.asset_uri)
            self._annotations[key] = msg
            _keep_latest(self._annotations, key)

    # ------------------------------------------------------------ action

    def _on_goal(self, goal_handle):
        def feedback(**fields):
            self._publish(goal_handle.publish_feedback, CollectRollouts.Feedback(**fields))

        with self.work.request():
            result = self._run(goal_handle.request, feedback,
                               lambda: goal_handle.is_cancel_requested or self._stopping())
            try:
                return finish_goal(goal_handle, result)
            except Exception as exc:
                if not self._stopping():
                    raise
                # the context is gone, so the client cannot hear the end anyway
                self.get_logger().warning(f"could not end the goal while shutting down: {exc}")
                return result

    def _stopping(self) -> bool:
        """Told to stop (SIGINT/SIGTERM), or the context is already gone."""
        return self.work.stopping.is_set() or not self.context.ok()

    def _publish(self, publish, msg) -> None:
        """``publish(msg)``, turning the failure of a shut-down context into Cancelled."""
        try:
            publish(msg)
        except Exception:
            if self._stopping():  # SIGTERM shut the context down under a running collection
                raise Cancelled() from None
            raise

    def _run(self, goal, feedback, cancelled) -> CollectRollouts.Result:
        result = CollectRollouts.Result()
        if not self._busy.acquire(blocking=False):
            result.success, result.message = False, "busy: a rollout collection is already running"
            return result
        try:
            plan = self._check_goal(goal, cancelled)
            self._collect(plan, result, feedback, cancelled)
        except Cancelled:
            result.success = False
            result.message = SHUTTING_DOWN if self._stopping() else "cancelled"
        except Exception as exc:  # bad input or a bug: either way the client gets an answer
            self.fail(result, exc)
        finally:
            self._busy.release()
        if not result.success:
            self.get_logger().warning(f"goal {goal.bag_path or goal.asset_uri or '(no bag, no asset)'}: "
                                      f"{result.message}")
        return result

    # ------------------------------------------------------------ checking a goal

    def _check_goal(self, goal, cancelled) -> _Plan:
        """Everything that can be wrong with a goal, found before any episode runs."""
        if bool(goal.bag_path) == bool(goal.asset_uri):
            raise ConfigError("give exactly one of bag_path and asset_uri"
                              + (" (both were given)" if goal.bag_path else ""))
        if not 1 <= goal.episodes <= self.cfg.max_episodes:
            raise ConfigError(f"episodes must be in 1..{self.cfg.max_episodes}, got {goal.episodes}")
        emb_file = self.embodiment(goal.embodiment or self.cfg.default_embodiment)
        runnable = _runnable_skills(emb_file)
        if not goal.skill and not runnable:
            raise ConfigError(f"embodiment {emb_file.name!r} serves no skill with a full-robot executor")
        skill = goal.skill or runnable[0]
        if skills.get(skill).executor is None:
            raise ConfigError(f"skill {skill!r} has no full-robot executor, so its banks cannot be "
                              f"rolled out; skills with one: {', '.join(runnable) or 'none'}")
        emb = skills.get(skill).configure(emb_file)
        robot = skills.get(skill).rollout_robot(emb)
        if goal.bag_path:
            source, bank_msgs, annotation, others = self._banks_from_bag(goal.bag_path)
        else:
            source = goal.asset_uri
            bank_msgs, annotation = self._banks_from_topic(goal.asset_uri, cancelled)
            others = []
        uris = sorted({m.asset_uri for m in bank_msgs})
        if len(uris) > 1:
            raise ConfigError(f"{source} holds banks of several assets ({', '.join(uris)}); give one")
        chosen = banks_for(bank_msgs, skill, emb.name)
        if not chosen:
            have = sorted({(m.skill, m.embodiment) for m in bank_msgs})
            raise ConfigError(f"{source}: no {skill} banks for embodiment {emb.name} (banks present: "
                              + ", ".join(f"{s}/{e}" for s, e in have) + ")")
        banks = tuple(bank_from_msg(m) for m in chosen)
        candidates = tuple(ranked_candidates(banks, skill))
        if not candidates:
            raise ConfigError(f"{source}: the {skill} banks hold no candidates")
        # the banks' URI, not the goal's: that is the file the episodes load
        asset = load_untrusted(uris[0], self._asset_roots, self.cfg.load_limits, logger=self._core_log)
        partner, baseline, note = None, bool(goal.baseline), ""
        if skills.get(skill).pairwise:
            partner = self._partner(source, chosen, others)
            if baseline:
                # its verdict needs a bank candidate's target (aa_core.skills.pairwise.executor)
                baseline, note = False, f"no baseline: the {skill} executor has no no-annotation baseline"
        names = {}
        if annotation is not None:
            names = part_names([anchor_from_msg(a) for a in annotation.anchors],
                               [part_from_msg(p) for p in annotation.parts],
                               [region_from_msg(r) for r in annotation.regions],
                               [keypoint_from_msg(k) for k in annotation.keypoints])
        names = complete_part_names(names, (c.anchor_id for c in candidates))
        return _Plan(asset=asset, skill=skill, emb=emb, robot=robot, bank_msgs=tuple(chosen), banks=banks,
                     candidates=candidates, names=names, episodes=int(goal.episodes), seed=int(goal.seed),
                     baseline=baseline, partner=partner, note=note)

    def _partner(self, source: str, bank_msgs, annotations):
        """The passive object pairwise banks are in (their note names it), loaded like the asset.

        Its URI comes from its annotation in the bag or on the annotation topic, else from the note.
        """
        with self._lock:
            cached = list(self._annotations.values())
        ref = partner_of(bank_msgs, list(annotations) + cached)
        if ref is None or not ref.uri:
            raise ConfigError(f"{source}: the {bank_msgs[0].skill} banks do not name their partner (the passive "
                              "object their poses are in); annotate the pair again")
        partner = load_untrusted(ref.uri, self._asset_roots, self.cfg.load_limits, logger=self._core_log)
        if partner.asset_id != ref.asset_id:
            raise ConfigError(f"{source}: the partner {ref.uri} has changed since its banks were made (asset_id "
                              f"{partner.asset_id}, the banks name {ref.asset_id})")
        return partner

    def _banks_from_bag(self, bag_path: str):
        # a bag that does not exist is reported as such, wherever it was looked for
        if not file_uri_path(bag_path).exists():
            raise ConfigError(f"no such bag: {bag_path}")
        path = self._bag_roots.resolve(bag_path, "bag")
        if path.is_dir():  # its files too: a link in a bag folder could point anywhere
            for f in path.iterdir():
                self._bag_roots.check(f, "bag file")
        banks, annotations = [], []
        try:
            for topic, _, _, msg in read_messages(path, topics=(qos.BANK_TOPIC, qos.ANNOTATION_TOPIC)):
                (banks if topic == topic_name(qos.BANK_TOPIC) else annotations).append(msg)
        except Exception as exc:  # mcap, yaml and deserialisation errors all mean: not a usable bag
            raise ConfigError(f"cannot read bag {bag_path}: {type(exc).__name__}: {exc}") from exc
        if not banks:
            raise ConfigError(f"bag {bag_path} holds no banks on {qos.BANK_TOPIC}")
        # later banks (e.g. pruned by an earlier collection) replace the ones they came from
        banks = latest_banks(banks)
        # a pairwise bag holds the active asset's annotation and its partner's: the banks' asset's is the one
        annotation = annotation_of(annotations, banks[0].asset_id)
        if annotation is None:
            with self._lock:
                annotation = self._annotations.get(_uri_key(banks[0].asset_uri))
        return bag_path, banks, annotation, annotations

    def _banks_from_topic(self, asset_uri: str, cancelled):
        key = _uri_key(asset_uri)
        # The coordinator publishes the banks just before it answers its client, so a client that
        # goes straight on to ask for rollouts may be a moment ahead of the bank topic, or see only
        # the first of an asset's banks (one per anchor): wait until they stop coming.
        deadline = time.monotonic() + self.cfg.bank_wait
        while True:
            with self._lock:
                banks = list(self._banks.get(key, {}).values())
                annotation = self._annotations.get(key)
                quiet = time.monotonic() - self._bank_arrived.get(key, -math.inf)
            if (banks and quiet >= BANK_SETTLE) or time.monotonic() >= deadline:
                break
            if cancelled():
                raise Cancelled()
            time.sleep(0.1)
        if not banks:
            raise ConfigError(f"no banks received on {qos.BANK_TOPIC} for {asset_uri}; annotate it first "
                              "(aa annotate, /aa/annotate) or give bag_path")
        return banks, annotation

    # ------------------------------------------------------------ running a collection

    def _pool_for(self, embodiment: str, skill: str) -> RolloutPool:
        """The worker pool for ``embodiment`` and ``skill``, replacing a pool built for others."""
        if self._pool is not None and ((self._pool.embodiment, self._pool.skill) != (embodiment, skill)
                                       or self._pool.closed):
            self._pool.close()
            self._pool = None
        if self._pool is None:
            self._pool = RolloutPool(embodiment, skill, self.cfg.config_dir, self.cfg.rollout_workers,
                                     logger=self._core_log, start_timeout=self.cfg.worker_start_timeout,
                                     episode_timeout=self.cfg.episode_timeout,
                                     max_attempts=self.cfg.episode_attempts,
                                     overrides=self.embodiment_overrides.get(embodiment)).start()
        return self._pool

    def _collect(self, plan: _Plan, result, feedback, cancelled) -> None:
        t_start = time.monotonic()
        bag_path = new_bag_dir(self.cfg.output_dir, plan.asset.name, plan.seed, time.strftime("%Y%m%d-%H%M%S"))
        collection_id = bag_path.name
        pool = self._pool_for(plan.emb.name, plan.skill)
        tracker = rollout_metrics.DropTracker(plan.robot.drop_after)
        policies = ["bank"] + (["baseline"] if plan.baseline else [])
        total = plan.episodes * len(policies)
        done, errors = 0, []
        per_policy: Dict[str, tuple] = {}
        vqa_path = bag_path / f"{bag_path.name}-vqa.jsonl" if self.cfg.vqa else None
        self.get_logger().info(f"{plan.asset.name}: {plan.episodes} episodes x {', '.join(policies)}, "
                               f"{len(plan.candidates)} {plan.skill} candidates, bag {bag_path}")
        # the arm's URDF is the one the workers load, so a file that fails here fails them too
        description = robot_description(plan.robot.urdf)
        playback = _Playback(PlaybackClock(), StaticFrames(), plan.asset.frame_id)
        # workers first: a pool that cannot start fails the goal before a bag exists
        pool.wait_ready(cancelled)
        if cancelled():
            raise Cancelled()
        # from here on the bag exists, also for a goal cancelled half-way
        result.bag_path = str(bag_path)
        result.vqa_path = str(vqa_path) if vqa_path else ""
        with BagWriter(bag_path, qos_of=qos.topic_qos) as bag, (open(vqa_path, "w", encoding="utf-8") if vqa_path
                                          else contextlib.nullcontext()) as vqa:
            for m in plan.bank_msgs:
                bag.write(qos.BANK_TOPIC, m, offered_qos_profiles=qos.BANK_QOS)
            now = self.get_clock().now()
            base = transform(WORLD_FRAME, description.root_link,
                             plan.robot.root, now.to_msg())
            bag.write_many([(qos.ROBOT_DESCRIPTION_TOPIC, String(data=description.urdf), now),
                            (qos.TF_STATIC_TOPIC, playback.frames.add([base]), now)])
            for policy in policies:
                t_policy = time.monotonic()
                rollouts: List = []
                successes = 0
                candidates = plan.candidates   # a runner's baseline takes from them what it may (workers.py)
                jobs = episode_jobs(policy, plan.episodes, plan.seed)
                for res in pool.run(plan.asset, candidates, jobs, dropped=lambda: tracker.dropped,
                                    cancelled=cancelled, partner=plan.partner):
                    done += 1
                    if res.attempts > 1:
                        self.get_logger().warning(f"{policy} episode {res.job.episode} took {res.attempts} "
                                                  "attempts: its worker died or hung")
                    if res.ok:
                        r = res.rollout
                        rollouts.append(r)
                        successes += bool(r.success)
                        self._record(bag, vqa, r, collection_id, plan.names, playback, plan.asset.joints)
                        if policy == "bank":
                            newly = tracker.record(r)
                            if newly:
                                self.get_logger().info(f"dropped after failed executions: {', '.join(newly)}")
                    else:
                        errors.append(f"{policy} episode {res.job.episode}: {res.error}")
                        self.get_logger().error(errors[-1])
                    feedback(episodes_done=done, episodes_total=total, successes=successes, policy=policy,
                             fraction=float(done) / total)
                if cancelled():
                    raise Cancelled()
                per_policy[policy] = (rollouts, time.monotonic() - t_policy)
                if policy == "bank":
                    self._write_pruned(bag, plan, tracker.dropped, collection_id, playback.clock)
        bank_rollouts, bank_wall = per_policy["bank"]
        result.metrics = metrics_msg(rollout_metrics.collection_metrics(bank_rollouts, bank_wall).items())
        if "baseline" in per_policy:
            base_rollouts, base_wall = per_policy["baseline"]
            result.baseline_metrics = metrics_msg(
                rollout_metrics.collection_metrics(base_rollouts, base_wall).items())
        result.dropped_candidates = sorted(tracker.dropped)
        result.episodes = len(bank_rollouts)
        summary = "; ".join(f"{policy} {sum(r.success for r in rs)}/{len(rs)} succeeded"
                            for policy, (rs, _) in per_policy.items())
        result.success = not errors
        result.message = (f"{plan.asset.name}: {summary}; {len(tracker.dropped)} candidates dropped "
                          f"({time.monotonic() - t_start:.1f} s)" + (f"; {plan.note}" if plan.note else ""))
        if errors:
            result.message += f"; {len(errors)} episode(s) failed: " + "; ".join(errors[:5])
        self.get_logger().info(result.message)

    def _record(self, bag, vqa, r, collection_id, names, playback: _Playback, joints=()) -> None:
        """Record one rollout with its playback topics, write its VQA pairs, then publish it.

        Recording first (BagWriter flushes each message): a node killed at any
        point has every rollout a subscriber received in its bag.
        """
        start = playback.clock.start(self.get_clock().now().nanoseconds, r.times[-1] if r.times else 0.0)
        stamp = time_msg(start)
        m = rollout_msg(r, stamp, collection_id=collection_id)
        statics, moving = rollout_object_frames(playback.frames, playback.asset_frame, r, start)
        # one chunk: an episode's playback topics and its rollout reach the disk together
        bag.write_many([*([(qos.TF_STATIC_TOPIC, statics, start)] if statics is not None else []),
                        *((qos.JOINT_STATES_TOPIC, js, t)
                          for t, js in joint_states(r.joint_names, r.times, r.joint_positions, start)),
                        *((qos.TF_TOPIC, tf, t) for t, tf in moving),
                        (qos.ROLLOUT_TOPIC, m, start)])
        if vqa is not None:
            lines = vqa_lines(rollout_metrics.vqa_pairs(r, names, joints), collection_id, r)
            vqa.write("".join(line + "\n" for line in lines))
            vqa.flush()  # a collection cut short keeps the pairs of its finished episodes
        self._publish(self._rollout_pub.publish, m)

    def _write_pruned(self, bag, plan: _Plan, dropped, collection_id, clock: PlaybackClock) -> None:
        """Banks without the candidates execution dropped: recorded and published (latched)."""
        if not dropped:
            return
        note = (f"pruned by rollout collection {collection_id}: candidates that failed "
                f"{plan.robot.drop_after} executions without a success were removed")
        stamp = clock.after(self.get_clock().now().nanoseconds)
        for b in plan.banks:
            pruned = prune_bank(b, dropped, note)
            if pruned is None:
                continue
            m = bank_msg(pruned, time_msg(stamp))
            bag.write(qos.BANK_TOPIC, m, stamp, offered_qos_profiles=qos.BANK_QOS)
            self._publish(self._bank_pub.publish, m)

    def destroy_node(self):
        # run_node has given a running collection its grace period to close its bag
        if self._pool is not None:
            self._pool.close()
        super().destroy_node()


def main(args=None):
    run_node(RolloutNode, threads=4, args=args)


if __name__ == "__main__":
    main()
