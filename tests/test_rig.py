"""The rig driver on an in-memory transport: byte transcripts, faults, the ANO calibration, the
bandwidth budget, the link probe, the encoder counter, the journal."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from rest2rest import artefacts
from rest2rest.errors import Rest2restError
from rest2rest.identification.logs import read_log
from rest2rest.trials import counter as counter_protocol
from rest2rest.plant import Plant
from rest2rest.trials.batch import TRIAL_COLUMNS
from rest2rest.trials.correction import Correction
from rest2rest.trials.protocol import (EPICS_ANO, LOCKSTEP_MARK, OVERBOT_ANO, STATUS_DISABLED, STATUS_ERROR, STATUS_ESTOP,
                                       STATUS_LIMIT_HIGH, STATUS_LIMIT_LOW, STATUS_MOVING, CurrentMap, command_bytes,
                                       parse_command, reply_bytes, says_lockstep, text_reply_bytes, tick_time)
from rest2rest.trials.rig import (CounterLink, Link, RigFault, RigSettings, check_budget, check_config, current_units,
                                  home, link_summary, measured_settings, probe_link, run_rig_trials, run_trial,
                                  tick_needs, torque_plan, units_torque)
from rest2rest.trials.rig.corrected import CorrectedPlan

DT = 0.005
QUERIES = {"POS": "position", "EP": "external_position", "ST": "status", "SR": "sample_period"}
ZERO = EPICS_ANO.zero
OFF = b"\r" + command_bytes("current_limit", ZERO) + command_bytes("disable")  # what Link.disable sends
FAST = {"baud": 115200, "reply_latency": 1e-4}  # a link the budget lets through at dt = 5 ms


class FakeClock:
    """Monotonic time that only sleeps move."""

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now

    def sleep(self, seconds):
        self.now += max(seconds, 0.0)


class FakePort:
    """A scripted controller: disk 1 moves `step` counts per tick while enabled, disk 2 follows one
    tick behind from EP_OFFSET.  `fault(tick, name) -> bytes | None` may replace a reply (b'' = none).
    `status` is or-ed into every ST reply; `after_enable` too once the drive is on."""

    EP_OFFSET = 5000

    def __init__(self, step=3, fault=None, status=0, after_enable=0):
        self.sent, self.buffer = [], b""
        self.enabled, self.ticks, self.pos0, self.step = False, -1, 0, step
        self.fault, self.status, self.after_enable = fault, status, after_enable
        self.closed = False

    def write(self, data):
        if self.closed:
            raise OSError("device disconnected")
        self.sent.append(data)
        for line in filter(None, data.split(b"\r")[:-1]):  # a bare CR ends a half-sent line: no command
            node, cmd, arg = parse_command(line)
            if cmd == "EN":
                self.enabled, self.ticks = True, -1
            elif cmd == "DI":
                self.enabled = False
            elif cmd == "HO":
                self.pos0 = self._pos()
            elif cmd == "FV":
                self.buffer += text_reply_bytes("MVP 2001 FAKE")
            elif cmd in QUERIES:
                if cmd == "POS" and self.enabled:
                    self.ticks += 1
                value = {"POS": self._pos() - self.pos0, "EP": self._pos() - self.step + self.EP_OFFSET, "SR": 500,
                         "ST": self.status | (self.after_enable if self.enabled else STATUS_DISABLED)}[cmd]
                reply = reply_bytes(QUERIES[cmd], value)
                if self.fault is not None and self.enabled:
                    reply = self.fault(self.ticks, cmd, reply)
                self.buffer += reply
        return len(data)

    def _pos(self):
        return 1000 + self.step * max(self.ticks, 0)

    def read(self, n):
        data, self.buffer = self.buffer[:n], self.buffer[n:]
        return data

    def reset_input_buffer(self):
        self.buffer = b""

    def close(self):
        self.closed = True


class FakeCounter:
    """The separate encoder counter beside a FakePort: both of its counts, from its own offsets."""

    def __init__(self, controller, offsets=(-70, 900)):
        self.controller, self.offsets, self.sent, self.buffer = controller, offsets, [], b""

    def write(self, data):
        self.sent.append(data)
        if data == counter_protocol.QUERY:
            c = self.controller
            if c.enabled:
                c.ticks += 1
            self.buffer += counter_protocol.reply_bytes(c._pos() + self.offsets[0], c._pos() - c.step + self.offsets[1])
        return len(data)

    def read(self, n):
        data, self.buffer = self.buffer[:n], self.buffer[n:]
        return data

    def reset_input_buffer(self):
        self.buffer = b""

    def close(self):
        pass


def settings(**kw):
    return RigSettings(**{"port": "fake://", "between": "none", **kw})


def batch_settings(**kw):
    """For batches on FakePorts, paced by the real clock: lateness is no concern of these tests; a
    motor constant for which the test design's 0.6 N m is 2 A, inside the EPICS table."""
    return settings(max_late_ticks=10**6, kt=0.3, probe_rounds=3, **FAST, **kw)


