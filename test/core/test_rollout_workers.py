"""The rollout worker pool's plumbing, with fake episode runners (test/rollout_fakes.py).

Real processes of the spawn context; what is faked is only the episode itself,
so dispatch, death, timeouts, cancel and shutdown are the pool's own.
"""
import os
import time

import pytest

import rollout_fakes as fakes
from aa_core.schema import Candidate
from aa_rollout_node.workers import EpisodeJob, PoolError, RolloutPool, episode_jobs

FAKE = "rollout_fakes:FakeRunner"


@pytest.fixture
def candidates():
    return [Candidate(candidate_id=f"c{i}", skill="grasp", object_id="mug", anchor_id="a/part/handle",
                      affordance="grasp-for-use") for i in range(4)]


def _pool(workers=2, **kw):
    return RolloutPool("franka_panda", "grasp", fakes_config(), workers, runner=kw.pop("runner", FAKE),
                       start_timeout=120, **kw)


def fakes_config():
    from aa_core.embodiment import CONFIG_DIR

    return CONFIG_DIR


def _alive(pid) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie still answers kill 0; it is gone for our purposes
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split(")")[-1].split()[0] != "Z"


def test_episode_jobs_share_seeds_across_policies():
    bank, base = episode_jobs("bank", 3, 10), episode_jobs("baseline", 3, 10)
    assert [j.seed for j in bank] == [j.seed for j in base] == [10, 11, 12]
    assert [j.episode for j in bank] == [0, 1, 2] and {j.policy for j in base} == {"baseline"}
    with pytest.raises(ValueError, match="unknown policy"):
        episode_jobs("random", 1, 0)


def test_every_job_comes_back_once_and_dispatch_uses_the_current_dropped_set(mug, candidates):
    dropped = set()
    with _pool() as pool:
        results = []
        for r in pool.run(mug, candidates, episode_jobs("bank", 6, 100), dropped=lambda: frozenset(dropped)):
            results.append(r)
            dropped.add("c0")  # what a DropTracker does after a failed episode
        pids = pool.pids
    assert sorted(r.job.episode for r in results) == list(range(6))
    assert all(r.ok and not r.error for r in results)
    assert {r.rollout.seed for r in results} == set(range(100, 106))
    assert len({r.rollout.physics_steps for r in results}) == 2  # the fake reports its pid: both worked
    # one episode in flight per worker: only the first two were sent before any result came back
    sent_empty = [r for r in results if r.rollout.message == ""]
    assert len(sent_empty) == 2, [r.rollout.message for r in results]
    assert all("c0" not in {a.candidate_id for a in r.rollout.attempt_log} for r in results
               if r.rollout.message == "c0")
    time.sleep(0.5)
    assert not any(_alive(p) for p in pids), "close() left worker processes behind"


def test_baseline_jobs_get_the_bank_too_and_the_runner_decides_what_its_baseline_uses(mug, candidates):
    with _pool(workers=1) as pool:
        base, bank = list(pool.run(mug, candidates, [EpisodeJob("baseline", 0, 0), EpisodeJob("bank", 0, 0)]))
    assert base.ok and base.rollout.policy == "baseline"
    assert dict(base.rollout.randomization)["candidates_given"] == len(candidates)
    assert dict(bank.rollout.randomization)["candidates_given"] == len(candidates)


@pytest.fixture
def markers(tmp_path, monkeypatch):
    """A fresh marker folder for the fake's fail-once seeds; spawned workers inherit the variable."""
    monkeypatch.setenv(fakes.MARKERS, str(tmp_path))
    return tmp_path


def test_a_worker_dying_once_is_replaced_and_its_episode_run_again(mug, candidates, markers):
    jobs = [EpisodeJob("bank", k, 200 + k) for k in range(4)]
    jobs[1] = EpisodeJob("bank", 1, 200 + fakes.DIE_ONCE)
    # one worker: the re-run can only happen on the replacement started mid-run
    with _pool(workers=1) as pool:
        results = list(pool.run(mug, candidates, jobs))
        assert len(pool.pids) == 1
    assert [r.job.episode for r in sorted(results, key=lambda r: r.job.episode)] == [0, 1, 2, 3]
    assert all(r.ok and not r.error for r in results), [r.error for r in results]
    by_episode = {r.job.episode: r for r in results}
    assert [by_episode[k].attempts for k in range(4)] == [1, 2, 1, 1]
    assert by_episode[1].rollout.seed == 200 + fakes.DIE_ONCE
    first, rerun = by_episode[0].rollout.physics_steps, by_episode[1].rollout.physics_steps
    assert first != rerun and not _alive(first), "the re-run did not go to a fresh process"


