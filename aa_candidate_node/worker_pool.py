"""Shards candidates over every worker of one kind (validators, optimizers) found on the ROS graph.

Each worker holds at most one batch at a time, across all requests the
coordinator is serving. A batch whose worker vanishes from the graph, or that
takes far longer than batches like it usually take, goes back to the queue;
when a late answer still arrives the first one wins. Every input candidate
therefore comes back exactly once, in input order.
"""
from __future__ import annotations

import collections
import math
import statistics
import threading
import time
from dataclasses import dataclass
from typing import Callable, Dict, List

from rclpy.node import Node

from aa_core.errors import AnnotateError

from aa_interfaces.srv import OptimizeCandidates, ValidateCandidates
from aa_ros import qos

# A batch is re-dispatched when it has run this many times longer than the
# median batch like it so far (and at least MIN_STRAGGLER_TIMEOUT seconds).
STRAGGLER_FACTOR = 5.0
MIN_STRAGGLER_TIMEOUT = 30.0
LIST_INTERVAL = 0.1        # s between looks at the ROS graph for workers
DURATIONS_KEPT = 200       # per (embodiment, cost class): recent batches are what is typical


class Cancelled(Exception):
    """The client cancelled the request."""


class PoolError(AnnotateError):
    """No worker answered, or one refused the work."""


@dataclass(frozen=True)
class Workers:
    """A kind of worker: each serves ``srv`` at ``<prefix>/<worker id>/<suffix>``.

    The request has ``asset``, ``embodiment``, ``candidates`` and ``partner`` (the passive
    object of a pairwise skill, empty otherwise); the response
    ``success``, ``message`` and ``candidates`` in request order. ``word``
    names a worker in messages.
    """
    srv: type
    prefix: str
    suffix: str
    word: str


VALIDATORS = Workers(ValidateCandidates, qos.VALIDATOR_PREFIX, qos.VALIDATOR_SERVICE_SUFFIX, "validator")
OPTIMIZERS = Workers(OptimizeCandidates, qos.OPTIMIZER_PREFIX, qos.OPTIMIZER_SERVICE_SUFFIX, "optimizer")


