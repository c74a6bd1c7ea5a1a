"""Homing between trials: a position move of disk 1 back to the previous trial's start."""

from __future__ import annotations

import time

from ..protocol import STATUS_MOVING, command_bytes
from .link import Link, RigFault
from .loop import AB_WAIT, STILL_COUNTS, drive_fault, motor_off
from .settings import RigSettings

HOME_POLL, HOME_TIMEOUT = 0.05, 10.0  # s: status polls while homing, and the most a homing move may take


def home(link: Link, s: RigSettings, sleep=time.sleep, clock=time.monotonic) -> None:
    """A position move of disk 1 back to count 0 (the previous trial's start) at the homing current
    limit, waited for up to HOME_TIMEOUT s; the motor is off afterwards whatever happens."""
    units = int(s.current_map.code(s.home_current))
    try:
        link.flush()
        link.send(command_bytes("pwm_limit", s.pwm_limit, link.node) + command_bytes("current_limit", units, link.node)
                  + command_bytes("abort", None, link.node))
        sleep(AB_WAIT)
        link.send(command_bytes("enable", None, link.node) + command_bytes("load_absolute", 0, link.node)
                  + command_bytes("move", None, link.node))
        end = clock() + HOME_TIMEOUT
        while True:
            status, position = link.query("status", "position")
            if why := drive_fault(status):
                raise RigFault(f"{why} while homing")
            if not status & STATUS_MOVING and abs(position) <= STILL_COUNTS:
                break
            if clock() > end:
                raise RigFault(f"homing did not reach the start within {HOME_TIMEOUT:g} s (position {position} counts)")
            sleep(HOME_POLL)
    except RigFault as exc:
        raise motor_off(link, exc, None) from None
    except BaseException:  # Ctrl-C while homing ends the batch (the trial about to run is not kept)
        link.disable()
        raise
    link.disable()