def test_a_worker_dying_every_time_fails_its_episode_after_the_retries(mug, candidates):
    jobs = [EpisodeJob("bank", k, 200 + k) for k in range(5)]
    jobs[1] = EpisodeJob("bank", 1, 200 + fakes.DIE)
    with _pool() as pool:
        t0 = time.monotonic()
        results = list(pool.run(mug, candidates, jobs))
        assert time.monotonic() - t0 < 60
        assert sorted(r.job.episode for r in results) == list(range(5))
        (dead,) = [r for r in results if not r.ok]
        assert dead.job.episode == 1 and dead.attempts == 2
        assert "died (exit code 3) during episode 1 (bank) (gave up after 2 attempts)" in dead.error
        assert all(r.attempts == 1 for r in results if r.ok)
        # both dead workers were replaced during the run
        assert len(pool.pids) == 2
        again = list(pool.run(mug, candidates, episode_jobs("bank", 2, 300)))
        assert all(r.ok for r in again) and len(pool.pids) == 2


def test_one_attempt_means_the_first_loss_is_the_error(mug, candidates, markers):
    jobs = [EpisodeJob("bank", 0, 500 + fakes.DIE_ONCE), EpisodeJob("bank", 1, 501)]
    with _pool(workers=1, max_attempts=1) as pool:
        results = {r.job.episode: r for r in pool.run(mug, candidates, jobs)}
    assert sorted(results) == [0, 1]
    assert results[0].error == "rollout worker 0 died (exit code 3) during episode 0 (bank)"
    assert results[0].attempts == 1 and results[1].ok
    with pytest.raises(PoolError, match="attempts must be >= 1, got 0"):
        _pool(max_attempts=0)


def test_hanging_episodes_are_run_again_and_runner_errors_are_not(mug, candidates, markers):
    jobs = [EpisodeJob("bank", 0, 400 + fakes.HANG_ONCE), EpisodeJob("bank", 1, 401),
            EpisodeJob("bank", 2, 400 + fakes.RAISE), EpisodeJob("bank", 3, 402),
            EpisodeJob("bank", 4, 400 + fakes.HANG)]
    with _pool(episode_timeout=2.0) as pool:
        t0 = time.monotonic()
        results = list(pool.run(mug, candidates, jobs))
        assert time.monotonic() - t0 < 30
    by_episode = {r.job.episode: r for r in results}
    assert sorted(r.job.episode for r in results) == [0, 1, 2, 3, 4]
    assert by_episode[0].ok and by_episode[0].attempts == 2
    assert "ran over 2 s; its worker was killed (gave up after 2 attempts)" in by_episode[4].error
    assert by_episode[4].rollout is None and by_episode[4].attempts == 2
    # a runner's own error is the episode's result: deterministic in its seed, not re-run
    assert by_episode[2].error == "fake scene 415 could not be built" and by_episode[2].attempts == 1
    assert by_episode[1].ok and by_episode[3].ok


def test_cancel_returns_at_once_and_late_results_do_not_leak_into_the_next_run(mug, candidates):
    jobs = [EpisodeJob("bank", 0, 0), EpisodeJob("bank", 1, fakes.SLOW)] + episode_jobs("bank", 20, 2)[2:]
    with _pool() as pool:
        pool.wait_ready()
        cancel = {"now": False}
        got = []
        t0 = time.monotonic()
        for r in pool.run(mug, candidates, jobs, cancelled=lambda: cancel["now"]):
            got.append(r)
            cancel["now"] = True
        # nothing is dispatched after the cancel and the slow episode is not waited for
        assert time.monotonic() - t0 < 1.5
        assert [r.job.episode for r in got] == [0]
        # the slow episode of the cancelled run comes back during the next run and is discarded
        nxt = list(pool.run(mug, candidates, episode_jobs("baseline", 3, 50)))
    assert sorted(r.job.episode for r in nxt) == [0, 1, 2]
    assert all(r.job.policy == "baseline" and r.rollout.policy == "baseline" for r in nxt)


def test_a_runner_that_cannot_start_fails_the_pool_with_its_message(mug, candidates):
    pool = _pool(runner="rollout_fakes:BrokenRunner")
    with pytest.raises(PoolError, match="could not start: SimulationError: fake: no PyBullet for you"):
        list(pool.run(mug, candidates, episode_jobs("bank", 1, 0)))
    assert pool.closed and pool.pids == []
    missing = _pool(runner="no_such_module_for_rollouts:Runner")
    with pytest.raises(PoolError, match="no_such_module_for_rollouts"):
        missing.wait_ready()
