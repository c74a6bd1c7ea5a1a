"""The rig driver on an in-memory transport: byte transcripts, faults, the bandwidth budget, the journal."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from rest2rest import artefacts
from rest2rest.errors import Rest2restError
from rest2rest.identification.logs import read_log
from rest2rest.trials.protocol import (STATUS_DISABLED, STATUS_ESTOP, STATUS_MOVING, command_bytes, parse_command,
                                reply_bytes, tick_time)
from rest2rest.trials.rig import (Link, RigFault, RigSettings, check_budget, current_units, home, run_rig_trials, run_trial,
                           torque_plan, units_torque)
from rest2rest.trials.batch import TRIAL_COLUMNS

DT = 0.005
QUERIES = {"POS": "position", "EP": "external_position", "ST": "status"}
OFF = b"\r" + command_bytes("current_limit", 0) + command_bytes("disable")  # what Link.disable sends


class FakeClock:
    """Monotonic time that only sleeps move; each write costs `cost` s."""

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now

    def sleep(self, seconds):
        self.now += max(seconds, 0.0)


class FakePort:
    """A scripted controller: disk 1 moves `step` counts per tick while enabled, disk 2 follows one
    tick behind from EP_OFFSET.  `fault(tick, name) -> bytes | None` may replace a reply (b'' = none)."""

    EP_OFFSET = 5000

    def __init__(self, step=3, fault=None, status=0):
        self.sent, self.buffer = [], b""
        self.enabled, self.ticks, self.pos0, self.step = False, -1, 0, step
        self.fault, self.status = fault, status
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
            elif cmd in QUERIES:
                if cmd == "POS" and self.enabled:
                    self.ticks += 1
                value = {"POS": self._pos() - self.pos0, "EP": self._pos() - self.step + self.EP_OFFSET,
                         "ST": self.status | (0 if self.enabled else STATUS_DISABLED)}[cmd]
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


def settings(**kw):
    return RigSettings(**{"port": "fake://", "between": "none", **kw})


def batch_settings(**kw):
    """For batches on FakePorts, paced by the real clock: lateness is no concern of these tests."""
    return settings(max_late_ticks=10**6, **kw)


def trial(port, plan, s=None, clock=None):
    clock = clock or FakeClock()
    return run_trial(Link(port), np.asarray(plan), DT, s or settings(), clock=clock, sleep=clock.sleep)


def lines(port):
    return b"".join(port.sent).split(b"\r")[:-1]


def test_transcript_of_a_three_tick_trial_is_byte_exact():
    s = settings()
    port = FakePort()
    rows = trial(port, [267, 267, 0], s)
    assert port.sent == [
        b"1 ST\r", b"1 POS\r1 EP\r", b"1 POS\r1 EP\r", b"1 HO 0\r", b"1 POS\r1 EP\r",
        b"1 SM 1000\r1 ANO 0\r1 V 10000\r1 EN\r", b"1 ST\r",
        b"1 POS\r1 EP\r1 ANO 267\r", b"1 POS\r1 EP\r", b"1 POS\r1 EP\r1 ANO 0\r",
        b"1 ST\r", b"1 ANO 0\r", b"1 DI\r",
    ]
    assert rows["tick"].tolist() == [0, 1, 2]
    assert rows["counts1"].tolist() == [0, 3, 6]
    base = 1000 + FakePort.EP_OFFSET - 3  # disk 2 trails by one step, from its own start count
    assert rows["counts2"].tolist() == [base, base + 3, base + 6]
    assert not rows["late"].any()
    assert rows["t_send"].tolist() == pytest.approx([0, DT, 2 * DT])


def test_a_negative_torque_reverses_the_velocity_command_once():
    port = FakePort(step=0)
    trial(port, [-100, -100, 50], settings())
    sent = lines(port)
    assert sent.count(b"1 V -10000") == 1 and sent.count(b"1 V 10000") == 2  # at enable, and back at 50
    assert b"1 ANO 100" in sent and b"1 ANO 50" in sent


def test_torque_maps_to_current_limit_units_and_back():
    s = settings(kt=0.05, units_per_amp=1000)
    assert current_units([0.6, -0.1, 0.0], s).tolist() == [12000, -2000, 0]
    assert units_torque([12000], s)[0] == pytest.approx(0.6)
    with pytest.raises(Rest2restError, match="max_current"):
        torque_plan([1.5], 3, settings(kt=0.05, max_current=20))
    assert torque_plan([0.3], 3, s).tolist() == [6000, 0, 0]


@pytest.mark.parametrize("fault, reason", [
    (lambda tick, cmd, reply: b"" if tick == 1 else reply, "tick 1: no reply to position, external_position, status"),
    (lambda tick, cmd, reply: b"" if (tick, cmd) == (1, "POS") else reply, "tick 1: short reply .* 30 of 47 bytes"),
    (lambda tick, cmd, reply: b"\r\n0001 0000ZZZZ\r\n" if (tick, cmd) == (1, "POS") else reply, "not hexadecimal"),
    (lambda tick, cmd, reply: b"\x00\xff garbage \x00\x00\x00\x00\x00\x00" if (tick, cmd) == (1, "EP") else reply, "garbled"),
    (lambda tick, cmd, reply: reply[:7] if (tick, cmd) == (2, "EP") else reply, "short reply to position"),
    (lambda tick, cmd, reply: reply_bytes("position", 4000) if (tick, cmd) == (1, "POS") else reply, "encoder 1 jumped"),
    (lambda tick, cmd, reply: reply_bytes("status", STATUS_ESTOP) if (tick, cmd) == (2, "ST") else reply, "tick 2: e-stop"),
])
def test_a_fault_disables_the_motor_at_once_and_keeps_the_rows(fault, reason):
    port = FakePort(fault=fault)
    with pytest.raises(RigFault, match=reason) as info:
        trial(port, [200] * 6, settings(status_every=1))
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
        trial(port, [200] * 6, settings(status_every=0))
    assert info.value.tick == 6 and len(info.value.rows) == 6 and not port.enabled


def test_ctrl_c_mid_trial_disables_the_motor_and_is_a_recorded_fault():
    port, clock = FakePort(), FakeClock()

    def sleep(seconds):
        if port.ticks == 3:
            raise KeyboardInterrupt
        clock.sleep(seconds)

    with pytest.raises(RigFault, match="interrupted by the operator") as info:
        run_trial(Link(port), np.full(6, 100), DT, settings(), clock=clock, sleep=sleep)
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
    home(Link(port), settings(home_current=1.5), sleep=clock.sleep, clock=clock)
    assert port.sent == [b"1 SM 1000\r1 ANO 1500\r1 LA 0\r1 EN\r1 M\r"] + [b"1 ST\r1 POS\r"] * 3 + [OFF]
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
        run_trial(Link(port), np.full(6, 100), DT, settings(), clock=clock, sleep=clock.sleep)
    assert not info.value.disabled  # the disable command could not go out either


def test_too_many_late_ticks_end_the_trial():
    port = FakePort()
    clock = FakeClock()
    sleep = clock.sleep

    def slow_sleep(seconds):  # every wait overshoots by 2 ms: 40 % of dt, beyond the 20 % tolerance
        sleep(seconds + 0.002)

    with pytest.raises(RigFault, match="4 late ticks, more than max_late_ticks = 3"):
        run_trial(Link(port), np.full(10, 100), DT, settings(), clock=clock, sleep=slow_sleep)
    assert not port.enabled


def test_safety_checks_refuse_an_e_stop_and_a_moving_rig():
    with pytest.raises(RigFault, match="e-stop is active"):
        trial(FakePort(status=STATUS_ESTOP), [100])
    class Moving(FakePort):
        def _pos(self):
            self.ticks += 1
            return 10 * self.ticks

    with pytest.raises(RigFault, match="not at rest: disk 1 moved"):
        trial(Moving(), [100])


def test_the_budget_refuses_a_slow_link_and_says_what_would_work():
    check_budget(settings(baud=115200), DT)
    with pytest.raises(Rest2restError, match=r"7\.04 ms at 57600 baud.*115200 baud or dt >= 7\.83 ms"):
        check_budget(settings(baud=57600), DT)
    with pytest.raises(Rest2restError, match="230400 baud or status_every: 0"):
        check_budget(settings(baud=115200, status_every=10), DT)


def test_budget_fixes_also_meet_the_timeout():
    with pytest.raises(Rest2restError, match=r"at 9600 baud.*would work: 115200 baud or dt >= 46.41 ms with "
                       r"timeout >= 41.77 ms$"):  # a longer dt alone would leave the 10 ms timeout too short
        check_budget(settings(baud=9600), DT)
    with pytest.raises(Rest2restError, match="timeout: 10 ms is shorter than a tick's exchange, 41.77 ms"):
        check_budget(settings(baud=9600), 0.0465)


def test_tick_time_is_the_critical_path_of_the_replies():
    # One query at 10 bits per byte: 6 bytes out, latency, 17 bytes back; commands sent meanwhile.
    byte = 10 / 115200
    assert tick_time(115200, ["position"], 0, 1e-4) == pytest.approx(6 * byte + 1e-4 + 17 * byte)
    assert tick_time(115200, ["position"], 100, 0) == pytest.approx(106 * byte)


def test_config_defaults_are_the_package_defaults():
    config = yaml.safe_load((Path(__file__).resolve().parents[1] / "config/config.yaml").read_text())
    rig = config["trials"]["rig"]
    assert RigSettings.from_config(rig, config["identification"]["counts_per_rev"]) == RigSettings(port=rig["port"])


def test_settings_from_cli_pairs_are_typed_and_checked():
    s = RigSettings.from_pairs(["port=/dev/ttyS0", "baud=57600", "kt=0.05", "between=home"])
    assert (s.port, s.baud, s.kt, s.between) == ("/dev/ttyS0", 57600, 0.05, "home")
    for bad, message in ((["baud=57600"], "port=URL is required"), (["port=x", "baud=fast"], "baud: expected int"),
                         (["port=x", "colour=red"], "KEY one of"), (["port=x", "between=later"], "between: must be one of"),
                         (["port=x", "home_current=30"], "home_current: 30 A is above max_current = 20 A")):
        with pytest.raises(Rest2restError, match=message):
            RigSettings.from_pairs(bad)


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

    def __call__(self, url, s):
        port = FakePort(step=1, fault=self.faults.get(len(self.ports)))
        self.ports.append(port)
        return port


def run(profile, plant_yaml, tmp_path, opener, count=3, settle=0.1):
    return run_rig_trials(plant_yaml, profile, settle, count, batch_settings(), tmp_path / "out.parquet", tmp_path / "raw",
                          progress=open("/dev/null", "w"), opener=opener)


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
    assert sorted(p.name for p in journal.iterdir()) == ["trial_000.csv", "trial_000.parquet", "trial_001.failed-1.parquet"]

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


def test_the_operator_is_asked_before_every_trial_but_the_first_and_before_a_retry(profile, plant_yaml, tmp_path):
    asked = []

    def fail_first(tick, cmd, reply):
        return b"" if (tick, cmd) == (1, "POS") and not asked else reply

    opener = Opener({0: fail_first})
    s = batch_settings(between="prompt")
    out, raw = tmp_path / "out.parquet", tmp_path / "raw"
    with pytest.raises(Rest2restError, match="trial 1 of 3 failed"):
        run_rig_trials(plant_yaml, profile, 0.1, 3, s, out, raw, progress=open("/dev/null", "w"), opener=opener,
                       prompt=lambda i, n: asked.append((i, n)))
    assert asked == []  # the first trial starts where the operator set the rig up
    run_rig_trials(plant_yaml, profile, 0.1, 3, s, out, raw, progress=open("/dev/null", "w"), opener=opener,
                   prompt=lambda i, n: asked.append((i, n)))
    assert asked == [(0, 3), (1, 3), (2, 3)]  # trial 0 again: the failed attempt left the rig off its start


def test_ctrl_c_between_trials_is_a_one_line_error_and_the_motor_is_off(profile, plant_yaml, tmp_path):
    def interrupt(i, n):
        raise KeyboardInterrupt

    opener = Opener()
    with pytest.raises(Rest2restError, match=r"^rig: interrupted at trial 2 of 3, which is not kept; 1 finished"):
        run_rig_trials(plant_yaml, profile, 0.1, 3, batch_settings(between="prompt"), tmp_path / "out.parquet",
                       tmp_path / "raw", progress=open("/dev/null", "w"), opener=opener, prompt=interrupt)
    assert opener.ports[0].sent[-1] == OFF and opener.ports[0].closed


@pytest.mark.parametrize("settle", [-1.0, float("inf"), float("nan")])
def test_a_bad_settle_window_is_refused(profile, plant_yaml, tmp_path, settle):
    with pytest.raises(Rest2restError, match="settle: must be a number of seconds in"):
        run(profile, plant_yaml, tmp_path, Opener(), settle=settle)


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
