"""Real-time scheduling of the trial loop: SCHED_FIFO and locked memory, where the process may.

On a stock kernel under load a 5 ms loop's ticks go late by milliseconds; under SCHED_FIFO (root, or
CAP_SYS_NICE) with its memory locked (mlockall; root, CAP_IPC_LOCK or a large RLIMIT_MEMLOCK) they
do not (reports/benchmarks/rig.md measures both).  enter() tries both and says what it got; nothing
here fails a batch: a process without the rights runs as before, and the batch metadata says so.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import platform

MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4  # <sys/mman.h> on x86 and ARM Linux (ONFAULT: Linux >= 4.4)


def _libc():
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


def enter(priority: int) -> dict:
    """Put the calling thread under SCHED_FIFO at `priority` (0: do not) and lock the process's
    memory; returns {"sched_fifo": bool, "priority": int | None, "mlock": bool, "detail": str}.
    Also freezes the objects allocated so far out of the garbage collector's way (gc.freeze)."""
    out = {"sched_fifo": False, "priority": None, "mlock": False, "detail": ""}
    if priority <= 0:
        out["detail"] = "not asked for (rt_priority 0)"
        return out
    notes = []
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        out.update(sched_fifo=True, priority=priority)
    except (OSError, AttributeError) as exc:  # PermissionError without root or CAP_SYS_NICE
        notes.append(f"SCHED_FIFO not permitted ({exc})")
    if platform.system() == "Linux" and platform.machine().startswith(("x86", "i686", "aarch64", "arm", "AMD64")):
        # ONFAULT: lock the pages as they are touched, not all at once.  A forked loop shares its
        # parent's pages copy-on-write; locking them all up front would copy every one of them (and
        # make the loop's death, which the watchdog waits for, slow to tear down).
        libc = _libc()
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) == 0 or libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            out["mlock"] = True
        else:
            notes.append(f"mlockall failed ({os.strerror(ctypes.get_errno())})")
    else:
        notes.append(f"mlockall not tried on {platform.system()} {platform.machine()}")
    gc.collect()
    gc.freeze()
    out["detail"] = "; ".join(notes)
    return out


def save_scheduler() -> tuple[int, int]:
    """The calling thread's scheduling policy and priority, for restore_scheduler."""
    return os.sched_getscheduler(0), os.sched_getparam(0).sched_priority


def restore_scheduler(saved: tuple[int, int]) -> None:
    policy, priority = saved
    try:
        os.sched_setscheduler(0, policy, os.sched_param(priority))
    except OSError:
        pass


def raise_priority(priority: int) -> bool:
    """SCHED_FIFO for the calling thread, no memory locking (the watchdog parent); False if not permitted."""
    if priority <= 0:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return True
    except OSError:
        return False
