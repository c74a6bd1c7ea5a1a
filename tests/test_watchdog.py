"""The rig's watchdog (trials/watchdog.py) and real-time helpers, without a port: the loop forked off,
the parent's motor-off on every way the child ends, interrupts forwarded."""

import os
import signal
import threading
import time

import pytest

from rest2rest.errors import Rest2restError
from rest2rest.trials import realtime, watchdog


def watched(target, **kw):
    calls = []

    def motor_off():
        calls.append(time.monotonic())
        return True

    ending = watchdog.run(target, motor_off, **kw)
    return ending, calls


def test_a_clean_child_reports_and_the_motor_goes_off_after_it():
    ending, calls = watched(lambda state: {"trials": 3})
    assert ending.clean and ending.message == {"ok": {"trials": 3}} and ending.how == "exited with code 0"
    assert len(calls) == 1 and ending.off and not ending.state["active"]


def test_an_error_of_the_loop_comes_back_in_one_line():
    def fails(state):
        raise Rest2restError("rig: trial 2 of 3 failed: e-stop; motor disabled")

    ending, calls = watched(fails)
    assert ending.message == {"error": "rig: trial 2 of 3 failed: e-stop; motor disabled"}
    assert ending.how == "exited with code 2" and len(calls) == 1


def test_a_killed_loop_leaves_its_state_and_the_motor_goes_off():
    def dies(state):
        state.begin(3, 2)
        state.tick(41)
        os.kill(os.getpid(), signal.SIGKILL)

    t0 = time.monotonic()
    ending, calls = watched(dies)
    assert ending.how == "killed by SIGKILL" and not ending.clean and ending.message is None
    assert ending.state == {"active": True, "trial": 3, "attempt": 2, "tick": 41}
    assert len(calls) == 1 and calls[0] - t0 < 5


def _interrupted(loop, **kw):
    """watched(loop) with the parent sent SIGTERM (raised as KeyboardInterrupt) after 0.5 s."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt

    saved = signal.signal(signal.SIGTERM, interrupt)
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGTERM))
    try:
        timer.start()
        return watched(loop, **kw)
    finally:
        timer.cancel()
        signal.signal(signal.SIGTERM, saved)


def test_an_interrupt_of_the_parent_turns_the_motor_off_at_once_and_stops_the_child():
    def sleeps(state):
        state.begin(0, 1)
        time.sleep(30)

    t0 = time.monotonic()
    ending, calls = _interrupted(sleeps)
    assert ending.message == {"error": "interrupted by the operator"} and ending.how == "exited with code 130"
    assert len(calls) == 2 and calls[0] - t0 < 5  # at the interrupt, and again once the child has ended


def test_a_child_that_ignores_the_interrupt_is_killed_after_the_grace():
    def stubborn(state):
        for sig in watchdog.INTERRUPTS:
            signal.signal(sig, signal.SIG_IGN)
        time.sleep(30)

    ending, calls = _interrupted(stubborn, grace=0.5)
    assert ending.how == "killed by SIGKILL" and len(calls) == 2


def test_the_child_takes_one_interrupt_only():
    def twice(state):
        try:
            time.sleep(30)
        except KeyboardInterrupt:
            os.kill(os.getpid(), signal.SIGINT)  # a second one while it shuts down: ignored
            time.sleep(0.1)
            return "shut down"
        return "not interrupted"

    timer = threading.Timer(0.5, lambda: os.kill(pid_of_child(), signal.SIGTERM))
    children = []

    def pid_of_child():
        return children[0]

    original_fork = os.fork

    def fork():
        pid = original_fork()
        if pid:
            children.append(pid)
        return pid

    os.fork = fork
    try:
        timer.start()
        ending, _ = watched(twice)
    finally:
        os.fork = original_fork
        timer.cancel()
    assert ending.message == {"ok": "shut down"}


def test_realtime_says_what_it_got():
    assert realtime.enter(0) == {"sched_fifo": False, "priority": None, "mlock": False,
                                 "detail": "not asked for (rt_priority 0)"}
    saved = realtime.save_scheduler()
    try:
        got = realtime.raise_priority(10)
        assert got == (os.sched_getscheduler(0) == os.SCHED_FIFO)
    finally:
        realtime.restore_scheduler(saved)
    assert realtime.save_scheduler() == saved


def _fifo_permitted() -> bool:
    saved = realtime.save_scheduler()
    try:
        return realtime.raise_priority(1)
    finally:
        realtime.restore_scheduler(saved)


@pytest.mark.skipif(not _fifo_permitted(), reason="SCHED_FIFO needs root or CAP_SYS_NICE")
def test_realtime_in_a_child_gets_sched_fifo_and_locked_memory():
    ending, _ = watched(lambda state: realtime.enter(50))
    got = ending.message["ok"]
    assert got["sched_fifo"] is True and got["priority"] == 50 and got["mlock"] is True
