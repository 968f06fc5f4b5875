"""Lock-step stepping of several independent simulations in one PyBullet world.

A *job* is a generator that sets up its own controls for the next physics step
(motor targets, constraint targets, external forces), then yields the
:class:`StepSettings` that step needs, and finally returns its result.
:func:`run_lockstep` calls ``stepSimulation`` once per round for every job
still running, so one step advances all of them. Step settings are the
world-global part of a step (gravity, solver iterations); jobs that share a
world must ask for the same settings at the same step, which protocols with a
fixed phase schedule do when they start together.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Generator, List, Optional, Sequence, Tuple

import pybullet as p

from .errors import SimulationError


@dataclass(frozen=True)
class StepSettings:
    """World-global settings of one physics step.

    Attributes
    ----------
    gravity : tuple
        (3,) m/s^2.
    non_contact_iterations : int
        PyBullet ``numNonContactInnerIterations``: passes over the joint
        motors, limits and user constraints per solver iteration (PyBullet's
        default is 1).
    """

    gravity: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    non_contact_iterations: int = 1


Job = Generator[StepSettings, None, Any]


class WorldSettings:
    """The :class:`StepSettings` last sent to one physics client, so unchanged values are not re-sent.

    Parameters
    ----------
    cid : int
        PyBullet physics client id.
    """

    def __init__(self, cid: int):
        self.cid = cid
        self.value = StepSettings()

    def apply(self, settings: StepSettings, force: bool = False) -> None:
        """Give the world ``settings``; ``force`` re-sends values equal to the last ones."""
        if settings is self.value and not force:  # the usual case, once per step
            return
        if force or settings.gravity != self.value.gravity:
            p.setGravity(*settings.gravity, physicsClientId=self.cid)
        if force or settings.non_contact_iterations != self.value.non_contact_iterations:
            p.setPhysicsEngineParameter(numNonContactInnerIterations=int(settings.non_contact_iterations),
                                        physicsClientId=self.cid)
        self.value = settings


def run_lockstep(world: WorldSettings, jobs: Sequence[Job],
                 on_done: Optional[Callable[[int], None]] = None) -> Tuple[List[Any], int]:
    """Advance ``jobs`` together, one ``stepSimulation`` per round, until all have returned.

    Parameters
    ----------
    world : WorldSettings
        The world the jobs live in (its client is the one stepped).
    jobs : sequence of generator
        ``n`` jobs; each yields a :class:`StepSettings` before every step it
        needs and returns its result.
    on_done : callable, optional
        Called with a job's index as soon as it has returned (before the next
        step), e.g. to move its bodies out of the way of the others.

    Returns
    -------
    results : list
        ``n`` return values, in job order.
    rounds : int
        ``stepSimulation`` calls made.

    Raises
    ------
    SimulationError
        Two running jobs asked for different settings at the same step, which
        no single world can give them.
    """
    results: List[Any] = [None] * len(jobs)
    pending = {}
    for i, job in enumerate(jobs):
        try:
            pending[i] = next(job)
        except StopIteration as stop:
            results[i] = stop.value
            if on_done is not None:
                on_done(i)
    rounds = 0
    while pending:
        wanted = iter(pending.values())
        settings = next(wanted)
        for other in wanted:
            if other is not settings and other != settings:
                raise SimulationError(f"lock-step jobs disagree on the world settings: {settings} vs {other}")
        world.apply(settings)
        p.stepSimulation(physicsClientId=world.cid)
        rounds += 1
        for i in list(pending):
            try:
                pending[i] = jobs[i].send(None)
            except StopIteration as stop:
                results[i] = stop.value
                del pending[i]
                if on_done is not None:
                    on_done(i)
    return results, rounds
