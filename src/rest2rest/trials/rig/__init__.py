"""The rig backend: a trial batch on the test bed, over the motion controller's serial port.

Per batch (`run_batch`): the profile's currents are checked against the ANO calibration and the
bandwidth budget against the configured link before any port is opened; then the real-time loop
runs in a child process under a watchdog parent (watchdog.py) that turns the motor off if the loop
dies, under SCHED_FIFO with its memory locked where permitted (realtime.py).  The loop first probes
the link (`probe_link`: a few hundred POS, EP and ST round trips, FV and SR) and checks the budget
again with the measured reply latency; a link that cannot serve one tick per dt is refused before
the motor is ever enabled.  Only a controller whose FV reply says its plant runs a lock-step clock
(the emulator's default, protocol.says_lockstep) has its latency and late ticks recorded without
failing on them: there a tick's timing has no physical meaning.

Per trial (`run_trial`): safety checks (no e-stop or limit switch, rig at rest), zero the encoders
(HO for disk 1; the external encoder of disk 2, and both counts of a separate encoder counter, have
no zero command, so their start counts are subtracted in software), AB then EN (EN fails while the
status word ends in 8), a status check that the drive is on, then one tick per dt against absolute
deadlines of the monotonic clock: read both encoders (from the controller, or from the separate
counter, counter.py), then command the profile's torque for the next hold interval; zero torque
through the settle window while logging; then disable.  Torque u (N m) becomes a saturating
velocity command in the direction of u and a current limit (ANO code, protocol.CurrentMap) for
|u| / Kt, so the logged u is the torque the integer code actually gives.  With trials.correction
(corrected.py) the trial is a first move and up to `moves` corrections, each designed between
ticks from POS and EP once disk 1 stuck, on the sim backend's sample clock.

A tick is late when its burst goes out more than late_tolerance x dt after its deadline.  Faults
(no reply, garbled or short reply, e-stop, the error bit, a limit switch, the port failing, too many
late ticks, an encoder jump; a correction's solve failing or late, disk 1 not sticking before a
correction) disable the motor at once and end the batch; finished trials are journalled one file
each (`results/trials/rig/raw/{variant}/{key}/`), so the next run resumes at the failed trial,
from its first move.  The journal key hashes the profile and the settings that shape a trial
(trials.correction too), so a new design starts a new journal and never mixes with an old one.
"""

from __future__ import annotations

from .settings import ENCODERS, RigSettings, check_budget, check_config, check_current, current_units, tick_needs, \
    tick_queries, torque_plan, units_torque

__all__ = ["CounterLink", "ENCODERS", "Link", "RigFault", "RigSettings", "batch_frame", "check_budget", "check_config",
           "check_current", "current_units", "home", "link_summary", "measured_settings", "open_port", "probe_link",
           "run_batch", "run_rig_trials", "run_trial", "tick_needs", "tick_queries", "torque_plan", "units_torque",
           "write_encoder_log"]


def __getattr__(name: str):
    """The names of the modules that load pandas and the serial link, imported when first asked for:
    the config check and the workflow read the settings alone (settings.py, imported above)."""
    if name not in __all__:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from . import homing, journal, link, loop, run, trials

    return next(getattr(m, name) for m in (homing, journal, link, loop, run, trials) if hasattr(m, name))
