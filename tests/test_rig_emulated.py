"""The rig backend end to end: the driver through a real pty and pyserial to the emulated rig.

The same code that would talk to the hardware, in real time at dt = 5 ms: a batch that matches
the sim backend count for count (encoders through the controller or from the separate counter),
every fault the emulator injects (motor off at once, the failed trial recorded, the batch resumed),
the link probe against a modelled 19200 baud line, the watchdog (SIGKILL of the loop, then of the
top `rest2rest trials` process: the motor off within 100 ms each time), trials with corrections
(landing as the sim backend's; a failed or late solve and a SIGKILL mid-correction), the
`rig-emulator` command and the Snakemake rig rule (the timing benchmark: test_bench.py).
"""

import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from rest2rest import artefacts
from rest2rest.cli import main
from rest2rest.errors import Rest2restError
from rest2rest.plant_io import load_plant
from rest2rest.trials import moves
from rest2rest.trials.batch import TRIAL_COLUMNS
from rest2rest.trials.correction import SOLVE_BUDGET, Correction
from rest2rest.trials.emulator import FIRMWARE, PRIORITY, Emulator, parse_fault, serve_pty, serve_tcp
from rest2rest.trials.protocol import LOCKSTEP_MARK, CurrentMap
from rest2rest.trials.rig import Link, RigSettings, check_budget, measured_settings, open_port, probe_link, run_rig_trials
from rest2rest.trials.sim import run_trials
from rest2rest.trials.spread import Spread

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DT = 0.005
SETTLE = 0.2  # s: short, to keep the real-time trials short (the statistics are not run on these)
KT = 0.0375
# The test design needs 16 A at this kt, beyond the EPICS table (0.1 .. 2.3 A): a fine linear table
# (1 mA a code) for the emulated rig, the same on both sides, as the issue asks of a calibration.
FINE = CurrentMap(amps=(0.001, 20.0), codes=(2049.0, 22048.0), zero=2048)
TORQUE = {"kt": KT, "ano_amps": FINE.amps, "ano_codes": FINE.codes, "ano_zero": FINE.zero, "max_current": 20.0}
FAST = {"baud": 921600, "reply_latency": 1e-4}  # the pty has no rate; the budget as for a fast line
EMULATOR_PRIORITY = PRIORITY  # the emulator stands in for hardware: SCHED_FIFO where permitted


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("rig")
    plant = root / "plant.yaml"
    plant.write_text(yaml.safe_dump({"J1": 0.00214, "J2": 0.01129, "k": 1.585, "fc": 0.119, "fs": 0.25, "beta": 0.001}))
    design = root / "robust.parquet"
    assert main(["design", "--plant", str(plant), "--variant", "robust", "--dt", str(DT), "--umax", "0.6",
                 "--xf", "1", "--out", str(design)]) == 0
    return plant, design


def emulator(plant, count=2, faults=(), spread=Spread(), **kw):
    return Emulator(load_plant(plant), spread, count=count, seed=2010, dt=DT, kt=KT, current_map=FINE,
                    faults=[parse_fault(f) for f in faults], **kw)


def _serve_as_hardware(emu, server, **kw):
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(EMULATOR_PRIORITY))  # this thread only
    except OSError:
        pass
    server(emu, **kw)


@contextmanager
def _this_thread_as_hardware():
    """The calling thread at the emulator's real-time priority while the emulator serves: it shares
    the GIL with the emulator's thread, and a load that preempted it while it held the GIL would
    stall the emulator for a scheduler slice (priority inversion), long enough for a counter query
    to overtake the previous tick's torque command."""
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(EMULATOR_PRIORITY))
    except OSError:
        before = None
    try:
        yield
    finally:
        if before is not None:
            os.sched_setscheduler(0, *before)


@contextmanager
def served(emu, counter=False, server=serve_pty, **kw):
    """The emulator on a real pty (and its counter on a second one) in a thread; yields the device
    path, or both paths with counter.  server=serve_tcp (with host, port) serves it on TCP."""
    announced, stop = [], threading.Event()
    switch = sys.getswitchinterval()
    sys.setswitchinterval(2e-4)  # the test's threads share the GIL: hand it over within a tick
    thread = threading.Thread(target=_serve_as_hardware, args=(emu, server),
                              kwargs={"announce": announced.append, "stop": stop, "counter": counter, **kw})
    with _this_thread_as_hardware():
        thread.start()
        try:
            while len(announced) < 1 + counter and thread.is_alive():
                thread.join(0.01)
            paths = [line.rsplit(" ", 1)[1] for line in announced]
            yield paths if counter else paths[0]
        finally:
            stop.set()
            thread.join(5)
            sys.setswitchinterval(switch)


def wait_until(condition, timeout=2.0):
    """Wait for another thread to reach `condition` (a synchronisation, not a timing check)."""
    end = time.monotonic() + timeout
    while not condition() and time.monotonic() < end:
        time.sleep(0.001)
    assert condition()


# A test machine is no real-time PC: now and then it stalls for 50 ms or more and a burst of ticks
# goes late.  Tests of anything but lateness take no late-tick limit and a wide reply timeout.
NO_LATE_LIMIT = 10**6


