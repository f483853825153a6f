"""Motors stopped on every exit path: the StopGuard alone, and a real host process interrupted."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from drivers.safety import StopGuard
from tests.support.driver_peers import PtyPeer


def test_guard_stops_then_chains_to_the_previous_handler():
    calls: list[str] = []
    previous = signal.signal(signal.SIGUSR1, lambda s, f: calls.append("previous"))
    try:
        guard = StopGuard(lambda: calls.append("stop"), signals=[signal.SIGUSR1])
        guard.install()
        os.kill(os.getpid(), signal.SIGUSR1)
        assert calls == ["stop", "previous"]
        guard.uninstall()
        os.kill(os.getpid(), signal.SIGUSR1)
        assert calls == ["stop", "previous", "previous"]  # our handler is gone
    finally:
        signal.signal(signal.SIGUSR1, previous)


def test_guard_leaves_an_ignored_signal_ignored():
    # a job started with nohup or in the background ignores SIGINT: stopping the motors on it
    # would not stick (the program drives on), so the guard leaves such a signal alone
    calls: list[str] = []
    previous = signal.signal(signal.SIGUSR2, signal.SIG_IGN)
    try:
        guard = StopGuard(lambda: calls.append("stop"), signals=[signal.SIGUSR2])
        guard.install()
        assert signal.getsignal(signal.SIGUSR2) == signal.SIG_IGN
        os.kill(os.getpid(), signal.SIGUSR2)
        assert calls == []
        guard.uninstall()
        assert signal.getsignal(signal.SIGUSR2) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGUSR2, previous)


def test_an_overridden_guard_goes_quiet_but_keeps_the_chain():
    calls: list[str] = []
    previous = signal.signal(signal.SIGUSR1, lambda s, f: calls.append("previous"))
    try:
        guard = StopGuard(lambda: calls.append("stop"), signals=[signal.SIGUSR1])
        guard.install()
        ours = signal.getsignal(signal.SIGUSR1)
        signal.signal(signal.SIGUSR1, lambda s, f: (calls.append("later"), ours(s, f)))
        guard.uninstall()
        os.kill(os.getpid(), signal.SIGUSR1)
        assert calls == ["later", "previous"]
    finally:
        signal.signal(signal.SIGUSR1, previous)


def test_a_failing_stop_does_not_swallow_the_signal():
    calls: list[str] = []
    previous = signal.signal(signal.SIGUSR1, lambda s, f: calls.append("previous"))

    def broken() -> None:
        raise OSError("port gone")

    try:
        guard = StopGuard(broken, signals=[signal.SIGUSR1])
        guard.install()
        os.kill(os.getpid(), signal.SIGUSR1)
        assert calls == ["previous"]
        guard.uninstall()
    finally:
        signal.signal(signal.SIGUSR1, previous)


def test_guard_off_the_main_thread_installs_only_the_exit_hook():
    import threading

    guard = StopGuard(lambda: None)
    before = signal.getsignal(signal.SIGINT)
    t = threading.Thread(target=guard.install)
    t.start()
    t.join()
    assert guard.active and guard.handled_signals == ()
    assert signal.getsignal(signal.SIGINT) == before
    guard.uninstall()


# --- a host process that is interrupted -------------------------------------------------------

CHILD = textwrap.dedent(
    """
    import sys
    from drivers.khepera import Khepera

    port, mode = sys.argv[1], sys.argv[2]
    k = Khepera(port, baudrate=115200, timeout_margin_s=0.1)
    if mode == "with":
        with k:
            k.set_speed(40, 40)
            print("driving", flush=True)
            while True:
                k.read_speed()
    k.connect()
    k.set_speed(40, 40)
    print("driving", flush=True)
    if mode == "exit":
        sys.exit(0)  # no close: the interpreter-exit hook must stop the motors
    if mode == "raise":
        raise RuntimeError("controller crashed")
    while True:
        k.read_proximity()
    """
)


def _run_child(peer: PtyPeer, mode: str, sig: signal.Signals | None) -> int:
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, peer.path, mode],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout.readline().strip() == "driving", child.stderr.read()
        if sig is not None:
            time.sleep(0.2)  # let it run a few commands
            child.send_signal(sig)
        code = child.wait(10)
    finally:
        child.kill()
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and peer.commands[-1:] != ["D,0,0"]:
        time.sleep(0.01)  # the peer thread may still be reading the last bytes
    return code


@pytest.mark.parametrize(
    ("mode", "sig", "expected_code"),
    [
        ("with", signal.SIGINT, -signal.SIGINT),  # KeyboardInterrupt, then death by SIGINT
        ("with", signal.SIGTERM, -signal.SIGTERM),  # default action, after the stop
        ("bare", signal.SIGINT, -signal.SIGINT),
        ("bare", signal.SIGTERM, -signal.SIGTERM),
        ("exit", None, 0),
        ("raise", None, 1),
    ],
)
def test_an_interrupted_host_leaves_the_motors_stopped(mode, sig, expected_code):
    with PtyPeer() as peer:
        code = _run_child(peer, mode, sig)
        assert code == expected_code
        assert "D,40,40" in peer.commands
        assert peer.commands[-1] == "D,0,0"
        assert peer.commands.index("D,40,40") < len(peer.commands) - 1
