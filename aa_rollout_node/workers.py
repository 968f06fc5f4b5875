"""A pool of rollout worker processes, pure of ROS.

Each worker is a process of the ``spawn`` multiprocessing context holding one
episode runner (the skill's executor, e.g. :class:`aa_core.skills.grasp.executor.EpisodeRunner`;
one PyBullet world) for the pool's embodiment, created once and reused for every episode
sent to it. Processes, because PyBullet scales by processes (each its own DIRECT client); ``spawn``, because a
forked copy of a process running rclpy and DDS threads is not safe to use.

Dispatch is asynchronous: :meth:`RolloutPool.run` keeps at most one episode in
flight per worker and yields each :class:`EpisodeResult` as it arrives, so the
caller can publish, record and update its drop tracker while the other workers
keep simulating. Every episode is sent with the ``dropped`` set current at the
moment it is dispatched.

A worker that dies (a PyBullet segfault, a kill) or overruns ``episode_timeout``
costs the episode it held an attempt, not the episode: the pool starts a fresh
process in that worker's slot and puts the episode back at the head of the queue, where
the next idle worker (a surviving one or the fresh one) runs it again - same
job, same seed, with the ``dropped`` set current at the re-dispatch, like any
dispatch (the lost attempt produced no rollout, so nothing depended on the set
it was sent with). Only after ``max_attempts`` lost attempts does the episode
become an error result. An episode the runner itself reports as failed (an
``AnnotateError`` such as a scene that cannot be built, or a bug) is not
re-run: that is deterministic in its seed and would fail again. A worker
that dies between episodes, or a replacement that cannot start, leaves its
slot empty until the next :meth:`RolloutPool.run`, so a broken setup cannot
turn into a respawn loop.

Every job of a run is answered exactly once: each dispatch carries a ticket
the worker echoes with its result, and a result is taken only from the worker
holding that ticket for the current run. A worker given up on is killed and
its pipe closed, so nothing it might still have produced is read; a result
of a cancelled run that arrives during a later one is discarded.

Wire protocol, over one duplex pipe per worker::

    parent -> worker   ("setup", key, asset, candidates, partner)   (partner: None but for pairwise skills)
                       ("episode", key, ticket, job, dropped)
                       None                                 (exit)
    worker -> parent   ("ready", pid) | ("failed", message)    once, at start
                       ("result", key, ticket, job, rollout, error)    per episode
"""
from __future__ import annotations

import logging
import multiprocessing as mp
import os
import pathlib
import signal
import time
import traceback
from collections import deque
from dataclasses import dataclass
from multiprocessing.connection import wait as wait_connections
from typing import Callable, Collection, Dict, Iterator, List, Optional, Sequence

from aa_core.errors import AnnotateError
from aa_core.rollout.types import POLICIES, Rollout

_POLL = 0.2          # s between checks of cancel, timeouts and worker liveness
_STOP_GRACE = 5.0    # s a worker gets to exit on its own before it is terminated
EPISODE_ATTEMPTS = 2  # tries per episode when its worker dies or hangs (1 = never re-run)


class PoolError(AnnotateError):
    """The pool could not start or has no worker left."""


@dataclass(frozen=True)
class EpisodeJob:
    """One episode to run: ``policy`` on the scene drawn from ``seed``."""

    policy: str
    episode: int
    seed: int


@dataclass(frozen=True)
class EpisodeResult:
    """What came back for a job: a rollout, or an error message (never both)."""

    job: EpisodeJob
    rollout: Optional[Rollout] = None
    error: str = ""
    worker: int = -1
    attempts: int = 1  # dispatches it took: > 1 when a worker was lost running it

    @property
    def ok(self) -> bool:
        return self.rollout is not None


def episode_jobs(policy: str, episodes: int, seed: int) -> List[EpisodeJob]:
    """Episodes ``0 .. episodes - 1`` of ``policy``, episode ``k`` on seed ``seed + k``.

    The same ``(episodes, seed)`` gives every policy the same scenes.
    """
    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}; policies are {', '.join(POLICIES)}")
    return [EpisodeJob(policy, k, seed + k) for k in range(episodes)]


# ---------------------------------------------------------------- worker side



def _import_runner(path: str):
    """The class ``module:Name`` names (spawned processes get a name, not a class)."""
    import importlib

    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