def settings(port, **kw):
    """Every tick reads the status word (the pty has no baud limit); timeouts and late-tick limits
    a busy test machine cannot trip unless the emulator faults."""
    kw = {"between": "none", "timeout": 1.0, "late_tolerance": 0.5, "max_late_ticks": NO_LATE_LIMIT, "status_every": 1,
          **FAST, **TORQUE, **kw}
    return RigSettings(port=port, **kw)


def rig_pairs(port, **kw):
    """The same settings as `rest2rest trials --rig` pairs."""
    return settings(port, status_every=0, **kw).as_pairs()


def batch(files, tmp_path, port, count=2, **kw):
    plant, design = files
    return run_rig_trials(plant, design, SETTLE, count, settings(port, **kw), tmp_path / "rig.parquet",
                          tmp_path / "raw", progress=open(os.devnull, "w"))


# --------------------------------------------------------------------------- timing tests and the load they need
# A lock-step emulator says so in its FV reply, and the driver then records latency and late ticks
# without failing on them: every test but the timing tests below runs on any load.  A timing test
# needs link round trips of at most TIMING_P99_MS at the 99th percentile where its timing is
# measured, and is skipped, saying what the machine gave, when a probe shows it cannot have them.
TIMING_P99_MS = 2.0


def _needs(p99_ms: float, where: str) -> None:
    if p99_ms > TIMING_P99_MS:
        pytest.skip(f"a timing test: it needs pty round trips of p99 <= {TIMING_P99_MS} ms {where}; "
                    f"this machine gave {p99_ms:.2f} ms under its current load")


@pytest.fixture(scope="module")
def loop_timing(files, tmp_path_factory):
    """The real-time loop's own probe (SCHED_FIFO child, where permitted) in a one-trial batch."""
    tmp = tmp_path_factory.mktemp("timing")
    with served(emulator(files[0], count=1)) as port:
        batch(files, tmp, port, count=1)
    return artefacts.read(tmp / "rig.parquet", "trials").meta["link_probe"]["controller"]["p99_ms"]


@pytest.fixture
def real_time_loop(loop_timing):
    _needs(loop_timing, "in the trial loop")


@pytest.fixture
def real_time_test_thread(files):
    """A probe from the test's own thread (no SCHED_FIFO), as the link-probe tests make it."""
    with served(emulator(files[0])) as port:
        s = settings(port, probe_rounds=100)
        serial_port = open_port(port, s.baud, s.timeout)
        try:
            p99 = probe_link(Link(serial_port, s.node, s.zero_code), s)["controller"]["p99_ms"]
        finally:
            serial_port.close()
    _needs(p99, "in the test's thread")


def test_a_lockstep_controller_has_its_slow_link_and_late_ticks_recorded_not_failed(files, tmp_path):
    """10 ms a reply at dt = 5 ms: every tick is late and the probe refuses the link, which on a
    controller that does not say lock-step ends the batch before EN (the test below).  Said lock-step,
    the batch runs with max_late_ticks = 0, and the artefact records the probe's refusal and the late ticks."""
    emu = emulator(files[0], reply_delay=0.01)
    with served(emu) as port:
        frame = run_rig_trials(files[0], files[1], SETTLE, 2, settings(port, max_late_ticks=0, probe_rounds=10),
                               tmp_path / "rig.parquet", tmp_path / "raw", progress=(tmp_path / "err").open("w"))
    art = artefacts.read(tmp_path / "rig.parquet", "trials")
    probe = art.meta["link_probe"]
    assert probe["lockstep"] is True and probe["firmware"] == emu.firmware
    assert "a tick needs" in probe["budget"]["refused"]
    assert [row["lockstep"] for row in art.meta["trial_table"]] == [True, True]
    assert frame["late"].mean() > 0.9 and all(row["late_ticks"] > 0 for row in art.meta["trial_table"])
    err = (tmp_path / "err").read_text()
    assert "lock-step clock (its FV reply says so): link latency and late ticks are recorded, not enforced" in err
    assert "(lock-step clock: not enforced)" in err


