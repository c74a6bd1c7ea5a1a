"""The rig backend end to end: the driver through a real pty and pyserial to the emulated rig.

The same code that would talk to the hardware, in real time at dt = 5 ms: a batch that matches
the sim backend count for count, every fault the emulator injects (motor off at once, the failed
trial recorded, the batch resumed), the `rig-emulator` command, and the Snakemake rig rule.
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
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from rest2rest import artefacts
from rest2rest.cli import main
from rest2rest.plant_io import load_plant
from rest2rest.trials.emulator import Emulator, parse_fault, serve_pty
from rest2rest.errors import Rest2restError
from rest2rest.trials.batch import TRIAL_COLUMNS
from rest2rest.trials.rig import RigSettings, run_rig_trials
from rest2rest.trials.sim import run_trials
from rest2rest.trials.spread import Spread

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DT = 0.005
SETTLE = 0.2  # s: short, to keep the real-time trials short (the statistics are not run on these)
KT, UPA = 0.0375, 1000.0


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("rig")
    plant = root / "plant.yaml"
    plant.write_text(yaml.safe_dump({"J1": 0.00214, "J2": 0.01129, "k": 1.585, "fc": 0.119, "fs": 0.25, "beta": 0.001}))
    design = root / "robust.parquet"
    assert main(["design", "--plant", str(plant), "--variant", "robust", "--dt", str(DT), "--umax", "0.6",
                 "--xf", "1", "--out", str(design)]) == 0
    return plant, design


def emulator(plant, count=2, faults=(), spread=Spread()):
    return Emulator(load_plant(plant), spread, count=count, seed=2010, dt=DT, kt=KT, units_per_amp=UPA,
                    faults=[parse_fault(f) for f in faults])


@contextmanager
def served(emu):
    """The emulator on a real pty in a thread; yields the device path."""
    announced, stop = [], threading.Event()
    switch = sys.getswitchinterval()
    sys.setswitchinterval(2e-4)  # driver and emulator share this process's GIL: hand it over within a tick
    thread = threading.Thread(target=serve_pty, args=(emu,), kwargs={"announce": announced.append, "stop": stop})
    thread.start()
    try:
        while not announced and thread.is_alive():
            thread.join(0.01)
        yield announced[0].rsplit(" ", 1)[1]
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
    kw = {"between": "none", "timeout": 0.3, "late_tolerance": 0.5, "max_late_ticks": NO_LATE_LIMIT, **kw}
    return RigSettings(port=port, baud=921600, status_every=1, kt=KT, units_per_amp=UPA, **kw)


def batch(files, tmp_path, port, count=2, **kw):
    plant, design = files
    return run_rig_trials(plant, design, SETTLE, count, settings(port, **kw), tmp_path / "rig.parquet",
                          tmp_path / "raw", progress=open(os.devnull, "w"))


def test_a_lockstep_rig_batch_matches_the_sim_backend_count_for_count(files, tmp_path):
    plant, design = files
    spread = replace(Spread(), clock_scale=0.0, clock_jitter=0.0)  # the emulator's lock-step clock is exact
    with served(emulator(plant, spread=spread)) as port:
        rig = batch(files, tmp_path, port)
    sim = run_trials(plant, design, SETTLE, spread, 2, 2010, tmp_path / "sim.parquet")
    assert list(rig.columns) == [*TRIAL_COLUMNS, "t_send", "t_reply", "late"]
    assert rig[list(TRIAL_COLUMNS)].dtypes.drop("mode").equals(sim.dtypes.drop("mode"))
    assert len(rig) == len(sim) and (rig["t"] == sim["t"]).all()
    assert np.abs(rig["u"] - sim["u"]).max() <= KT / UPA / 2  # the integer current limit's rounding
    step = 2 * np.pi / 8192
    counts = np.abs(rig[["th1", "th2"]].to_numpy() - sim[["th1", "th2"]].to_numpy()) / step
    first = (rig["trial"] == 0).to_numpy()
    assert np.mean(counts[first] > 0.5) < 0.01  # trial 0 starts on the count grid: only torque rounding flips a count
    assert counts.max() <= 1 + 1e-9  # trial 1 starts where trial 0 stopped, off the grid
    art = artefacts.read(tmp_path / "rig.parquet", "trials")
    assert art.meta["failures"] == [] and art.provenance["inputs"]["profile"] == artefacts.file_hash(design)
    assert (rig["t_send"] >= rig["t"] - 1e-6).all()  # paced by absolute deadlines: never sent early
    assert (rig["t_reply"] >= rig["t_send"]).all() and rig["t_true"].equals(rig["t_send"])


FAULTS = {  # emulator fault at trial 1, tick 40 -> the reason the driver records
    "drop": ("drop@1:40", "tick 40: short reply to position, external_position, status: 13 of 47 bytes"),
    "garbage": ("garbage@1:40", "tick 40: POS: garbled reply"),
    "short": ("short@1:40", "tick 40: short reply to position, external_position, status: 38 of 47 bytes"),
    # 150 ms: about 30 ticks go out more than dt late, far beyond what a stall of the machine gives
    "delay": ("delay@1:40=0.15", "26 late ticks, more than max_late_ticks = 25"),
    "estop": ("estop@1:40", "tick 40: e-stop"),
    "glitch": ("glitch@1:40", "tick 40: encoder 2 jumped 10"),  # 1000 counts of glitch and the tick's motion
    "disconnect": ("disconnect@1:40", "tick 40: port failed on read"),
}


@pytest.mark.parametrize("kind", FAULTS)
def test_a_fault_turns_the_motor_off_at_once_records_the_trial_and_the_batch_resumes(files, tmp_path, kind):
    fault, reason = FAULTS[kind]
    emu = emulator(files[0], faults=[fault])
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


def test_homing_returns_the_rig_to_the_previous_start_between_trials(files, tmp_path):
    emu = emulator(files[0], count=3)
    with served(emu) as port:
        frame = batch(files, tmp_path, port, count=3, between="home")
    lines = [line for *_, line in emu.transcript]
    assert lines.count("1 LA 0") == 2 and lines.count("1 M") == 2 and lines.count("1 HO 0") == 3
    assert emu.trial == 2  # homing starts no trial of its own
    assert emu.state[0] == pytest.approx(frame.groupby("trial")["th1"].last().iloc[-1], abs=2 * np.pi / 8192)


def test_rig_emulator_command_and_the_trials_command_over_its_pty(files, tmp_path):
    plant, design = files
    config = yaml.safe_load((ROOT / "config/config.yaml").read_text())
    config["design"]["dt"] = DT
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(config))
    server = subprocess.Popen([str(BIN / "rest2rest"), "rig-emulator", "--config", str(tmp_path / "config.yaml"),
                               "--plant", str(plant)], stdout=subprocess.PIPE, text=True)
    try:
        first = server.stdout.readline()
        assert first.startswith("rig-emulator: serving on /dev/pts/")
        port = first.split()[-1]
        run = subprocess.run([str(BIN / "rest2rest"), "trials", "--backend", "rig", "--plant", str(plant),
                              "--profile", str(design), "--count", "1", "--settle", str(SETTLE),
                              "--rig", f"port={port}", "between=none", "timeout=0.3", "late_tolerance=0.5",
                              f"max_late_ticks={NO_LATE_LIMIT}", "--journal", str(tmp_path / "raw"),
                              "--out", str(tmp_path / "rig.parquet")], capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        assert re.search(r"rig: trial 1 of 1 done: \d+ late tick\(s\), worst lateness [\d.]+ ms", run.stderr)
        assert artefacts.read(tmp_path / "rig.parquet", "trials").meta["backend"] == "rig"
    finally:
        server.send_signal(signal.SIGTERM)
        assert server.wait(5) == 0


@pytest.mark.parametrize("args, message", [
    (["--rig", "port=/dev/nonexistent-rig"], "trials.rig.port: cannot open '/dev/nonexistent-rig'"),
    (["--rig", "port=x", "baud=9600"], "trials.rig.baud: a tick needs"),
    (["--rig", "between=none"], "--rig: port=URL is required"),
])
def test_bad_rig_settings_are_one_line_errors_and_no_artefact(files, tmp_path, capsys, args, message):
    plant, design = files
    code = main(["trials", "--backend", "rig", "--plant", str(plant), "--profile", str(design), "--count", "1",
                 "--journal", str(tmp_path / "raw"), "--out", str(tmp_path / "rig.parquet"), *args])
    err = capsys.readouterr().err
    assert code != 0 and message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "rig.parquet").exists()


def test_the_snakemake_rig_rule_runs_the_batch_through_the_emulator(files, tmp_path):
    for item in ("Snakefile", "workflow", "config", "profiles", "data"):
        source = ROOT / item
        (shutil.copytree if source.is_dir() else shutil.copy)(source, tmp_path / item)
    emu = emulator(files[0])
    with served(emu) as port:
        override = {"design": {"plant": "nominal", "variants": ["robust"]},
                    "trials": {"backend": "rig", "count": 2, "settle": 0.6, "rig": {"port": port, "between": "none", "timeout": 0.3, "late_tolerance": 0.5,
                                       "max_late_ticks": NO_LATE_LIMIT}}}
        (tmp_path / "rig.yaml").write_text(yaml.safe_dump(override))
        command = [str(BIN / "snakemake"), "--configfile", "config/config.yaml", "rig.yaml", "--cores", "2"]
        env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}
        run = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True)
        assert run.returncode == 0, run.stderr[-3000:]
        assert "localrule trials_rig:" in run.stderr
        again = subprocess.run([*command, "--dry-run"], cwd=tmp_path, env=env, capture_output=True, text=True)
        assert "Nothing to be done" in again.stdout + again.stderr
    art = artefacts.read(tmp_path / "results/trials/rig/robust.parquet", "trials")
    assert art.meta["count"] == 2 and art.meta["backend"] == "rig"
    assert len(list((tmp_path / "results/trials/rig/raw/robust").glob("*/trial_*.csv"))) == 2
    assert "rig: trial 2 of 2 done" in (tmp_path / "logs/trials/rig/robust.log").read_text()
    assert artefacts.read(tmp_path / "results/stats/robust/trials.parquet", "trial_stats").frame.shape[0] == 2
    page = (tmp_path / "reports/index.html").read_text()
    assert "Rig batches: ticks sent late" in page and "Failed attempts:" not in page


def test_the_rig_timing_benchmark_writes_its_tables(files, tmp_path):
    plant, design = files
    code = main(["bench", "rig", "--design", str(design), "--config", str(ROOT / "config/config.yaml"), "--trials", "1",
                 "--out", str(tmp_path / "rig.md")])
    assert code == 0
    table = pd.read_csv(tmp_path / "rig.csv")
    assert table["figure"].tolist()[-2:] == ["wire time at 115200 baud (model)", "emulator cost per tick"]
    assert (table["ms"] > 0).all() and "Late ticks" in (tmp_path / "rig.md").read_text()


def test_sigterm_mid_trial_turns_the_motor_off_and_records_the_attempt(files, tmp_path):
    plant, design = files
    emu = emulator(plant)
    with served(emu) as port:
        run = subprocess.Popen([str(BIN / "rest2rest"), "trials", "--backend", "rig", "--plant", str(plant),
                                "--profile", str(design), "--count", "2", "--settle", str(SETTLE),
                                "--rig", f"port={port}", "between=none", "timeout=0.3", "late_tolerance=0.5",
                                f"max_late_ticks={NO_LATE_LIMIT}", "--journal", str(tmp_path / "raw"),
                                "--out", str(tmp_path / "rig.parquet")], stderr=subprocess.PIPE, text=True)
        wait_until(lambda: emu.tick >= 30, timeout=30)  # the first trial is streaming
        run.send_signal(signal.SIGTERM)
        err = run.communicate(timeout=10)[1]
        wait_until(lambda: not emu.enabled)
    assert run.returncode != 0 and "Traceback" not in err
    assert err.strip().splitlines()[-1].endswith("interrupted by the operator; motor disabled; 0 finished trial(s) "
                                                 f"kept in {next((tmp_path / 'raw' / 'robust').iterdir())}, "
                                                 "run again to resume")
    assert emu.transcript[-1][3] == "1 DI" and not (tmp_path / "rig.parquet").exists()
    journal = next((tmp_path / "raw" / "robust").iterdir())
    assert [p.name for p in journal.iterdir()] == ["trial_000.failed-1.parquet"]