def trial(port, plan, s=None, clock=None, counter=None):
    clock = clock or FakeClock()
    return run_trial(Link(port), np.asarray(plan), DT, s or settings(), clock=clock, sleep=clock.sleep, counter=counter)


def lines(port):
    return b"".join(port.sent).split(b"\r")[:-1]


def test_transcript_of_a_three_tick_trial_is_byte_exact():
    s = settings()
    port = FakePort()
    rows = trial(port, [2969, 2969, 0], s)
    assert port.sent == [
        b"1 ST\r", b"1 POS\r1 EP\r", b"1 POS\r1 EP\r", b"1 HO 0\r", b"1 POS\r1 EP\r",
        b"1 SM 1000\r1 ANO 2103\r1 AB\r", b"1 EN\r1 V 10000\r", b"1 ST\r",  # AB before EN, as EPICS does
        b"1 POS\r1 EP\r1 ANO 2969\r", b"1 POS\r1 EP\r", b"1 POS\r1 EP\r1 ANO 2103\r",
        b"1 ST\r", b"1 ANO 2103\r", b"1 DI\r",
    ]
    assert rows["tick"].tolist() == [0, 1, 2]
    assert rows["counts1"].tolist() == [0, 3, 6]
    base = 1000 + FakePort.EP_OFFSET - 3  # disk 2 trails by one step, from its own start count
    assert rows["counts2"].tolist() == [base, base + 3, base + 6]
    assert not rows["late"].any()
    assert rows["t_send"].tolist() == pytest.approx([0, DT, 2 * DT])


def test_a_negative_torque_reverses_the_velocity_command_once():
    port = FakePort(step=0)
    trial(port, [-2500, -2500, 2300], settings())
    sent = lines(port)
    assert sent.count(b"1 V -10000") == 1 and sent.count(b"1 V 10000") == 2  # at enable, and back at 2300
    assert b"1 ANO 2500" in sent and b"1 ANO 2300" in sent


def test_ano_is_the_epics_line_and_the_torque_its_quantised_current():
    s = settings(kt=0.3)
    assert EPICS_ANO.code([0.1, 1.0, 2.3]).tolist() == [2190, 2969, 4095]  # round(0.865909 mA + 2103.431)
    assert current_units([0.3, -0.03, 0.0, 1e-11], s).tolist() == [2969, -2190, 0, 0]  # 1e-11 N m: the zero code
    assert units_torque([2969, -2190, 0], s) == pytest.approx([0.3, -0.03, 0.0], abs=0.3 * 1.2e-3)
    assert float(EPICS_ANO.current(ZERO)) == 0.0 and float(EPICS_ANO.current(2000)) == 0.0
    assert OVERBOT_ANO.code([0.0, 0.4, 18.2]).tolist() == [2000, round(0.4 * 226.8 + 2111.9), 4012]  # Overbot's pieces
    assert abs(int(OVERBOT_ANO.code(1.0)) - (1.0 * 226.8 + 2111.9)) < 12  # its pieces do not quite join
    assert torque_plan([0.3], 3, s).tolist() == [2969, 0, 0]


@pytest.mark.parametrize("u, kw, message", [
    ([0.6], {}, r"profile: \|u\| up to 0.6 N m needs 16 A at kt = 0.0375 N m/A; the ANO table \(trials.rig.torque.ano\) "
                r"covers 0.1 .. 2.3 A only"),
    ([0.6], {"kt": 0.3, "max_current": 1.5, "home_current": 1.0}, "needs 2 A at kt = 0.3 N m/A, more than trials.rig.torque.max_current = 1.5 A"),
    ([0.001, 0.0], {}, r"needs 0.02667 A at kt = 0.0375 N m/A, below the ANO table's range 0.1 .. 2.3 A"),
])
def test_a_profile_outside_the_ano_table_is_refused_saying_what_it_needs(u, kw, message):
    with pytest.raises(Rest2restError, match=message):
        torque_plan(u, 3, settings(**kw))


def test_the_ano_table_is_checked():
    for kw, message in (({"amps": (0.1,), "codes": (2190.0,)}, "two lists"), ({"amps": (0.1, 0.05)}, "increase strictly"),
                        ({"codes": (3000.0, 2000.0)}, "increase strictly"), ({"zero": 2500}, "zero: must be an integer"),
                        ({"amps": (0.1, float("nan"))}, "finite")):
        with pytest.raises(Rest2restError, match=message):
            CurrentMap(**{"amps": (0.1, 2.3), "codes": (2190.0, 4095.0), "zero": 2103, **kw})
    with pytest.raises(Rest2restError, match="home_current: 3 A is outside 0.1 .. 2.3 A"):
        settings(home_current=3.0)