def test_a_lockstep_rig_batch_matches_the_sim_backend_count_for_count(files, tmp_path):
    plant, design = files
    spread = replace(Spread(), clock_scale=0.0, clock_jitter=0.0)  # the emulator's lock-step clock is exact
    with served(emulator(plant, spread=spread)) as port:
        rig = batch(files, tmp_path, port)
    sim = run_trials(plant, design, SETTLE, spread, 2, 2010, tmp_path / "sim.parquet")
    assert list(rig.columns) == [*TRIAL_COLUMNS, "t_send", "t_reply", "late"]
    assert rig[list(TRIAL_COLUMNS)].dtypes.drop("mode").equals(sim.dtypes.drop("mode"))
    assert len(rig) == len(sim) and (rig["t"] == sim["t"]).all()
    assert np.abs(rig["u"] - sim["u"]).max() <= KT * 1e-3 / 2 + 1e-12  # the integer ANO code's rounding (1 mA)
    step = 2 * np.pi / 8192
    counts = np.abs(rig[["th1", "th2"]].to_numpy() - sim[["th1", "th2"]].to_numpy()) / step
    first = (rig["trial"] == 0).to_numpy()
    assert np.mean(counts[first] > 0.5) < 0.01  # trial 0 starts on the count grid: only torque rounding flips a count
    assert counts.max() <= 1 + 1e-9  # trial 1 starts where trial 0 stopped, off the grid
    art = artefacts.read(tmp_path / "rig.parquet", "trials")
    assert art.meta["failures"] == [] and art.provenance["inputs"]["profile"] == artefacts.file_hash(design)
    assert (rig["t_send"] >= rig["t"] - 1e-6).all()  # paced by absolute deadlines: never sent early
    assert (rig["t_reply"] >= rig["t_send"]).all() and rig["t_true"].equals(rig["t_send"])
    probe, rt = art.meta["link_probe"], art.meta["realtime"]
    assert probe["firmware"] == f"{FIRMWARE} {LOCKSTEP_MARK}" and probe["lockstep"] is True
    assert probe["sample_period_us"] == 500 and probe["controller"]["round_trips"] == 300
    assert probe["budget"]["controller_ms"] <= probe["budget"]["limit_ms"]
    assert rt["watchdog"] is True and isinstance(rt["sched_fifo"], bool) and isinstance(rt["mlock"], bool)
    assert rt["sched_fifo"] == (rt["priority"] == 50) and [r["sched_fifo"] for r in art.meta["trial_table"]] == [rt["sched_fifo"]] * 2


def test_with_the_encoder_counter_the_batch_is_the_same_and_the_controller_carries_only_torque(files, tmp_path):
    plant, design = files
    spread = replace(Spread(), clock_scale=0.0, clock_jitter=0.0)
    emu = emulator(plant, spread=spread, encoders="counter")
    with served(emu, counter=True) as (port, counter_port):
        rig = batch(files, tmp_path, port, encoder_source="counter", counter_port=counter_port, counter_baud=921600,
                    status_every=0)
    sim = run_trials(plant, design, SETTLE, spread, 2, 2010, tmp_path / "sim.parquet")
    counts = np.abs(rig[["th1", "th2"]].to_numpy() - sim[["th1", "th2"]].to_numpy()) / (2 * np.pi / 8192)
    assert counts.max() <= 1 + 1e-9
    streaming = [line for _, trial, tick, line in emu.transcript if tick >= 0]
    assert streaming and not any(line.endswith(("POS", "EP")) for line in streaming)  # no encoder query per tick
    assert len(emu.counter_log) >= len(rig) and artefacts.read(tmp_path / "rig.parquet").meta["link_probe"]["counter"]


FAULTS = {  # emulator fault at trial 1, tick 40 -> the reason the driver records
    "drop": ("drop@1:40", "tick 40: short reply to position, external_position, status: 13 of 47 bytes"),
    "garbage": ("garbage@1:40", "tick 40: POS: garbled reply"),
    "short": ("short@1:40", "tick 40: short reply to position, external_position, status: 38 of 47 bytes"),
    # 150 ms: about 30 ticks go out more than dt late, far beyond what a stall of the machine gives
    "delay": ("delay@1:40=0.15", "26 late ticks, more than max_late_ticks = 25"),
    "estop": ("estop@1:40", "tick 40: e-stop"),
    "error": ("error@1:40", "tick 40: error bit (status 0x0014)"),
    "limit": ("limit@1:40", "tick 40: limit switch (0x2000) (status 0x2004)"),
    "off": ("off@1:40", "tick 40: the drive turned off (status 0x0104)"),  # no fault bit: only "not enabled"
    "glitch": ("glitch@1:40", "tick 40: encoder 2 jumped 10"),  # 1000 counts of glitch and the tick's motion
    "disconnect": ("disconnect@1:40", "tick 40: port failed on read"),
}


@pytest.mark.parametrize("kind", FAULTS)
def test_a_fault_turns_the_motor_off_at_once_records_the_trial_and_the_batch_resumes(files, tmp_path, kind, request):
    fault, reason = FAULTS[kind]
    if kind == "delay":  # late ticks are a fault only on a controller that does not say lock-step
        request.getfixturevalue("real_time_loop")
    emu = emulator(files[0], faults=[fault], clock="realtime" if kind == "delay" else "lockstep")
    limits = {"max_late_ticks": 25, "late_tolerance": 1.0} if kind == "delay" else {}
    with served(emu) as port:
        with pytest.raises(Rest2restError) as info:
            batch(files, tmp_path, port, **limits)
        assert "rig: trial 2 of 2 failed: " in str(info.value) and reason in str(info.value)
        assert "1 finished trial(s) kept" in str(info.value) and "run again to resume" in str(info.value)
        assert not (tmp_path / "rig.parquet").exists()
        if kind != "disconnect":  # the motor is off before the next tick: no tick follows the fault
            def after():
                return [line for _, trial, tick, line in emu.transcript if trial == 1 and tick >= 40]

            wait_until(lambda: "1 DI" in after())  # the emulator's thread may still be reading it
            last_pos = max(i for i, line in enumerate(after()) if line.endswith("POS"))
            assert "1 DI" in after()[last_pos:] and not emu.enabled
            assert after()[-2:] == [f"1 ANO {FINE.zero}", "1 DI"]
        journal = next((tmp_path / "raw" / "robust").iterdir())
        assert {p.name for p in journal.glob("*.parquet")} == {"trial_000.parquet", "trial_001.failed-1.parquet"}
        record = artefacts.read(journal / "trial_001.failed-1.parquet", "rig_trial").meta["failure"]
        if kind != "disconnect":  # no tick after the one that found the fault
            assert emu.tick == record["tick"] and reason in record["reason"]
        if kind != "disconnect":
            frame = batch(files, tmp_path, port, **limits)
    if kind == "disconnect":  # the pty is gone: a new one (the operator reconnects the cable)
        emu = emulator(files[0])
        with served(emu) as port:
            frame = batch(files, tmp_path, port)
    assert emu.trial == (2 if kind != "disconnect" else 0)  # one more EN: only trial 1 was run again
    art = artefacts.read(tmp_path / "rig.parquet", "trials")
    assert sorted(frame["trial"].unique()) == [0, 1]
    assert len(art.meta["failures"]) == 1 and reason in art.meta["failures"][0]["reason"]
    assert art.meta["failures"][0]["trial"] == 1 and art.meta["trial_table"][1]["attempts"] == 2
    assert len(art.meta["runs"]) == 2  # each run probed the link


