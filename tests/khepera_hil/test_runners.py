"""The scheduling loop: jobs, their follow-ups made from results, and trial progress."""

from concurrent.futures import ThreadPoolExecutor

import pytest

from khepera_hil.runners import Job, run_jobs


def square(x: int) -> int:
    return x * x


def fail(_x: int) -> int:
    raise RuntimeError("trial 3 broke")


def test_follow_ups_run_on_their_parent_result_and_progress_counts_trials():
    seen: list[tuple[int, int]] = []

    def then(parent: int) -> list[Job]:
        return [Job(("child", parent, k), square, (parent + k,), trials=5) for k in range(2)]

    jobs = [Job(("parent", p), square, (p,), then=then) for p in (1, 2)]
    with ThreadPoolExecutor(2) as pool:
        out = run_jobs(pool, jobs, 20, lambda done, total: seen.append((done, total)))
    assert out[("parent", 2)] == 4
    assert out[("child", 4, 1)] == 25 and out[("child", 1, 0)] == 1
    assert len(out) == 6
    assert seen[0] == (0, 20) and seen[-1] == (20, 20)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


def test_a_failing_job_raises_its_own_error():
    with ThreadPoolExecutor(1) as pool, pytest.raises(RuntimeError, match="trial 3 broke"):
        run_jobs(pool, [Job("a", square, (1,)), Job("b", fail, (3,))], 0)


def test_a_free_slot_takes_the_waiting_job_of_highest_priority_follow_ups_included():
    ran: list[str] = []

    def note(name: str) -> str:
        ran.append(name)
        return name

    def then(_parent: str) -> list[Job]:
        return [Job("long", note, ("long",), priority=5.0), Job("tiny", note, ("tiny",))]

    jobs = [
        Job("short", note, ("short",), priority=1.0),
        Job("gate", note, ("gate",), then=then, priority=10.0),
        Job("medium", note, ("medium",), priority=3.0),
    ]
    with ThreadPoolExecutor(1) as pool:
        out = run_jobs(pool, jobs, 0, slots=1)
    assert ran == ["gate", "long", "medium", "short", "tiny"]
    assert set(out) == {"gate", "long", "medium", "short", "tiny"}


def test_no_job_starts_after_one_failed():
    ran: list[int] = []

    def note(x: int) -> int:
        ran.append(x)
        return x

    jobs = [Job("bad", fail, (0,), priority=2.0), Job("next", note, (1,), priority=1.0)]
    with ThreadPoolExecutor(1) as pool, pytest.raises(RuntimeError, match="trial 3 broke"):
        run_jobs(pool, jobs, 0, slots=1)
    assert ran == []