@pytest.mark.parametrize("fault, reason", [
    (lambda tick, cmd, reply: b"" if tick == 1 else reply, "tick 1: no reply to position, external_position, status"),
    (lambda tick, cmd, reply: b"" if (tick, cmd) == (1, "POS") else reply, "tick 1: short reply .* 30 of 47 bytes"),
    (lambda tick, cmd, reply: b"\r\n0001 0000ZZZZ\r\n" if (tick, cmd) == (1, "POS") else reply, "not hexadecimal"),
    (lambda tick, cmd, reply: b"\x00\xff garbage \x00\x00\x00\x00\x00\x00" if (tick, cmd) == (1, "EP") else reply, "garbled"),
    (lambda tick, cmd, reply: reply[:7] if (tick, cmd) == (2, "EP") else reply, "short reply to position"),
    (lambda tick, cmd, reply: reply_bytes("position", 4000) if (tick, cmd) == (1, "POS") else reply, "encoder 1 jumped"),
    (lambda tick, cmd, reply: reply_bytes("status", STATUS_ESTOP) if (tick, cmd) == (2, "ST") else reply, "tick 2: e-stop"),
    (lambda tick, cmd, reply: reply_bytes("status", STATUS_ERROR) if (tick, cmd) == (2, "ST") else reply,
     r"tick 2: error bit \(status 0x0010\)"),
    (lambda tick, cmd, reply: reply_bytes("status", STATUS_LIMIT_HIGH) if (tick, cmd) == (1, "ST") else reply,
     r"tick 1: limit switch \(0x2000\) \(status 0x2000\)"),
    (lambda tick, cmd, reply: reply_bytes("status", STATUS_LIMIT_LOW | STATUS_ERROR) if (tick, cmd) == (2, "ST") else reply,
     r"tick 2: error bit and limit switch \(0x8000\) \(status 0x8010\)"),
])
def test_a_fault_disables_the_motor_at_once_and_keeps_the_rows(fault, reason):
    port = FakePort(fault=fault)
    with pytest.raises(RigFault, match=reason) as info:
        trial(port, [2500] * 6, settings(status_every=1))
    assert info.value.tick is not None and info.value.tick <= 2
    assert port.sent[-1] == OFF
    assert not port.enabled
    replied = not any(word in reason for word in ("reply", "hex", "garbled"))  # else the tick has no data
    assert len(info.value.rows) == info.value.tick + replied


def test_an_e_stop_is_found_at_the_end_of_a_trial_without_status_ticks():
    def estop_from_tick_3(tick, cmd, reply):
        return reply_bytes("status", STATUS_ESTOP | STATUS_DISABLED) if cmd == "ST" and tick >= 3 else reply

    port = FakePort(fault=estop_from_tick_3)
    with pytest.raises(RigFault, match="^e-stop during the trial$") as info:
        trial(port, [2500] * 6, settings(status_every=0))
    assert info.value.tick == 6 and len(info.value.rows) == 6 and not port.enabled


def test_a_limit_switch_or_a_drive_that_does_not_enable_stops_the_trial_before_any_tick():
    port = FakePort(status=STATUS_LIMIT_LOW)
    with pytest.raises(RigFault, match=r"limit switch \(0x8000\) active before the trial"):
        trial(port, [2500])
    assert b"1 EN" not in lines(port)
    port = FakePort(after_enable=STATUS_DISABLED)  # EN did not take (the status ended in 8, say)
    with pytest.raises(RigFault, match=r"the drive did not enable \(status 0x0100\)"):
        trial(port, [2500])
    assert port.sent[-1] == OFF and b"1 ANO 2500" not in lines(port)
    port = FakePort(after_enable=STATUS_ERROR)
    with pytest.raises(RigFault, match=r"the drive did not enable: error bit \(status 0x0010\)"):
        trial(port, [2500])


def test_ctrl_c_mid_trial_disables_the_motor_and_is_a_recorded_fault():
    port, clock = FakePort(), FakeClock()

    def sleep(seconds):
        if port.ticks == 3:
            raise KeyboardInterrupt
        clock.sleep(seconds)

    with pytest.raises(RigFault, match="interrupted by the operator") as info:
        run_trial(Link(port), np.full(6, 2500), DT, settings(), clock=clock, sleep=sleep)
    assert port.sent[-1] == OFF and len(info.value.rows) == 4


class Homing(FakePort):
    """Reports a move in progress for `polls` status queries after M, then at the start."""

    def __init__(self, polls):
        super().__init__(step=0)
        self.polls = polls

    def write(self, data):
        if b"1 ST\r1 POS\r" == data:
            moving = self.polls > 0
            self.polls -= 1
            self.sent.append(data)
            self.buffer += reply_bytes("status", STATUS_MOVING if moving else 0) + reply_bytes("position", 40 * moving)
            return len(data)
        return super().write(data)