def test_homing_returns_the_rig_to_the_previous_start_between_trials(files, tmp_path):
    emu = emulator(files[0], count=3)
    with served(emu) as port:
        frame = batch(files, tmp_path, port, count=3, between="home")
    lines = [line for *_, line in emu.transcript]
    assert lines.count("1 LA 0") == 2 and lines.count("1 M") == 2 and lines.count("1 HO 0") == 3
    assert emu.trial == 2  # homing starts no trial of its own
    assert emu.state[0] == pytest.approx(frame.groupby("trial")["th1"].last().iloc[-1], abs=2 * np.pi / 8192)


def test_a_batch_over_tcp_shares_one_connection_between_the_loop_and_its_watchdog(files, tmp_path):
    emu = emulator(files[0])
    with served(emu, server=serve_tcp, host="127.0.0.1", port=0) as port:
        frame = batch(files, tmp_path, port, count=1)
    assert len(frame) > 100 and [line for *_, line in emu.transcript[-2:]] == [f"1 ANO {FINE.zero}", "1 DI"]


# --------------------------------------------------------------------------- the link probe


def test_the_probe_measures_a_modelled_19200_baud_line_and_its_reply_delay(files, real_time_test_thread):
    delay, byte = 0.003, 10 / 19200
    with served(emulator(files[0], baud=19200, reply_delay=delay)) as port:
        s = settings(port, baud=19200, probe_rounds=20)
        serial_port = open_port(port, s.baud, s.timeout)
        try:
            probe = probe_link(Link(serial_port, s.node, s.zero_code), s)
        finally:
            serial_port.close()
    c = probe["controller"]
    assert c["round_trips"] == 60 and probe["firmware"] == f"{FIRMWARE} {LOCKSTEP_MARK}" and probe["sample_period_us"] == 500
    wire = (6 + 17) * byte  # POS out, its reply back
    # the load of this probe's own moment, not only the gate's before it (a neighbour's burst between)
    _needs(c["per_query"]["POS"]["p99_ms"] - (wire + delay) * 1e3, "beyond the modelled line in this probe")
    assert wire + delay - 1e-4 <= c["per_query"]["POS"]["median_ms"] / 1e3 <= wire + delay + 0.005
    assert delay - 1e-4 <= c["latency_p99_ms"] / 1e3 <= delay + 0.02
    with pytest.raises(Rest2restError, match=r"a tick needs .* at 19200 baud \(measured reply latency [\d.]+ ms\)"):
        check_budget(measured_settings(s, probe), DT, measured=True)


def test_a_link_the_probe_finds_too_slow_is_refused_before_the_motor_is_enabled(files, tmp_path):
    """On a controller that does not say lock-step (the emulator's real-time clock), as on the rig.
    A load only lengthens the measured latency: the refusal holds on any machine."""
    emu = emulator(files[0], reply_delay=0.01, clock="realtime")  # 10 ms a reply: the configured 0.1 ms is wrong
    with served(emu) as port:
        with pytest.raises(Rest2restError, match=r"^rig: link probe: trials.rig.baud: a tick needs [\d.]+ ms on the "
                           r"controller link at 921600 baud \(measured reply latency (9|[1-9]\d+)[\d.]* ms\), more than 90% of "
                           r"dt = 5 ms; would work: .*; the motor was not enabled$"):
            batch(files, tmp_path, port, probe_rounds=10)
    assert "1 EN" not in [line for *_, line in emu.transcript] and not emu.enabled


# --------------------------------------------------------------------------- the CLI, the watchdog


def trials_command(files, tmp_path, port, count=1, **kw):
    plant, design = files
    return [str(BIN / "rest2rest"), "trials", "--backend", "rig", "--plant", str(plant), "--profile", str(design),
            "--count", str(count), "--settle", str(SETTLE), "--rig", *rig_pairs(port, **kw), "--journal",
            str(tmp_path / "raw"), "--out", str(tmp_path / "rig.parquet")]


