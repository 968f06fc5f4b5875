"""Shards candidates over every validator found on the ROS graph.

Each worker gets one batch at a time; a batch whose worker vanishes from the
graph or times out goes back to the queue, so every candidate is validated
exactly once in the returned list.
"""
from __future__ import annotations

import collections
import time
from typing import Callable, Dict, List

from rclpy.node import Node

from aa_interfaces.srv import ValidateCandidates
from aa_ros import qos


class Cancelled(Exception):
    """The client cancelled the request."""


class PoolError(Exception):
    """No validator answered, or one refused the work."""


class ValidatorPool:
    def __init__(self, node: Node, callback_group, discovery_timeout: float, call_timeout: float):
        self._node = node
        self._group = callback_group
        self._clients: Dict[str, object] = {}
        self.discovery_timeout = discovery_timeout
        self.call_timeout = call_timeout

    def workers(self) -> List[str]:
        prefix, suffix = qos.VALIDATOR_PREFIX + "/", "/" + qos.VALIDATOR_SERVICE_SUFFIX
        return sorted(name for name, _ in self._node.get_service_names_and_types()
                      if name.startswith(prefix) and name.endswith(suffix))

    def _client(self, service: str):
        if service not in self._clients:
            self._clients[service] = self._node.create_client(
                ValidateCandidates, service, callback_group=self._group)
        return self._clients[service]

    def _drop(self, service: str) -> None:
        client = self._clients.pop(service, None)
        if client is not None:
            self._node.destroy_client(client)

    def validate(self, asset_msg, embodiment: str, candidates: list, batch: int,
                 progress: Callable[[int, int], None], cancelled: Callable[[], bool]) -> list:
        """Validate ``candidates`` (ActionCandidate messages); results keep the input order."""
        log = self._node.get_logger()
        queue = collections.deque(
            (i, candidates[i:i + batch]) for i in range(0, len(candidates), batch))
        done: Dict[int, list] = {}
        inflight: Dict[str, tuple] = {}
        waiting_since = time.monotonic()
        while queue or inflight:
            if cancelled():
                raise Cancelled()
            workers = self.workers()
            if not workers and not inflight:
                if time.monotonic() - waiting_since > self.discovery_timeout:
                    raise PoolError(f"no validator on the ROS graph after {self.discovery_timeout:.0f} s")
            else:
                waiting_since = time.monotonic()
            for w in workers:
                if w in inflight or not queue:
                    continue
                client = self._client(w)
                if not client.service_is_ready():
                    continue
                start, items = queue.popleft()
                req = ValidateCandidates.Request(asset=asset_msg, embodiment=embodiment,
                                                 candidates=items)
                inflight[w] = (start, items, client.call_async(req), time.monotonic())
            for w, (start, items, future, t0) in list(inflight.items()):
                if future.done():
                    del inflight[w]
                    result = future.result()
                    if result is None or not result.success:
                        raise PoolError(f"validator {w} refused the work: "
                                        f"{getattr(result, 'message', 'no answer')}")
                    if len(result.candidates) != len(items):
                        raise PoolError(f"validator {w} answered {len(result.candidates)} of {len(items)}")
                    done[start] = list(result.candidates)
                    progress(sum(len(v) for v in done.values()), len(candidates))
                elif w not in workers or time.monotonic() - t0 > self.call_timeout:
                    log.warning(f"validator {w} lost with {len(items)} candidates: re-dispatching")
                    del inflight[w]
                    self._drop(w)
                    queue.appendleft((start, items))
            time.sleep(0.005)
        return [c for start in sorted(done) for c in done[start]]