def test_homing_moves_back_at_its_current_limit_and_waits_for_the_move():
    port, clock = Homing(polls=2), FakeClock()
    home(Link(port), settings(home_current=1.0), sleep=clock.sleep, clock=clock)
    assert port.sent == [b"1 SM 1000\r1 ANO 2969\r1 AB\r", b"1 EN\r1 LA 0\r1 M\r"] + [b"1 ST\r1 POS\r"] * 3 + [OFF]
    port, clock = Homing(polls=10**6), FakeClock()
    with pytest.raises(RigFault, match="homing did not reach the start within 10 s"):
        home(Link(port), settings(), sleep=clock.sleep, clock=clock)
    assert port.sent[-1] == OFF


def test_the_port_failing_mid_trial_is_a_fault_naming_it():
    port = FakePort()
    clock = FakeClock()
    original = port.write

    def write(data):
        if port.ticks >= 2:
            port.closed = True
        return original(data)

    port.write = write
    with pytest.raises(RigFault, match="tick 3: port failed on write: device disconnected") as info:
        run_trial(Link(port), np.full(6, 2500), DT, settings(), clock=clock, sleep=clock.sleep)
    assert not info.value.disabled  # the disable command could not go out either


def test_too_many_late_ticks_end_the_trial():
    port = FakePort()
    clock = FakeClock()
    sleep = clock.sleep

    def slow_sleep(seconds):  # every wait overshoots by 2 ms: 40 % of dt, beyond the 20 % tolerance
        sleep(seconds + 0.002)

    with pytest.raises(RigFault, match="4 late ticks, more than max_late_ticks = 3"):
        run_trial(Link(port), np.full(10, 2500), DT, settings(), clock=clock, sleep=slow_sleep)
    assert not port.enabled
    # the same ticks from a controller that says its plant runs a lock-step clock: recorded, not failed
    rows = run_trial(Link(FakePort()), np.full(10, 2500), DT, settings(), clock=clock, sleep=slow_sleep, lockstep=True)
    assert len(rows) == 10 and rows["late"].sum() >= 9


@pytest.mark.parametrize("reply, lockstep", [
    (f"rest2rest MVP 2001 emulator {LOCKSTEP_MARK}", True), (LOCKSTEP_MARK, True),
    ("rest2rest MVP 2001 emulator", False), (f"{LOCKSTEP_MARK} firmware 3.2", False),
    (f"firmware {LOCKSTEP_MARK}x", False), ("", False), (None, False)])
def test_only_an_fv_reply_ending_in_the_lockstep_word_relaxes_timing(reply, lockstep):
    assert says_lockstep(reply) is lockstep


def test_safety_checks_refuse_an_e_stop_and_a_moving_rig():
    with pytest.raises(RigFault, match="e-stop is active"):
        trial(FakePort(status=STATUS_ESTOP), [2500])

    class Moving(FakePort):
        def _pos(self):
            self.ticks += 1
            return 10 * self.ticks

    with pytest.raises(RigFault, match="not at rest: disk 1 moved"):
        trial(Moving(), [2500])


def test_with_a_counter_the_encoders_come_from_it_and_the_controller_carries_only_torque():
    port = FakePort()
    count = FakeCounter(port)
    rows = trial(port, [2969, 2969, 0], settings(encoder_source="counter"), counter=CounterLink(count))
    assert port.sent == [b"1 ST\r", b"1 HO 0\r", b"1 POS\r", b"1 SM 1000\r1 ANO 2103\r1 AB\r", b"1 EN\r1 V 10000\r",
                         b"1 ST\r", b"1 ANO 2969\r", b"1 ANO 2103\r",  # the ticks: torque commands only
                         b"1 ST\r", b"1 ANO 2103\r", b"1 DI\r"]
    assert count.sent == [counter_protocol.QUERY] * 6  # at rest twice, the start counts, three ticks
    assert rows["counts1"].tolist() == [930, 933, 936]  # the counter's own counts (offset -70), zeroed in software
    assert rows["counts2"].tolist() == [1897, 1900, 1903]


def test_a_counter_reply_fault_names_the_counter():
    port = FakePort()
    count = FakeCounter(port)
    original = count.write

    def drop_at_tick_1(data):
        original(data)
        if port.ticks == 1:
            count.buffer = b""
        return len(data)

    count.write = drop_at_tick_1
    with pytest.raises(RigFault, match="tick 1: counter: no reply"):
        trial(port, [2500] * 4, settings(encoder_source="counter"), counter=CounterLink(count))
    assert port.sent[-1] == OFF


# --------------------------------------------------------------------------- the bandwidth budget