def rig_emulator_command(plant, tmp_path, *args: str) -> subprocess.Popen:
    """`rest2rest rig-emulator` on the shipped config at the tests' dt and ANO table, its stdout piped."""
    config = yaml.safe_load((ROOT / "config/config.yaml").read_text())
    config["design"]["dt"] = DT
    config["trials"]["rig"]["torque"]["ano"] = FINE.as_config()
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(config))
    return subprocess.Popen([str(BIN / "rest2rest"), "rig-emulator", "--config", str(tmp_path / "config.yaml"),
                             "--plant", str(plant), *args], stdout=subprocess.PIPE, text=True)


def test_rig_emulator_command_and_the_trials_command_over_its_pty(files, tmp_path):
    plant, design = files
    server = rig_emulator_command(plant, tmp_path)
    try:
        first = server.stdout.readline()
        assert first.startswith("rig-emulator: serving on /dev/pts/")
        port = first.split()[-1]
        run = subprocess.run(trials_command(files, tmp_path, port), capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        assert re.search(r"rig: link probe: 300 round trips at 921600 baud, median [\d.]+ ms, p99 [\d.]+ ms; "
                         rf"FV '{FIRMWARE} {LOCKSTEP_MARK}', SR 500 us; SCHED_FIFO (on|off)", run.stderr)
        assert re.search(r"rig: trial 1 of 1 done: \d+ late tick\(s\), worst lateness [\d.]+ ms", run.stderr)
        assert artefacts.read(tmp_path / "rig.parquet", "trials").meta["backend"] == "rig"
    finally:
        server.send_signal(signal.SIGTERM)
        assert server.wait(5) == 0


def test_a_tcp_link_that_drops_mid_trial_is_a_fault_of_one_line_not_a_silent_death(files, tmp_path):
    """A write to a closed socket raises SIGPIPE: ignored (Python's default), it is the rig's error
    (motor off, attempt journalled); at SIG_DFL it killed `rest2rest trials` with exit 141 and no line."""
    plant, _ = files
    server = rig_emulator_command(plant, tmp_path, "--tcp", "127.0.0.1:0", "--fault", "disconnect@0:3")
    try:
        port = server.stdout.readline().split()[-1]
        assert port.startswith("socket://")
        run = subprocess.run(trials_command(files, tmp_path, port, count=2), capture_output=True, text=True)
    finally:
        server.send_signal(signal.SIGTERM)
        server.wait(5)
    assert run.returncode == 2 and "Traceback" not in run.stderr, (run.returncode, run.stderr[-2000:])
    assert re.search(r"trial 1 of 2 failed: tick 3: .*socket disconnected", run.stderr.strip().splitlines()[-1])
    assert not (tmp_path / "rig.parquet").exists()
    journal = next((tmp_path / "raw" / "robust").iterdir())
    assert sorted(p.name for p in journal.glob("trial_*")) == ["trial_000.failed-1.parquet"]


@pytest.mark.parametrize("args, message", [
    (["port=/dev/nonexistent-rig", *[f"{k}={v}" for k, v in FAST.items()], "kt=0.3"],
     "trials.rig.port: cannot open '/dev/nonexistent-rig'"),
    (["port=x", "baud=9600", "kt=0.3"], "trials.rig.baud: a tick needs"),
    (["port=x", *[f"{k}={v}" for k, v in FAST.items()]], "needs 16 A at kt = 0.0375 N m/A; the ANO table"),
    (["between=none"], "--rig: port=URL is required"),
    (["port=x", "kt=0.3", "kt=0.5"], "--rig: kt given twice"),
])
def test_bad_rig_settings_are_one_line_errors_and_no_artefact(files, tmp_path, capsys, args, message):
    plant, design = files
    code = main(["trials", "--backend", "rig", "--plant", str(plant), "--profile", str(design), "--count", "1",
                 "--journal", str(tmp_path / "raw"), "--out", str(tmp_path / "rig.parquet"), "--rig", *args])
    err = capsys.readouterr().err
    assert code != 0 and message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "rig.parquet").exists()


def test_sigterm_mid_trial_turns_the_motor_off_and_records_the_attempt(files, tmp_path):
    emu = emulator(files[0])
    with served(emu) as port:
        run = subprocess.Popen(trials_command(files, tmp_path, port, count=2), stderr=subprocess.PIPE, text=True)
        wait_until(lambda: emu.tick >= 30, timeout=60)  # the first trial is streaming
        run.send_signal(signal.SIGTERM)
        err = run.communicate(timeout=30)[1]
        wait_until(lambda: not emu.enabled)
    assert run.returncode != 0 and "Traceback" not in err
    assert err.strip().splitlines()[-1].endswith("interrupted by the operator; motor disabled; 0 finished trial(s) "
                                                 f"kept in {next((tmp_path / 'raw' / 'robust').iterdir())}, "
                                                 "run again to resume")
    assert emu.transcript[-1][3] == "1 DI" and not (tmp_path / "rig.parquet").exists()
    journal = next((tmp_path / "raw" / "robust").iterdir())
    assert sorted(p.name for p in journal.glob("trial_*")) == ["trial_000.failed-1.parquet"]


