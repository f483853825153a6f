"""The progress reporter: a live bar only on a terminal, plain countable lines elsewhere."""

from __future__ import annotations

import io
import os
import pty

import pytest

from khepera_hil.progress import Progress


class Terminal(io.StringIO):
    """A stream that says it is a terminal (what tqdm and Progress look at)."""

    def isatty(self) -> bool:
        return True


def test_off_a_terminal_it_writes_about_ten_plain_lines_and_no_carriage_return():
    out = io.StringIO()
    with Progress("training", total=1000, unit="step", stream=out) as bar:
        for done in range(1, 1001):
            bar.update(done)
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue() and "\x1b" not in out.getvalue()
    assert 10 <= len(lines) <= 11
    assert lines[0].startswith("training: 100/1000 step (10%)")
    assert lines[-1].startswith("training: 1000/1000 step (100%)")


def test_off_a_terminal_a_task_that_stops_early_ends_with_where_it_stopped():
    out = io.StringIO()
    bar = Progress("collected", total=50, stream=out)
    for done in range(1, 8):
        bar.update(done, status="discarded 2")
    bar.close()
    assert out.getvalue().splitlines()[-1].startswith("collected: 7/50 it (14%)")
    assert out.getvalue().splitlines()[-1].endswith(", discarded 2")


def test_on_a_terminal_it_redraws_one_line_in_place():
    out = Terminal()
    with Progress("training", total=200, unit="step", stream=out) as bar:
        assert bar.live
        for done in range(1, 201):
            bar.update(done)
        bar.note("halfway is long past")
    text = out.getvalue()
    assert "\r" in text and "200/200" in text
    assert "training: halfway is long past\n" in text


def test_on_a_real_pty_it_is_live(tmp_path):
    leader, follower = pty.openpty()
    try:
        with open(follower, "w", closefd=False) as stream:
            bar = Progress("goto", total=10, stream=stream)
            assert bar.live
            bar.update(5)
            bar.close()
        assert b"\r" in os.read(leader, 4096)
    finally:
        os.close(leader)
        os.close(follower)


def test_the_count_callback_takes_done_and_total():
    out = io.StringIO()
    bar = Progress("sweep", stream=out)
    for done in range(0, 21, 5):
        bar.callback(done, 20)
    bar.close()
    assert bar.total == 20
    assert out.getvalue().splitlines()[-1].startswith("sweep: 20/20 it (100%)")


def test_without_a_total_it_writes_by_time_and_at_the_end(monkeypatch):
    clock = iter(float(t) for t in range(0, 1000, 4))
    monkeypatch.setattr("khepera_hil.progress.time.monotonic", lambda: next(clock))
    out = io.StringIO()
    with Progress("follow-light", stream=out, interval_s=10.0) as bar:
        for _ in range(12):
            bar.advance()
    lines = out.getvalue().splitlines()
    assert [line.split(" ")[1] for line in lines][-1] == "12"
    assert 3 <= len(lines) <= 6


@pytest.mark.parametrize("stream", [io.StringIO(), Terminal()])
def test_notes_are_whole_lines(stream):
    Progress("experiment fig6", total=3, stream=stream).note("camera: 95% success")
    assert "experiment fig6: camera: 95% success\n" in stream.getvalue()