def test_the_shipped_link_is_refused_at_dt_5_ms_with_what_would_work():
    with pytest.raises(Rest2restError, match=r"^trials.rig.baud: a tick needs 53.83 ms on the controller link at 19200 "
                       r"baud \(assumed reply latency 33 ms\), more than 90% of dt = 5 ms; would work: dt >= 59.81 ms$"):
        check_budget(settings(), DT)  # the drivers' 19200 baud and EPICS's 33 ms wait
    with pytest.raises(Rest2restError, match=r"20.83 ms .* would work: 115200 baud \(no public source shows the controller "
                       r"above 19200\) or dt >= 23.15 ms$"):  # the counter alone does not do: 11.46 ms of torque commands
        check_budget(settings(reply_latency=0.0), DT)
    with pytest.raises(Rest2restError, match=r"3.57 ms .* would work: .*encoders.source: counter \(a separate encoder counter"):
        check_budget(settings(baud=115200, reply_latency=1e-4), 0.0035)
    with pytest.raises(Rest2restError, match=r"230400 baud .* or status_every: 0"):
        check_budget(settings(baud=115200, reply_latency=1e-4, status_every=10), DT)


def test_each_link_is_checked_on_its_own():
    s = settings(encoder_source="counter", baud=57600, reply_latency=0.033)
    need = check_budget(s, DT)  # set commands get no reply: the controller's latency does not count
    assert set(need) == {"dt_ms", "limit_ms", "controller_ms", "counter_ms"} and need["controller_ms"] < 4.5
    assert tick_needs(s)["controller"] == pytest.approx(22 * 10 / 57600)  # V -10000 and ANO 4095
    with pytest.raises(Rest2restError, match=r"^trials.rig.encoders.baud: a tick needs 21.97 ms on the counter link at "
                       r"9600 baud .* would work: encoders.baud: 57600 or dt >= 24.42 ms$"):
        check_budget(replace_settings(s, counter_baud=9600), DT)
    with pytest.raises(Rest2restError, match="the controller link at 19200 baud .* would work: 57600 baud"):
        check_budget(replace_settings(s, baud=19200), DT)  # torque commands alone: 11.5 ms at 19200


def replace_settings(s, **kw):
    from dataclasses import replace

    return replace(s, **kw)


def test_a_slow_reply_is_named_as_what_would_work():
    with pytest.raises(Rest2restError, match=r"a reply latency <= 1.03 ms \(SD sets the controller's reply delay\)"):
        check_budget(settings(baud=115200, reply_latency=0.002), DT)


def test_budget_fixes_also_meet_the_timeout():
    with pytest.raises(Rest2restError, match=r"at 9600 baud.*would work: 115200 baud .* or dt >= 46.41 ms with "
                       r"timeout >= 41.77 ms$"):  # a longer dt alone would leave the 10 ms timeout too short
        check_budget(settings(baud=9600, reply_latency=1e-4, timeout=0.01), DT)
    with pytest.raises(Rest2restError, match="timeout: 10 ms is shorter than a tick's exchange, 41.77 ms"):
        check_budget(settings(baud=9600, reply_latency=1e-4, timeout=0.01), 0.0465)


def test_the_config_check_refuses_a_umax_beyond_the_ano_table():
    config = yaml.safe_load((Path(__file__).resolve().parents[1] / "config/config.yaml").read_text())
    rig = {**config["trials"]["rig"], **FAST}
    with pytest.raises(Rest2restError, match=r"^trials.rig.torque: design.umax = 0.6 N m needs 16 A at kt = 0.0375 N m/A; "
                       r"the ANO table \(trials.rig.torque.ano\) covers 0.1 .. 2.3 A only"):
        check_config(rig, 8192, DT, 0.6)
    check_config({**rig, "torque": {**rig["torque"], "kt": 0.3}}, 8192, DT, 0.6)
    with pytest.raises(Rest2restError, match="trials.rig.baud: a tick needs"):
        check_config({**config["trials"]["rig"], "torque": {**rig["torque"], "kt": 0.3}}, 8192, DT, 0.6)


def test_tick_time_is_the_critical_path_of_the_replies():
    # One query at 10 bits per byte: 6 bytes out, latency, 17 bytes back; commands sent meanwhile.
    byte = 10 / 115200
    assert tick_time(115200, ["position"], 0, 1e-4) == pytest.approx(6 * byte + 1e-4 + 17 * byte)
    assert tick_time(115200, ["position"], 100, 0) == pytest.approx(106 * byte)
    assert tick_time(115200, [(2, 19)], 0, 0) == pytest.approx(21 * byte)  # the counter's query


def test_config_defaults_are_the_package_defaults():
    config = yaml.safe_load((Path(__file__).resolve().parents[1] / "config/config.yaml").read_text())
    rig = config["trials"]["rig"]
    assert RigSettings.from_config(rig, config["identification"]["counts_per_rev"]) == RigSettings(port=rig["port"])
    assert RigSettings(port="x").current_map == EPICS_ANO