def test_the_drive_turning_off_unseen_until_the_trial_ends_fails_the_trial_in_one_line(files, tmp_path):
    emu = emulator(files[0], faults=["off@0:40"])
    with served(emu) as port:  # `trials --rig` reads the status only before and after each trial (status_every 0)
        run = subprocess.run(trials_command(files, tmp_path, port), capture_output=True, text=True, timeout=120)
        wait_until(lambda: emu.transcript[-1][3] == "1 DI")
    journal = next((tmp_path / "raw" / "robust").iterdir())
    ticks = artefacts.read(files[1], "design").meta["N"] + round(SETTLE / DT) + 1  # every tick of the trial ran
    reason = "the drive turned off (status 0x0104) during the trial"
    errors = [line for line in run.stderr.splitlines() if line.startswith("rest2rest")]
    assert run.returncode == 2 and "Traceback" not in run.stderr and errors == [run.stderr.splitlines()[-1]]
    assert errors[0] == (f"rest2rest trials: error: rig: trial 1 of 1 failed: {reason}; motor disabled; 0 finished "
                         f"trial(s) kept in {journal}, run again to resume")
    record = artefacts.read(journal / "trial_000.failed-1.parquet", "rig_trial").meta["failure"]
    assert record == {"trial": 0, "attempt": 1, "tick": ticks, "reason": reason}
    assert [line for *_, line in emu.transcript[-2:]] == [f"1 ANO {FINE.zero}", "1 DI"] and not emu.enabled
    assert not (tmp_path / "rig.parquet").exists() and not (journal / "trial_000.parquet").exists()


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except OSError:
        return False


def _motor_off_after(emu: Emulator, t_kill: float) -> float:
    """Seconds from the kill to the first DI after it, which must follow the zero-current limit; and
    the emulator's last two commands are the zero-current limit and DI."""
    lines = emu.transcript
    first = next(i for i, (t, *_, line) in enumerate(lines) if t >= t_kill and line == "1 DI")
    assert lines[first - 1][3] == f"1 ANO {FINE.zero}"
    assert [line for *_, line in lines[-2:]] == [f"1 ANO {FINE.zero}", "1 DI"] and not emu.enabled
    return lines[first][0] - t_kill


@pytest.mark.parametrize("victim", ["loop", "top"])
def test_sigkill_mid_trial_of_the_loop_or_of_the_top_process_turns_the_motor_off_within_100_ms(files, tmp_path, victim,
                                                                                                 real_time_loop):
    emu = emulator(files[0])
    with served(emu) as port:
        run = subprocess.Popen(trials_command(files, tmp_path, port, count=2), stderr=subprocess.PIPE, text=True)
        wait_until(lambda: emu.tick >= 30, timeout=60)  # the first trial is streaming
        # the emulator counts a tick at its query, the journal names the last tick whose reply came back
        loop, = _children(run.pid)  # the real-time loop is the one child of `rest2rest trials`
        t_kill = time.monotonic()
        os.kill(loop if victim == "loop" else run.pid, signal.SIGKILL)
        wait_until(lambda: any(t >= t_kill and line == "1 DI" for t, *_, line in emu.transcript), timeout=5)
        err = run.communicate(timeout=30)[1]
        wait_until(lambda: not _alive(loop), timeout=30)  # the loop ends too, its watchdog gone
        time.sleep(0.2)  # the last commands are in
        latency = _motor_off_after(emu, t_kill)
    # The emulator's receipt, not the watchdog's write: the pty hands the bytes over in a kernel
    # worker, which at load 9 to 13 took 40 to 270 ms in about half the runs (main and this branch
    # alike), while the watchdog's ANO and DI left 7 to 20 ms after the kill (CLOCK_MONOTONIC).
    assert latency <= 0.1, f"the motor went off {latency * 1e3:.1f} ms after the kill"
    journal = next((tmp_path / "raw" / "robust").iterdir())
    record = artefacts.read(journal / "trial_000.failed-1.parquet", "rig_trial").meta["failure"]
    assert not (tmp_path / "rig.parquet").exists() and not (journal / "trial_000.parquet").exists()
    if victim == "loop":  # the watchdog journals the attempt the loop could not
        assert run.returncode == 2 and record["reason"].startswith("the trial loop died (killed by SIGKILL) after tick")
        assert record["tick"] >= 29
        assert err.strip().splitlines()[-1].endswith(
            "motor disabled by the watchdog (ANO zero, DI); 0 finished trial(s) "
            f"kept in {journal}, run again to resume")
    else:  # the loop noticed its watchdog's death (PR_SET_PDEATHSIG) and journalled the attempt itself
        assert run.returncode == -signal.SIGKILL and record["reason"] == "the watchdog (parent) process died"
        assert len(record) == 4 and record["tick"] >= 29


# --------------------------------------------------------------------------- trials with corrections


def corrected_batch(files, tmp_path, port, moves=1, count=2):
    plant, design = files
    return run_rig_trials(plant, design, SETTLE, count, settings(port), tmp_path / "rig.parquet", tmp_path / "raw",
                          progress=open(os.devnull, "w"), correction=Correction(moves=moves))


