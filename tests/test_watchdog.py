"""The rig's watchdog (trials/watchdog.py) and real-time helpers, without a port: the loop forked off,
the parent's motor-off on every way the child ends, interrupts forwarded."""

import os
import signal
import threading
import time
from contextlib import contextmanager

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


@contextmanager
def _when_ready(action):
    """ready(): for the loop to call in the child once it is where the test wants it; then action()
    runs in this process, however long the fork took on a busy machine (no fixed delay)."""
    r, w = os.pipe()

    def wait():
        if os.read(r, 1):  # b"" once the test is over without the loop ever being ready
            action()

    thread = threading.Thread(target=wait, daemon=True)
    thread.start()
    try:
        yield lambda: os.write(w, b"r")
    finally:
        os.close(w)
        thread.join(5)
        os.close(r)


def _interrupted(loop, **kw):
    """watched(loop) with the parent sent SIGTERM (raised as KeyboardInterrupt) once the loop,
    loop(state, ready), has called ready()."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt

    saved = signal.signal(signal.SIGTERM, interrupt)
    try:
        with _when_ready(lambda: os.kill(os.getpid(), signal.SIGTERM)) as ready:
            return watched(lambda state: loop(state, ready), **kw)
    finally:
        signal.signal(signal.SIGTERM, saved)


def test_an_interrupt_of_the_parent_turns_the_motor_off_at_once_and_stops_the_child():
    def sleeps(state, ready):
        state.begin(0, 1)
        ready()
        time.sleep(30)

    t0 = time.monotonic()
    ending, calls = _interrupted(sleeps)
    assert ending.message == {"error": "interrupted by the operator"} and ending.how == "exited with code 130"
    assert len(calls) == 2 and calls[0] - t0 < 30  # at the interrupt, before the loop's sleep is over; again once it ended


def test_a_child_that_ignores_the_interrupt_is_killed_after_the_grace():
    def stubborn(state, ready):
        for sig in watchdog.INTERRUPTS:
            signal.signal(sig, signal.SIG_IGN)
        ready()
        time.sleep(30)

    ending, calls = _interrupted(stubborn, grace=0.5)
    assert ending.how == "killed by SIGKILL" and len(calls) == 2


def test_the_child_takes_one_interrupt_only():
    children = []

    def twice(state):
        try:
            ready()  # inside the try: the interrupt may come at once
            time.sleep(30)
        except KeyboardInterrupt:
            os.kill(os.getpid(), signal.SIGINT)  # a second one while it shuts down: ignored
            time.sleep(0.1)
            return "shut down"
        return "not interrupted"

    original_fork = os.fork

    def fork():
        pid = original_fork()
        if pid:
            children.append(pid)
        return pid

    os.fork = fork
    try:
        with _when_ready(lambda: os.kill(children[0], signal.SIGTERM)) as ready:
            ending, _ = watched(twice)
    finally:
        os.fork = original_fork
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