def test_settings_from_cli_pairs_are_typed_checked_and_round_trip():
    s = RigSettings.from_pairs(["port=/dev/ttyS0", "baud=57600", "kt=0.05", "between=home", "sd=0",
                                "ano_amps=0.0,1.0", "ano_codes=2000,3000", "ano_zero=2000", "max_current=1",
                                "home_current=0.5"])
    assert (s.port, s.baud, s.kt, s.between, s.sd, s.ano_amps, s.ano_codes) == \
        ("/dev/ttyS0", 57600, 0.05, "home", 0, (0.0, 1.0), (2000.0, 3000.0))
    assert RigSettings.from_pairs(s.as_pairs()) == s
    assert "sd=" not in " ".join(RigSettings(port="x").as_pairs())  # None: left out, the default
    for bad, message in ((["baud=57600"], "port=URL is required"), (["port=x", "baud=fast"], "baud: expected int"),
                         (["port=x", "colour=red"], "KEY one of"), (["port=x", "between=later"], "between: must be one of"),
                         (["port=x", "home_current=30"], "home_current: 30 A is outside"),
                         (["port=x", "encoder_source=laser"], "encoders.source: must be one of"),
                         (["port=x", "rt_priority=120"], "rt_priority: must be in"),
                         (["port=x", "ano_amps=1,x"], "ano_amps: expected tuple")):
        with pytest.raises(Rest2restError, match=message):
            RigSettings.from_pairs(bad)


# --------------------------------------------------------------------------- the link probe


def test_the_probe_times_each_query_and_reads_fv_and_sr():
    port = FakePort()
    probe = probe_link(Link(port), settings(probe_rounds=4, sd=0))
    c = probe["controller"]
    assert c["round_trips"] == 12 and c["baud"] == 19200 and set(c["per_query"]) == {"POS", "EP", "ST"}
    assert 0 <= c["median_ms"] <= c["p99_ms"] <= c["max_ms"] and c["latency_p99_ms"] == 0.0  # no wire on a FakePort
    assert (probe["firmware"], probe["sample_period_us"], probe["counter"]) == ("MVP 2001 FAKE", 500, None)
    assert port.sent[:2] == [OFF, b"1 SD 0\r"]  # the motor off first; SD only when configured
    assert not port.enabled


def test_the_probe_measures_the_counter_and_tolerates_a_silent_fv():
    class NoFirmware(FakePort):
        def write(self, data):
            return len(data) if data in (b"1 FV\r", b"1 SR\r") else super().write(data)

    port = NoFirmware()
    probe = probe_link(Link(port), settings(probe_rounds=2, timeout=0.01), CounterLink(FakeCounter(port)))
    assert probe["firmware"] is None and probe["sample_period_us"] is None
    assert probe["counter"]["round_trips"] == 2


def test_a_failed_probe_query_is_a_fault_before_anything_is_enabled():
    port = FakePort()
    port.write = lambda data, write=port.write: len(data) if data == b"1 EP\r" else write(data)
    with pytest.raises(RigFault, match="link probe: no reply to external_position"):
        probe_link(Link(port), settings())
    assert b"1 EN" not in lines(port)


def test_the_measured_latency_replaces_the_configured_one():
    probe = {"controller": {"latency_p99_ms": 2.5}, "counter": {"latency_p99_ms": 0.5}}
    s = measured_settings(settings(encoder_source="counter"), probe)
    assert (s.reply_latency, s.counter_latency) == (0.0025, 0.0005)
    with pytest.raises(Rest2restError, match=r"measured reply latency 2.5 ms"):
        check_budget(measured_settings(settings(baud=115200), probe), DT, measured=True)


# --------------------------------------------------------------------------- the batch and its journal


@pytest.fixture
def profile(tmp_path, plant_yaml):
    from rest2rest.cli import main

    path = tmp_path / "robust.parquet"
    assert main(["design", "--plant", str(plant_yaml), "--variant", "robust", "--dt", "0.02", "--umax", "0.6",
                 "--xf", "1", "--epsilon", "0.001", "--out", str(path)]) == 0
    return path


class Opener:
    """Hands out FakePorts; `faults` maps a port's serial number to its fault function."""

    def __init__(self, faults=None):
        self.faults, self.ports = faults or {}, []

    def __call__(self, url, baud, timeout):
        port = FakePort(step=1, fault=self.faults.get(len(self.ports)))
        self.ports.append(port)
        return port


def run(profile, plant_yaml, tmp_path, opener, count=3, settle=0.1, **kw):
    return run_rig_trials(plant_yaml, profile, settle, count, batch_settings(**kw), tmp_path / "out.parquet",
                          tmp_path / "raw", progress=open("/dev/null", "w"), opener=opener, isolate=False)