def test_a_lockstep_corrected_rig_batch_lands_where_the_sim_backend_does(files, tmp_path):
    plant, design = files
    spread = replace(Spread(), clock_scale=0.0, clock_jitter=0.0)
    with served(emulator(plant, spread=spread)) as port:
        rig = corrected_batch(files, tmp_path, port)
    sim = run_trials(plant, design, SETTLE, spread, 2, 2010, tmp_path / "sim.parquet", Correction(moves=1))
    assert list(rig.columns) == [*TRIAL_COLUMNS, "t_send", "t_reply", "late", "move"]
    assert len(rig) == len(sim) and (rig["t"] == sim["t"]).all() and (rig["move"] == sim["move"]).all()
    step = 2 * np.pi / 8192
    final = rig.groupby("trial")["th1"].last().to_numpy(), sim.groupby("trial")["th1"].last().to_numpy()
    assert np.abs(final[0] - final[1]).max() <= 2 * step + 1e-12  # the landing, within encoder counts
    art, sim_art = artefacts.read(tmp_path / "rig.parquet", "trials"), artefacts.read(tmp_path / "sim.parquet", "trials")
    assert art.meta["correction"] == sim_art.meta["correction"] and art.meta["failures"] == []
    for row, sim_row in zip(art.meta["trial_table"], sim_art.meta["trial_table"]):
        assert row["stopped"] == sim_row["stopped"] == "all 1 correction move(s) made"
        assert [m["N"] for m in row["moves"]] == [m["N"] for m in sim_row["moves"]]
        assert row["moves"][1]["fc"] == pytest.approx(sim_row["moves"][1]["fc"], rel=0.01)
        # a lock-step controller: the solve's wall time is recorded, its budget not enforced
        assert row["moves"][1]["solve_ms"] > 0 and row["moves"][1]["late_solve"] == (row["moves"][1]["solve_ms"] > 50)