def _tie_to_parent() -> None:
    """Worker-side: leave Ctrl-C to the parent, which stops its workers itself.

    A parent that dies outright closes its pipe ends, and a worker reading EOF
    (or failing to send a result) exits. PR_SET_PDEATHSIG is not used: it
    fires when the parent *thread* that started the worker ends, and the
    node starts workers from executor threads.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _worker_main(index: int, embodiment: str, skill: str, config_dir: str, overrides: dict, runner_path: str,
                 conn) -> None:
    """Body of a worker process: build one runner, then serve episodes until told to stop."""
    _tie_to_parent()
    logging.basicConfig(level=logging.INFO,
                        format=f"[rollout worker {index}] %(levelname)s %(name)s: %(message)s")
    log = logging.getLogger(f"aa_rollout_worker_{index}")
    try:
        from aa_core import skills
        from aa_core.embodiment import load_embodiment

        runner_class = _import_runner(runner_path)
        emb = skills.get(skill).configure(load_embodiment(embodiment, pathlib.Path(config_dir), overrides))

        def make_runner():
            return runner_class(emb, logger=log)

        runner = make_runner()
    except Exception as exc:  # reported to the parent, which fails the goal with it
        conn.send(("failed", f"rollout worker {index} could not start: {type(exc).__name__}: {exc}"))
        conn.close()
        return
    conn.send(("ready", os.getpid()))
    collections: Dict[int, tuple] = {}
    try:
        while True:
            try:
                msg = conn.recv()
            except EOFError:  # the parent went away
                break
            if msg is None:
                break
            if msg[0] == "setup":
                _, key, asset, candidates, partner = msg
                collections = {key: (asset, candidates, partner)}  # only the current collection is kept
                continue
            _, key, ticket, job, dropped = msg
            rollout, error, broken = None, "", False
            try:
                asset, candidates, partner = collections[key]
                # a pairwise skill's runner also gets the passive object its candidates' poses are in
                extra = {} if partner is None else {"partner": partner}
                # the baseline gets the bank too: a runner says what its baseline may take from it (the
                # navigation baseline its targets, to give both policies the same tasks; others nothing)
                rollout = runner.run(asset, candidates, job.policy, job.episode, job.seed, dropped=frozenset(dropped),
                                     **extra)
            except AnnotateError as exc:
                error = str(exc)
            except Exception as exc:  # a bug in the episode
                error = f"internal error: {type(exc).__name__}: {exc}"
                log.error("episode %s/%d failed:\n%s", job.policy, job.episode, traceback.format_exc())
                broken = True
            try:
                conn.send(("result", key, ticket, job, rollout, error))
            except OSError:  # the parent went away mid-episode (killed): nobody wants the result
                break
            if broken:  # rebuild the world so the next episode starts clean
                runner.close()
                runner = None
                runner = make_runner()  # if this fails too, the worker exits and the pool reports it
    finally:
        if runner is not None:
            runner.close()
        conn.close()


# ---------------------------------------------------------------- parent side

@dataclass
class _Worker:
    index: int
    process: "mp.process.BaseProcess"
    conn: "mp.connection.Connection"
    spawned: float = 0.0             # monotonic time the process was started
    ready: bool = False
    key: Optional[int] = None        # the collection this worker has been set up with
    job: Optional[EpisodeJob] = None
    job_key: Optional[int] = None    # the run the in-flight job belongs to (stale after a cancel)
    ticket: int = 0                  # of the in-flight dispatch; the worker echoes it with the result
    attempt: int = 0                 # which try of its job the in-flight dispatch is
    started: float = 0.0             # monotonic time the in-flight job was sent


class RolloutPool:
    """``workers`` rollout processes for one embodiment and skill.

    Parameters
    ----------
    embodiment : str
        Name under ``config_dir/embodiments``; every worker builds its runner for it.
    skill : str
        The skill whose candidates the workers execute: each runner gets that
        skill's view of the embodiment.
    config_dir : path-like
    workers : int
        Processes (>= 1).
    logger : logging.Logger, optional
    start_timeout : float, optional
        s a worker may take to import and build its runner.
    episode_timeout : float, optional
        s an episode may run before its worker is killed and the episode
        run again (or, out of attempts, reported as an error).
    runner : str, optional
        ``module:Class`` of the episode runner each worker builds (the
        :class:`aa_core.skills.grasp.executor.EpisodeRunner` contract); by
        default the skill's executor. Tests swap in fakes.
    max_attempts : int, optional
        Dispatches per episode when workers die or hang under it (>= 1; 1
        turns the first loss into an error result).
    overrides : dict, optional
        Values replacing the embodiment file's, by dotted path (the node's
        ``embodiments.<name>.*`` parameters; see ``load_embodiment``).

    Notes
    -----
    :meth:`start` only launches the processes; the first :meth:`run` waits for
    them to be ready, so a pool started when the node starts is warm by the
    time the first goal arrives. Not thread-safe: one :meth:`run` at a time.
    """

    def __init__(self, embodiment: str, skill: str, config_dir, workers: int,
                 logger: Optional[logging.Logger] = None, start_timeout: float = 180.0,
                 episode_timeout: float = 600.0, runner: Optional[str] = None,
                 max_attempts: int = EPISODE_ATTEMPTS, overrides: Optional[dict] = None):
        if workers < 1:
            raise PoolError(f"rollout_workers must be >= 1, got {workers}")
        if max_attempts < 1:
            raise PoolError(f"episode attempts must be >= 1, got {max_attempts}")
        if runner is None:
            from aa_core import skills

            runner = skills.get(skill).executor
            if runner is None:
                raise PoolError(f"skill {skill!r} has no full-robot executor")
        self.embodiment = embodiment
        self.skill = skill
        self.config_dir = str(config_dir)
        self.overrides = dict(overrides or {})
        self.size = workers
        self.start_timeout = start_timeout
        self.episode_timeout = episode_timeout
        self.runner = runner
        self.max_attempts = max_attempts
        self._log = logger or logging.getLogger(__name__)
        self._ctx = mp.get_context("spawn")
        self._workers: List[Optional[_Worker]] = [None] * workers
        self._run_key = 0
        self._tickets = 0
        self._closed = False

    # -- lifecycle

    def start(self) -> "RolloutPool":
        """Launch a process for every empty or dead slot (does not wait for them)."""
        if self._closed:
            raise PoolError("the rollout pool is closed")
        for i, w in enumerate(self._workers):
            if w is not None and w.process.is_alive():
                continue
            if w is not None:
                self._reap(w)
            self._spawn(i)
        return self

    def _spawn(self, i: int) -> _Worker:
        parent, child = self._ctx.Pipe(duplex=True)
        proc = self._ctx.Process(target=_worker_main,
                                 args=(i, self.embodiment, self.skill, self.config_dir, self.overrides, self.runner,
                                       child),
                                 name=f"aa_rollout_worker_{i}", daemon=True)
        proc.start()
        child.close()  # the parent keeps only its end, so a dead worker reads as EOF
        self._workers[i] = _Worker(i, proc, parent, spawned=time.monotonic())
        return self._workers[i]

    def close(self) -> None:
        """Stop every worker (politely, then by signal). Idempotent."""
        self._closed = True
        workers = [w for w in self._workers if w is not None]
        for w in workers:
            try:
                w.conn.send(None)
            except (OSError, ValueError):
                pass
        deadline = time.monotonic() + _STOP_GRACE
        for w in workers:
            w.process.join(max(0.0, deadline - time.monotonic()))
            self._reap(w)
        self._workers = [None] * self.size

    def __enter__(self) -> "RolloutPool":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def wait_ready(self, cancelled: Callable[[], bool] = lambda: False) -> None:
        """Start missing workers and wait until every worker has built its runner.

        Raises
        ------
        PoolError
            A worker failed to start (its message says why) or took longer
            than ``start_timeout``; the pool is closed then.
        """
        self.start()
        self._wait_ready(cancelled)

    @property
    def pids(self) -> List[int]:
        """Process ids of the live workers (for tests and logs)."""
        return [w.process.pid for w in self._workers if w is not None and w.process.is_alive()]

    def _reap(self, w: _Worker) -> None:
        if w.process.is_alive():
            w.process.terminate()
            w.process.join(2.0)
        if w.process.is_alive():
            w.process.kill()
            w.process.join(2.0)
        w.conn.close()

    def _wait_ready(self, cancelled: Callable[[], bool]) -> None:
        deadline = time.monotonic() + self.start_timeout
        while True:
            pending = [w for w in self._workers if w is not None and not w.ready]
            if not pending:
                return
            if time.monotonic() > deadline:
                self.close()
                raise PoolError(f"{len(pending)} rollout worker(s) not ready after {self.start_timeout:.0f} s")
            if cancelled():
                return
            for ready in wait_connections([w.conn for w in pending] + [w.process.sentinel for w in pending],
                                          timeout=_POLL):
                w = next((w for w in pending if ready in (w.conn, w.process.sentinel)), None)
                if w is None or w.ready:
                    continue
                failure = self._start_failure(w)
                if failure:
                    self.close()
                    raise PoolError(failure)

    def _start_failure(self, w: _Worker) -> str:
        """Read the start-up message of ``w``: why it failed, or "" (ready, or no news yet)."""
        msg = self._recv(w)
        if msg == ():
            return ""
        if msg is None:
            w.process.join(2.0)
            return f"rollout worker {w.index} exited during start-up (exit code {w.process.exitcode})"
        if msg[0] == "failed":
            return msg[1]
        w.ready = True
        return ""

    @staticmethod
    def _recv(w: _Worker):
        """The next message of ``w``, or None when it died without sending one."""
        try:
            if w.conn.poll():
                return w.conn.recv()
        except (EOFError, OSError):
            return None
        if not w.process.is_alive():
            return None
        return ()  # woke up for nothing (sentinel raced the pipe); caller treats as "no news"

    # -- running

    def run(self, asset, candidates: Sequence, jobs: Sequence[EpisodeJob],
            dropped: Callable[[], Collection[str]] = frozenset,
            cancelled: Callable[[], bool] = lambda: False, partner=None) -> Iterator[EpisodeResult]:
        """Run ``jobs`` on the workers; yield one result per job, in completion order.

        Parameters
        ----------
        asset : aa_core.schema.Asset
        candidates : sequence of aa_core.schema.Candidate
            Ranked, best first; sent once per worker. Baseline jobs get none.
        jobs : sequence of EpisodeJob
        dropped : callable returning a collection of str
            Called at each dispatch (re-dispatches included); the candidate
            ids that episode must skip.
        cancelled : callable returning bool
            Polled between events; once true, nothing more is dispatched and
            the iterator ends without waiting for episodes in flight (their
            results are discarded when they arrive).
        partner : aa_core.schema.Asset, optional
            A pairwise skill's passive object, the frame of its candidates'
            poses; each runner gets it as ``run(..., partner=partner)``.

        Yields
        ------
        EpisodeResult
            Exactly one per job unless cancelled (or the pool was closed).
            A job whose worker died or hung is run again, up to
            ``max_attempts`` dispatches, before it is yielded as an error.

        Raises
        ------
        PoolError
            A worker could not start.
        """
        self.wait_ready(cancelled)
        self._run_key += 1
        key = self._run_key
        queue = deque((job, 1) for job in jobs)   # (job, attempt), re-dispatches go to the front
        owed = len(queue)
        while owed and not self._closed:
            if cancelled():
                return
            for w in [w for w in self._workers if w is not None]:
                if not queue or not w.ready or w.job is not None:
                    continue
                if not w.process.is_alive():  # died idle: the next run() replaces it
                    self._log.error("rollout worker %d exited between episodes (exit code %s)",
                                    w.index, w.process.exitcode)
                    self._reap(w)
                    self._workers[w.index] = None
                    continue
                job, attempt = queue.popleft()
                failure = self._dispatch(w, key, asset, candidates, job, attempt, dropped, partner)
                if failure:
                    lost = self._lose(w, key, job, attempt, failure, queue)
                    if lost is not None:
                        owed -= 1
                        yield lost
            live = [w for w in self._workers if w is not None]
            if not live:  # every worker is gone for good: say so for each episode left, never wait
                for job, attempt in queue:
                    owed -= 1
                    yield EpisodeResult(job, error="no rollout worker left (all died)", attempts=attempt)
                queue.clear()
                continue
            watched = [w for w in live if w.job is not None or not w.ready]
            try:
                ready = set(wait_connections([w.conn for w in watched] + [w.process.sentinel for w in watched],
                                             timeout=_POLL))
            except (OSError, ValueError):  # close() from another thread (node shutdown) closed the pipes
                if self._closed:
                    return
                raise
            for w in watched:
                woke = w.conn in ready or w.process.sentinel in ready
                if not w.ready:
                    self._check_start(w, woke)
                elif woke:
                    result = self._collect(w, key, queue)
                    if result is not None:
                        owed -= 1
                        yield result
                elif time.monotonic() - w.started > self.episode_timeout:
                    self._log.error("rollout worker %d: episode %s/%d ran over %.0f s; killing it",
                                    w.index, w.job.policy, w.job.episode, self.episode_timeout)
                    lost = self._lose(w, key, w.job, w.attempt,
                                      f"episode {w.job.episode} ({w.job.policy}) ran over "
                                      f"{self.episode_timeout:.0f} s; its worker was killed", queue)
                    if lost is not None:
                        owed -= 1
                        yield lost

    def _check_start(self, w: _Worker, woke: bool) -> None:
        """A replacement started during a run: take its ready message, or drop the slot if it failed.

        A slot whose replacement cannot start stays empty for the rest of the
        run (no respawn loop); the next :meth:`run` tries again.
        """
        failure = self._start_failure(w) if woke else ""
        if not failure and not w.ready and time.monotonic() - w.spawned > self.start_timeout:
            failure = f"rollout worker {w.index} not ready after {self.start_timeout:.0f} s"
        if failure:
            self._log.error("replacement %s", failure)
            self._reap(w)
            self._workers[w.index] = None

    def _dispatch(self, w: _Worker, key: int, asset, candidates, job: EpisodeJob, attempt: int,
                  dropped: Callable[[], Collection[str]], partner=None) -> str:
        """Send ``job`` to idle worker ``w``; an error message if the pipe is broken, else ""."""
        self._tickets += 1
        try:
            if w.key != key:
                w.conn.send(("setup", key, asset, list(candidates), partner))
                w.key = key
            w.conn.send(("episode", key, self._tickets, job, tuple(sorted(dropped()))))
        except (OSError, ValueError) as exc:
            self._log.error("rollout worker %d: cannot send episode %d: %s", w.index, job.episode, exc)
            return f"rollout worker {w.index} died before episode {job.episode} ({job.policy}) started"
        w.job, w.job_key, w.ticket, w.attempt, w.started = job, key, self._tickets, attempt, time.monotonic()
        return ""

    def _lose(self, w: _Worker, key: int, job: EpisodeJob, attempt: int, reason: str,
              queue: deque) -> Optional[EpisodeResult]:
        """Give up on worker ``w`` and the attempt it held: replace it, re-queue or fail the job.

        Returns the error result when the job is out of attempts, else None.
        A job of an earlier (cancelled) run is neither re-queued nor reported.
        """
        current = w.job_key == key or w.job is None  # None: lost while being dispatched in this run
        self._reap(w)
        w.job = w.job_key = None
        if self._closed:
            self._workers[w.index] = None
        else:
            self._spawn(w.index)  # bounded: every loss costs its job an attempt
        if not current:
            return None
        if attempt < self.max_attempts:
            self._log.warning("%s; running episode %d (%s) again (attempt %d of %d)",
                              reason, job.episode, job.policy, attempt + 1, self.max_attempts)
            queue.appendleft((job, attempt + 1))
            return None
        if self.max_attempts > 1:
            reason += f" (gave up after {attempt} attempts)"
        return EpisodeResult(job, error=reason, worker=w.index, attempts=attempt)

    def _collect(self, w: _Worker, key: int, queue: deque) -> Optional[EpisodeResult]:
        """The result that woke ``w`` up, if it answers a job of run ``key``; else None.

        A worker that died holding a job loses that attempt (see :meth:`_lose`).
        """
        msg = self._recv(w)
        if msg == ():
            return None
        if msg is None:
            w.process.join(2.0)  # its pipe can read EOF a moment before the exit status exists
            code = w.process.exitcode
            self._log.error("rollout worker %d died (exit code %s) during episode %s/%d",
                            w.index, code, w.job.policy, w.job.episode)
            return self._lose(w, key, w.job, w.attempt,
                              f"rollout worker {w.index} died (exit code {code}) during "
                              f"episode {w.job.episode} ({w.job.policy})", queue)
        _, _, ticket, done_job, rollout, error = msg
        job_key, attempt, expected = w.job_key, w.attempt, w.ticket
        w.job = w.job_key = None
        if ticket != expected or job_key != key:  # an answer to a dispatch nobody waits for any more
            return None
        return EpisodeResult(done_job, rollout=rollout, error=error, worker=w.index, attempts=attempt)