def test_a_failed_batch_keeps_its_finished_trials_and_resumes_where_it_stopped(profile, plant_yaml, tmp_path):
    ticks = {"n": 0}

    def second_trial_drops(tick, cmd, reply):  # trial 1 (the second EN) loses a reply at tick 3
        ticks["n"] += cmd == "POS" and tick == 0
        return b"" if (ticks["n"], tick, cmd) == (2, 3, "EP") else reply

    opener = Opener({0: second_trial_drops})
    with pytest.raises(Rest2restError, match=r"rig: trial 2 of 3 failed: tick 3: short reply to position, "
                       r"external_position: 17 of 34 bytes \(a reply missing or cut\); motor disabled; 1 finished trial\(s\) kept in .*run again to resume"):
        run(profile, plant_yaml, tmp_path, opener)
    assert not (tmp_path / "out.parquet").exists()
    journal = next((tmp_path / "raw" / "robust").iterdir())
    assert sorted(p.name for p in journal.iterdir()) == ["run_001.json", "trial_000.csv", "trial_000.parquet",
                                                         "trial_001.failed-1.parquet"]

    frame = run(profile, plant_yaml, tmp_path, opener)
    resumed = opener.ports[1]
    assert sum(line == b"1 EN" for line in lines(resumed)) == 2  # trials 1 and 2 only: trial 0 is not repeated
    art = artefacts.read(tmp_path / "out.parquet", "trials")
    assert list(frame.columns) == [*TRIAL_COLUMNS, "t_send", "t_reply", "late"]
    assert art.meta["backend"] == "rig" and art.meta["count"] == 3
    assert art.meta["failures"] == [{"trial": 1, "attempt": 1, "tick": 3,
                                     "reason": "tick 3: short reply to position, external_position: 17 of 34 bytes "
                                               "(a reply missing or cut)"}]
    assert [r["attempts"] for r in art.meta["trial_table"]] == [1, 2, 1]
    assert [r["run"] for r in art.meta["trial_table"]] == [1, 2, 2]
    assert [r["run"] for r in art.meta["runs"]] == [1, 2]
    probe = art.meta["link_probe"]
    assert probe["firmware"] == "MVP 2001 FAKE" and probe["controller"]["round_trips"] == 9
    assert probe["budget"]["controller_ms"] < probe["budget"]["limit_ms"] == pytest.approx(0.9 * 20)
    assert art.meta["realtime"]["sched_fifo"] is False and art.meta["realtime"]["watchdog"] is False
    summary = link_summary(art.meta)
    assert summary["FV"] == "MVP 2001 FAKE" and summary["encoders"] == "controller" and summary["SCHED_FIFO"] is False
    assert frame.groupby("trial").size().nunique() == 1
    one = frame[frame["trial"] == 0]
    assert one["th1"].to_numpy()[:3] == pytest.approx(np.arange(3) * 2 * np.pi / 8192)
    assert one["w1"].isna().all() and one["mode"].isna().all()

    log = read_log(journal / "trial_000.csv", 8192)  # the raw log feeds identification as it is
    assert log.dt == pytest.approx(0.02)
    assert log.th1[:3] == pytest.approx(np.arange(3) * 2 * np.pi / 8192)
    assert log.u == pytest.approx(one["u"].to_numpy())

    run(profile, plant_yaml, tmp_path, Opener())  # everything journalled: no port is even opened
    assert artefacts.read(tmp_path / "out.parquet", "trials").meta == art.meta


def test_a_link_the_probe_finds_too_slow_is_refused_before_the_motor_is_enabled(profile, plant_yaml, tmp_path):
    class Slow(Opener):
        def __call__(self, url, baud, timeout):
            port = super().__call__(url, baud, timeout)
            read = port.read

            def slow_read(n):
                import time
                time.sleep(0.02)  # 20 ms a reply: the probe measures it
                return read(n)

            port.read = slow_read
            return port

    opener = Slow()
    with pytest.raises(Rest2restError, match=r"^rig: link probe: trials.rig.baud: a tick needs .* \(measured reply latency "
                       r"\d+(\.\d+)? ms\), more than 90% of dt = 20 ms; would work: .*; the motor was not enabled$"):
        run(profile, plant_yaml, tmp_path, opener)
    assert b"1 EN" not in lines(opener.ports[0]) and opener.ports[0].sent[-1] == OFF
    journal = next((tmp_path / "raw" / "robust").iterdir())
    assert "refused" in yaml.safe_load((journal / "run_001.json").read_text())["probe"]["budget"]


def test_a_batch_with_the_encoder_counter(profile, plant_yaml, tmp_path):
    opened = []

    def opener(url, baud, timeout):
        port = FakePort(step=1) if not opened else FakeCounter(opened[0])
        opened.append(port)
        return port

    frame = run_rig_trials(plant_yaml, profile, 0.1, 2, batch_settings(encoder_source="counter", counter_port="fake://c"),
                           tmp_path / "out.parquet", tmp_path / "raw", progress=open("/dev/null", "w"), opener=opener,
                           isolate=False)
    assert len(opened) == 2 and frame.groupby("trial")["th1"].apply(lambda th: th.diff().max()).max() > 0
    probe = artefacts.read(tmp_path / "out.parquet", "trials").meta["link_probe"]
    assert probe["counter"]["round_trips"] == 3 and "counter_ms" in probe["budget"]


