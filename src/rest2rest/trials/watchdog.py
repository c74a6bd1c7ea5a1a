"""The watchdog: the real-time trial loop runs in a child process; its parent turns the motor off
when the child dies, and the child does so itself when the parent dies.

A SIGKILL (or an out-of-memory kill) of the loop gives it no chance to disable the drive, which then
keeps its last current limit.  So `run` forks the loop off the process that opened the port: the
parent keeps its own handle on the same open port (the file descriptor is shared, so this works for
a device, a pty and a socket:// link alike), blocks in waitpid, and the moment the child ends, for
any reason, sends the zero-current limit and DI (motor_off) before anything else.  If the parent
dies instead, the kernel sends the child PDEATHSIG (prctl PR_SET_PDEATHSIG): its handler raises
WatcherGone, an interrupt, and the loop turns the motor off and journals the attempt as on Ctrl-C.

The two processes share a small LoopState in anonymous shared memory: whether a trial (or a homing
move) is under way, which trial and attempt, and the last tick streamed, so that the parent can
journal the attempt the dead child could not.  Interrupts of the parent (Ctrl-C, SIGTERM, SIGHUP)
turn the motor off at once, are forwarded to the child as SIGTERM, and the child is given GRACE s to
journal and exit before it is killed.  The child takes one interrupt only: after the first, further
ones are ignored, so that a second Ctrl-C (or the forwarded SIGTERM after a terminal's SIGINT)
cannot cut its journalling short.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import json
import mmap
import os
import signal
import struct
import sys
import traceback
from dataclasses import dataclass

from ..errors import Rest2restError

PDEATHSIG = signal.SIGUSR1  # what the kernel sends the loop when the watchdog parent dies
PR_SET_PDEATHSIG = 1
INTERRUPTS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
GRACE = 5.0  # s: how long an interrupted child may take to disable, journal and exit before SIGKILL
_FORMAT = "<iiiq"  # active, trial, attempt, tick


class Interrupted(KeyboardInterrupt):
    """An interrupt of the loop, with the reason a failed attempt records."""

    reason = "interrupted by the operator"


class WatcherGone(Interrupted):
    reason = "the watchdog (parent) process died"


class LoopState:
    """What the loop is doing, in memory shared by the two processes (written by the child)."""

    def __init__(self) -> None:
        self._mem = mmap.mmap(-1, struct.calcsize(_FORMAT))  # anonymous and MAP_SHARED: survives the fork
        self.end()

    def begin(self, trial: int, attempt: int) -> None:
        struct.pack_into(_FORMAT, self._mem, 0, 1, trial, attempt, -1)

    def tick(self, j: int) -> None:
        struct.pack_into("<q", self._mem, 12, j)

    def end(self) -> None:
        struct.pack_into(_FORMAT, self._mem, 0, 0, -1, 0, -1)

    def read(self) -> dict:
        active, trial, attempt, tick = struct.unpack_from(_FORMAT, self._mem, 0)
        return {"active": bool(active), "trial": trial, "attempt": attempt, "tick": None if tick < 0 else tick}


@dataclass(frozen=True)
class Ending:
    """How the child ended: `how` in words, `clean` (exit 0), its message (None if it died before
    sending one: {"ok": ...} or {"error": text}), the LoopState as it was, and `off`: whether the
    parent's motor_off went out."""

    how: str
    clean: bool
    message: dict | None
    state: dict
    off: bool


def _describe(status: int) -> tuple[str, bool]:
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        try:
            name = signal.Signals(sig).name
        except ValueError:
            name = f"signal {sig}"
        return f"killed by {name}", False
    code = os.waitstatus_to_exitcode(status)
    return f"exited with code {code}", code == 0


def _set_pdeathsig(sig: int) -> bool:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _once(exc: type[Interrupted]):
    """A handler raising exc, after which every interrupt is ignored (the child ends after one)."""
    def handler(signum, frame):
        for sig in (*INTERRUPTS, PDEATHSIG):
            signal.signal(sig, signal.SIG_IGN)
        raise exc()
    return handler


def _child(target, state: LoopState, write_fd: int, parent: int) -> None:
    """The forked child: run target(state) and report; never returns."""
    code, message = 70, {"error": "the trial loop failed"}
    try:
        signal.signal(signal.SIGPIPE, signal.SIG_IGN)  # a dead parent's pipe: an error, not a silent death
        signal.signal(PDEATHSIG, _once(WatcherGone))
        for sig in INTERRUPTS:
            signal.signal(sig, _once(Interrupted))
        signal.pthread_sigmask(signal.SIG_UNBLOCK, (*INTERRUPTS, PDEATHSIG))
        if not _set_pdeathsig(PDEATHSIG):
            print("rig: PR_SET_PDEATHSIG not available: the loop will not notice its watchdog's death",
                  file=sys.stderr, flush=True)
        if os.getppid() != parent:  # the parent died before prctl took effect
            raise WatcherGone()
        message, code = {"ok": target(state)}, 0
    except Rest2restError as exc:
        message, code = {"error": str(exc)}, 2
    except KeyboardInterrupt as exc:
        message, code = {"error": getattr(exc, "reason", "interrupted by the operator")}, 130
    except BaseException as exc:  # a bug: its traceback on stderr, the parent reports it in one line
        traceback.print_exc()
        message = {"error": f"the trial loop failed: {type(exc).__name__}: {exc}"}
    finally:
        try:
            os.write(write_fd, json.dumps(message).encode())
        except OSError:
            pass
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)


def run(target, motor_off, grace: float = GRACE) -> Ending:
    """Run target(state: LoopState) -> JSON-able in a forked child and wait for it; motor_off() (-> bool,
    whether it went out) runs as soon as the child has ended, whatever the reason, and at once on an
    interrupt of this process (which is forwarded to the child)."""
    for stream in (sys.stdout, sys.stderr):  # or the child would write the parent's buffered output again
        stream.flush()
    state = LoopState()
    read_fd, write_fd = os.pipe()
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:
        os.close(read_fd)
        _child(target, state, write_fd, parent)
    os.close(write_fd)
    saved = {sig: signal.getsignal(sig) for sig in INTERRUPTS}
    try:
        try:
            _, status = os.waitpid(pid, 0)
        except KeyboardInterrupt:
            for sig in INTERRUPTS:  # one interrupt is enough: stop the child, then wait for it
                signal.signal(sig, signal.SIG_IGN)
            motor_off()
            try:
                os.kill(pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            status = _wait(pid, grace)
        off = bool(motor_off())
        how, clean = _describe(status)
        chunks = []
        while chunk := os.read(read_fd, 1 << 16):
            chunks.append(chunk)
    finally:
        os.close(read_fd)
        for sig, handler in saved.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
    try:
        message = json.loads(b"".join(chunks)) if chunks else None
    except ValueError:
        message = None
    return Ending(how=how, clean=clean, message=message, state=state.read(), off=off)


def _wait(pid: int, grace: float) -> int:
    """The child's wait status, killing it if it has not ended within `grace` s."""
    import time

    end = time.monotonic() + grace
    while time.monotonic() < end:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return status
        time.sleep(0.005)
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    return os.waitpid(pid, 0)[1]