def test_a_corrected_rig_batch_with_too_short_a_window_is_refused_before_the_port_opens(files, tmp_path, capsys):
    plant, design = files
    code = main(["trials", "--backend", "rig", "--plant", str(plant), "--profile", str(design), "--count", "1",
                 "--journal", str(tmp_path / "raw"), "--out", str(tmp_path / "rig.parquet"), "--rig",
                 *settings("/dev/nonexistent-rig").as_pairs(), "--correction", "moves=1", "observe=0.05"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "trials.correction.observe: 0.05 s is shorter" in err
    assert not (tmp_path / "rig.parquet").exists() and not (tmp_path / "raw").exists()


def _failing_solve(*args, **kwargs):
    raise RuntimeError("the LP solver broke")


def test_a_solve_that_fails_ends_the_trial_motor_off_and_journalled(files, tmp_path, monkeypatch):
    monkeypatch.setattr(moves, "correction_move", _failing_solve)  # the loop's child is forked: it inherits this
    emu = emulator(files[0])
    with served(emu) as port:
        with pytest.raises(Rest2restError) as info:
            corrected_batch(files, tmp_path, port)
    journal = next((tmp_path / "raw" / "robust").iterdir())
    assert str(info.value) == ("rig: trial 1 of 2 failed: correction move 1: the solve failed: RuntimeError: the LP "
                               f"solver broke; motor disabled; 0 finished trial(s) kept in {journal}, run again to resume")
    failed = artefacts.read(journal / "trial_000.failed-1.parquet", "rig_trial")
    assert failed.meta["failure"]["reason"].startswith("correction move 1: the solve failed")
    assert len(failed.meta["moves"]) == 1 and (failed.frame["move"] == 0).all()  # it failed before move 1
    assert [line for *_, line in emu.transcript[-2:]] == [f"1 ANO {FINE.zero}", "1 DI"] and not emu.enabled
    assert not (tmp_path / "rig.parquet").exists()


def test_a_late_solve_on_a_real_time_controller_ends_the_trial_motor_off_and_journalled(files, tmp_path, monkeypatch):
    real = moves.correction_move

    def late(*args, **kwargs):
        time.sleep(2 * SOLVE_BUDGET)  # late on any machine
        return real(*args, **kwargs)

    monkeypatch.setattr(moves, "correction_move", late)
    emu = emulator(files[0], clock="realtime")  # its FV does not say lock-step: the budget is enforced
    with served(emu) as port:
        with pytest.raises(Rest2restError, match=r"^rig: trial 1 of 2 failed: correction move 1: the solve took "
                           r"[\d.]+ ms, more than the 50 ms wait \(trials.correction.wait\); motor disabled"):
            corrected_batch(files, tmp_path, port)
    journal = next((tmp_path / "raw" / "robust").iterdir())
    assert sorted(p.name for p in journal.glob("trial_*")) == ["trial_000.failed-1.parquet"]
    assert [line for *_, line in emu.transcript[-2:]] == [f"1 ANO {FINE.zero}", "1 DI"] and not emu.enabled


def test_sigkill_mid_correction_is_journalled_and_the_rerun_repeats_the_trial_from_its_first_move(files, tmp_path):
    emu = emulator(files[0])
    # the first move (at most the design's N), disk 1 stuck, the window and the solve wait are over
    correcting = artefacts.read(files[1], "design").meta["N"] + round((SETTLE + Correction().observe + Correction().wait) / DT)
    with served(emu) as port:
        command = [*trials_command(files, tmp_path, port), "--correction", "moves=2"]
        run = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
        wait_until(lambda: emu.tick >= correcting + 5, timeout=120)  # a correction move streams
        loop, = _children(run.pid)
        os.kill(loop, signal.SIGKILL)
        err = run.communicate(timeout=60)[1]
        wait_until(lambda: not emu.enabled)
        journal = next((tmp_path / "raw" / "robust").iterdir())
        record = artefacts.read(journal / "trial_000.failed-1.parquet", "rig_trial").meta["failure"]
        assert run.returncode == 2 and record["reason"].startswith("the trial loop died (killed by SIGKILL)")
        assert record["tick"] >= correcting
        assert not (journal / "trial_000.parquet").exists()
        again = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    art = artefacts.read(tmp_path / "rig.parquet", "trials")
    row, = art.meta["trial_table"]
    assert row["attempts"] == 2 and art.meta["correction"]["moves"] == 2 and 1 <= len(row["moves"]) <= 3
    frame = art.frame
    assert frame["move"].iloc[0] == 0 and frame["t"].iloc[0] == 0.0 and (np.diff(frame["move"]) >= 0).all()
    assert frame["move"].max() == len(row["moves"]) - 1 and "Traceback" not in err


# --------------------------------------------------------------------------- the workflow


# The rig branch (trials_rig -> statistics -> report) as the default run has it; the rest of the DAG,
# which the rig backend does not change, as small as the config allows: one trial, no map, a 2 x 2
# corrections grid, 3 robustness points on k, 100 bootstrap resamples.
SMALL_RUN = {"robustness": {"parameters": ["k"], "points": 3, "map": {"variants": ["nonrobust"]}},
             "design": {"plant": "nominal", "variants": ["robust"], "minimax": {"pareto": {"check_points": 2}}},
             "statistics": {"bootstrap": {"samples": 100}}}


def test_the_snakemake_rig_rule_runs_the_corrected_batch_through_the_emulator(files, tmp_path):
    for item in ("Snakefile", "workflow", "config", "profiles", "data"):
        source = ROOT / item
        (shutil.copytree if source.is_dir() else shutil.copy)(source, tmp_path / item)
    emu = emulator(files[0], count=1)
    with served(emu) as port:
        override = {**SMALL_RUN,
                    "trials": {"backend": "rig", "count": 1, "settle": 0.6, "correction": {"moves": 1},
                               "rig": {"port": port, "between": "none", "timeout": 0.3, "late_tolerance": 0.5,
                                       "max_late_ticks": NO_LATE_LIMIT, **FAST,
                                       "torque": {"ano": FINE.as_config(), "max_current": 20.0}}}}
        (tmp_path / "rig.yaml").write_text(yaml.safe_dump(override))
        command = [str(BIN / "snakemake"), "--configfile", "config/config.yaml", "rig.yaml", "--cores", "2"]
        env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}
        run = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True)
        assert run.returncode == 0, run.stderr[-3000:]
        assert "localrule trials_rig:" in run.stderr
        again = subprocess.run([*command, "--dry-run"], cwd=tmp_path, env=env, capture_output=True, text=True)
        assert "Nothing to be done" in again.stdout + again.stderr
    art = artefacts.read(tmp_path / "results/trials/rig/robust.parquet", "trials")
    assert art.meta["count"] == 1 and art.meta["backend"] == "rig" and art.meta["link_probe"]["firmware"] == emu.firmware
    assert art.meta["correction"]["moves"] == 1 and art.meta["correction"] == asdict(Correction(moves=1))
    assert all(1 <= len(row["moves"]) <= 2 and row["stopped"] for row in art.meta["trial_table"])
    assert art.frame["move"].max() <= 1
    assert len(list((tmp_path / "results/trials/rig/raw/robust").glob("*/trial_*.csv"))) == 1
    log = (tmp_path / "logs/trials/rig/robust.log").read_text()
    assert "rig: trial 1 of 1 done" in log and "rig: link probe: 300 round trips" in log
    assert artefacts.read(tmp_path / "results/stats/robust/trials.parquet", "trial_stats").frame.shape[0] == 1
    page = (tmp_path / "reports/index.html").read_text()
    assert "Rig batches: ticks sent late" in page and "Failed attempts:" not in page
    assert "Rig links, measured before the batch" in page and FIRMWARE in page and "not enforced (lock-step clock)" in page


def test_the_shipped_config_refuses_the_rig_backend_with_what_it_needs(tmp_path):
    for item in ("Snakefile", "workflow", "config", "profiles", "data"):
        source = ROOT / item
        (shutil.copytree if source.is_dir() else shutil.copy)(source, tmp_path / item)
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump({"trials": {"backend": "rig"}}))
    run = subprocess.run([str(BIN / "snakemake"), "--configfile", "config/config.yaml", "rig.yaml", "--cores", "1",
                          "--dry-run"], cwd=tmp_path, capture_output=True, text=True)
    assert run.returncode != 0
    assert ("rest2rest: config: trials.rig.torque: design.umax = 0.6 N m needs 16 A at kt = 0.0375 N m/A; the ANO table "
            "(trials.rig.torque.ano) covers 0.1 .. 2.3 A only") in run.stderr