def test_the_operator_is_asked_before_every_trial_but_the_first_and_before_a_retry(profile, plant_yaml, tmp_path):
    asked = []

    def fail_first(tick, cmd, reply):
        return b"" if (tick, cmd) == (1, "POS") and not asked else reply

    opener = Opener({0: fail_first})
    s = batch_settings(between="prompt")
    out, raw = tmp_path / "out.parquet", tmp_path / "raw"
    with pytest.raises(Rest2restError, match="trial 1 of 3 failed"):
        run_rig_trials(plant_yaml, profile, 0.1, 3, s, out, raw, progress=open("/dev/null", "w"), opener=opener,
                       prompt=lambda i, n: asked.append((i, n)), isolate=False)
    assert asked == []  # the first trial starts where the operator set the rig up
    run_rig_trials(plant_yaml, profile, 0.1, 3, s, out, raw, progress=open("/dev/null", "w"), opener=opener,
                   prompt=lambda i, n: asked.append((i, n)), isolate=False)
    assert asked == [(0, 3), (1, 3), (2, 3)]  # trial 0 again: the failed attempt left the rig off its start


def test_ctrl_c_between_trials_is_a_one_line_error_and_the_motor_is_off(profile, plant_yaml, tmp_path):
    def interrupt(i, n):
        raise KeyboardInterrupt

    opener = Opener()
    with pytest.raises(Rest2restError, match=r"^rig: interrupted at trial 2 of 3, which is not kept; 1 finished"):
        run_rig_trials(plant_yaml, profile, 0.1, 3, batch_settings(between="prompt"), tmp_path / "out.parquet",
                       tmp_path / "raw", progress=open("/dev/null", "w"), opener=opener, prompt=interrupt, isolate=False)
    assert opener.ports[0].sent[-1] == OFF and opener.ports[0].closed


@pytest.mark.parametrize("settle", [-1.0, float("inf"), float("nan")])
def test_a_bad_settle_window_is_refused(profile, plant_yaml, tmp_path, settle):
    with pytest.raises(Rest2restError, match="settle: must be a number of seconds in"):
        run(profile, plant_yaml, tmp_path, Opener(), settle=settle)


def test_a_profile_beyond_the_table_is_refused_before_any_port_opens(profile, plant_yaml, tmp_path):
    opener = Opener()
    with pytest.raises(Rest2restError, match="needs 16 A at kt = 0.0375 N m/A; the ANO table"):
        run_rig_trials(plant_yaml, profile, 0.1, 1, settings(**FAST), tmp_path / "out.parquet", tmp_path / "raw",
                       progress=open("/dev/null", "w"), opener=opener, isolate=False)
    assert opener.ports == []


def test_another_profile_starts_its_own_journal(profile, plant_yaml, tmp_path):
    run(profile, plant_yaml, tmp_path, Opener(), count=1)
    frame, meta = artefacts.read(profile).frame, artefacts.read(profile).meta
    frame.loc[0, "u"] = 0.5
    artefacts.write(profile, "design", frame, meta, artefacts.read(profile).provenance)
    opener = Opener()
    run(profile, plant_yaml, tmp_path, opener, count=1)
    assert len(opener.ports) == 1 and len(list((tmp_path / "raw" / "robust").iterdir())) == 2


def test_the_statistics_take_a_rig_batch(profile, plant_yaml, tmp_path):
    from rest2rest.cli import main

    run(profile, plant_yaml, tmp_path, Opener(), count=2, settle=0.6)
    assert main(["statistics", "--trials", str(tmp_path / "out.parquet"), "--design", str(profile),
                 "--rest-band", "0.02", "--out-dir", str(tmp_path / "stats")]) == 0
    per_trial = artefacts.read(tmp_path / "stats" / "trials.parquet", "trial_stats").frame
    assert len(per_trial) == 2 and per_trial["residual_energy_true"].isna().all()
    assert per_trial["th1_ss"].notna().all()


def test_a_disk_1_that_never_sticks_before_a_correction_is_a_fault_with_the_motor_off():
    """The fake controller's disk 1 moves 3 counts every tick: it never sticks."""
    s, settle = settings(), 0.1
    meta = {"dt": DT, "xf": 1.0, "umax": 0.06}
    plant = Plant(J1=0.00214, J2=0.01129, k=1.585, fc=0.119, fs=0.25, beta=0.001)
    plan = CorrectedPlan(np.full(4, 0.06), meta, plant, Correction(moves=1), settle, s).trial()
    port, clock = FakePort(), FakeClock()
    with pytest.raises(RigFault) as info:
        run_trial(Link(port), plan, DT, s, clock=clock, sleep=clock.sleep)
    wait = round(settle / DT)
    assert info.value.reason == f"tick {4 + wait + 1}: disk 1 did not stick within 0.1 s after move 0"
    assert info.value.tick == 4 + wait + 1 and port.sent[-1] == OFF and not port.enabled
    rows = info.value.rows
    assert list(rows["tick"]) == list(range(4 + wait + 2)) and (rows["move"] == 0).all()
    assert (rows["units"][:4] > 0).all() and (rows["units"][4:] == 0).all()