class WorkerPool:
    def __init__(self, node: Node, callback_group, kind: Workers, discovery_timeout: float,
                 call_timeout: float):
        self._node = node
        self._group = callback_group
        self.kind = kind
        self._clients: Dict[str, object] = {}
        self._claimed: set = set()
        self._lock = threading.Lock()
        # Seconds per candidate, apart per (embodiment, cost class): a dexterous hand takes hundreds
        # of times longer per candidate than a parallel jaw, and batch sizes differ by request.
        self._durations: Dict[tuple, collections.deque] = {}
        self.discovery_timeout = discovery_timeout
        self.call_timeout = call_timeout
        self.redispatched = 0
        self.served: collections.Counter = collections.Counter()   # worker -> candidates it answered first

    def workers(self) -> List[str]:
        # The graph lists resolved names: workers of this node's namespace only. It also lists a
        # name as long as any client of it is left, this pool's own included: a dead worker
        # would never leave it, so only names some server still serves count.
        prefix = self._node.resolve_service_name(self.kind.prefix) + "/"
        suffix = "/" + self.kind.suffix
        return sorted(name for name, _ in self._node.get_service_names_and_types()
                      if name.startswith(prefix) and name.endswith(suffix) and self._node.count_services(name))

    def _claim(self, workers: List[str]) -> List[str]:
        """Workers no request is using, now marked as used by the caller."""
        with self._lock:
            free = [w for w in workers if w not in self._claimed]
            self._claimed.update(free)
            return free

    def _release(self, worker: str) -> None:
        with self._lock:
            self._claimed.discard(worker)

    def _client(self, service: str):
        with self._lock:
            if service not in self._clients:
                self._clients[service] = self._node.create_client(
                    self.kind.srv, service, callback_group=self._group)
            return self._clients[service]

    def _record(self, like: tuple, seconds: float, n: int) -> None:
        with self._lock:
            self._durations.setdefault(like, collections.deque(maxlen=DURATIONS_KEPT)).append(seconds / n)

    def _straggler_timeout(self, like: tuple, n: int) -> float:
        """s a batch of ``n`` candidates may run before it is sent to another worker as well."""
        with self._lock:
            seen = self._durations.get(like)
            per_candidate = statistics.median(seen) if seen else None
        if per_candidate is None:
            return self.call_timeout
        return min(self.call_timeout, max(MIN_STRAGGLER_TIMEOUT, STRAGGLER_FACTOR * per_candidate * n))

    def run(self, asset_msg, embodiment: str, candidates: list, batch: int,
            progress: Callable[[int, int], None], cancelled: Callable[[], bool],
            cost_class: str = "", partner_msg=None) -> list:
        """The workers' answers for ``candidates`` (ActionCandidate messages), in input order.

        Batches of one ``cost_class`` (the skill) and embodiment are judged stragglers
        against each other only. ``partner_msg`` (an Asset message) goes with every batch of a
        pairwise skill; None leaves the request's ``partner`` empty.
        """
        log = self._node.get_logger()
        word = self.kind.word
        like = (embodiment, cost_class)
        pending = collections.deque(range(0, len(candidates), batch))
        n_batches = len(pending)
        done: Dict[int, list] = {}
        inflight: Dict[str, tuple] = {}          # worker -> (batch start, future, t0)
        orphans: List[tuple] = []                # (worker, batch start, future) of abandoned calls
        waiting_since = time.monotonic()
        listed_at, workers = -math.inf, []
        try:
            while len(done) < n_batches:
                if cancelled():
                    raise Cancelled()
                # listing the graph costs more than the loop polls: a worker's arrival or exit
                # can wait a tenth of a second (its DDS lease is 3 s anyway)
                if time.monotonic() - listed_at > LIST_INTERVAL:
                    workers, listed_at = self.workers(), time.monotonic()
                if not workers and not inflight:
                    if time.monotonic() - waiting_since > self.discovery_timeout:
                        raise PoolError(
                            f"no {word} on the ROS graph after {self.discovery_timeout:.0f} s: start "
                            f"some (aa up --{word}s N, or the launch file's {word}s:=N)")
                else:
                    waiting_since = time.monotonic()
                if pending:
                    for w in self._claim(workers):
                        client = self._client(w)
                        if not pending or not client.service_is_ready():
                            self._release(w)
                            continue
                        start = pending.popleft()
                        req = self.kind.srv.Request(asset=asset_msg, embodiment=embodiment,
                                                    candidates=candidates[start:start + batch])
                        if partner_msg is not None:
                            req.partner = partner_msg
                        inflight[w] = (start, client.call_async(req), time.monotonic())
                for w, (start, future, t0) in list(inflight.items()):
                    n = len(candidates[start:start + batch])
                    timeout = self._straggler_timeout(like, n)
                    if future.done():
                        del inflight[w]
                        self._release(w)
                        self._record(like, time.monotonic() - t0, n)
                        self._accept(w, start, future.result(), candidates, batch, done, progress)
                    elif w not in workers or time.monotonic() - t0 > timeout:
                        gone = "left the ROS graph" if w not in workers else f"exceeded {timeout:.0f} s"
                        log.warning(f"{word} {w} {gone} holding candidates {start}.."
                                    f"{start + n - 1}: re-dispatching")
                        del inflight[w]
                        if w in workers:
                            # Still alive but slow: it stays claimed until it answers,
                            # and its late answer still counts if it comes first.
                            orphans.append((w, start, future))
                        else:
                            self._release(w)
                        self.redispatched += 1
                        if start not in done and start not in pending:
                            pending.appendleft(start)
                for item in list(orphans):
                    w, start, future = item
                    if future.done():
                        orphans.remove(item)
                        self._release(w)
                        self._accept(w, start, future.result(), candidates, batch, done, progress)
                        if start in pending:
                            pending.remove(start)
                    elif w not in workers:
                        # its batch is queued again already; a worker restarted under the same
                        # name must not stay claimed by a call that will never answer
                        orphans.remove(item)
                        self._release(w)
                time.sleep(0.005)
        finally:
            for w in list(inflight) + [o[0] for o in orphans]:
                self._release(w)
        return [c for start in sorted(done) for c in done[start]]

    def _accept(self, worker, start, result, candidates, batch, done, progress) -> None:
        """First answer for a batch wins; later ones are ignored."""
        if start in done:
            return
        items = candidates[start:start + batch]
        word = self.kind.word
        if result is None or not result.success:
            raise PoolError(f"{word} {worker} refused the work: "
                            f"{getattr(result, 'message', 'no answer')}")
        if len(result.candidates) != len(items):
            raise PoolError(f"{word} {worker} answered {len(result.candidates)} of {len(items)}")
        done[start] = list(result.candidates)
        with self._lock:
            self.served[worker] += len(items)
        progress(sum(len(v) for v in done.values()), len(candidates))
