"""Benchmark of the rig loop's timing: batches through the emulator on a real pty, in real time.

Timing cases (a fast link: the emulator's pty without a line model): the same batch with stock
scheduling and under SCHED_FIFO with locked memory (trials.rig.rt_priority), each with CPU hogs
beside it, as a busy PC has.  Measured per tick: how late each burst went out after its deadline,
and the round trip of its replies.  The baseline, in the same run, is the RS-232 line itself: the
wire time of the same tick at 115200 baud (protocol.tick_time), which a real rig adds to the round
trip.  Also the emulator's own cost per tick, against dt.

Link cases (the rates the public drivers show): the emulator models a 19200 baud line with a 33 ms
reply delay (the EPICS driver's wait), once with the encoders read through the controller and once
from a separate counter; the link probe measures it, and the table gives what the bandwidth budget
says with the measured latency: the refusal and its suggestion, or, if it fits, the timing.
The emulator stands in for hardware, so it runs under SCHED_FIFO itself where permitted.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from .. import artefacts
from ..errors import Rest2restError
from ..plant import Plant
from ..trials.batch import SETTLE, read_profile
from ..trials.emulator import Emulator
from ..trials.protocol import OVERBOT_ANO, CurrentMap, command_bytes, tick_time
from ..trials.rig import ENCODERS, CounterLink, Link, RigSettings, check_budget, current_units, measured_settings, \
    open_port, probe_link, run_rig_trials, tick_needs
from ..trials.spread import Spread
from . import write_benchmark

BENCH_TIMEOUT = 0.5  # s
FAST_BAUD = 921600  # the timing cases: the pty has no rate; the budget is checked as for this line
WIRE_BAUDS = (19200, 115200)  # the baseline: the wire time of a tick (POS, EP, ANO) at these rates
SLOW = {"baud": 19200, "reply_delay": 0.033}  # the link cases: a rate the drivers show, EPICS's wait
EMULATOR_PRIORITY = 40  # SCHED_FIFO of the emulator process (a stand-in for hardware), where permitted


def _calibration(config: dict, u: np.ndarray) -> tuple[float, CurrentMap, float, str]:
    """kt, the ANO table and max_current: the config's if they cover the profile, else Overbot's
    published map up to 18.2 A (the timing does not depend on the calibration)."""
    torque = config["trials"]["rig"]["torque"]
    ano = torque["ano"]
    table = CurrentMap(amps=tuple(ano["amps"]), codes=tuple(ano["codes"]), zero=ano["zero"])
    peak = float(np.abs(u).max()) / torque["kt"]
    if table.lo <= peak <= min(table.hi, torque["max_current"]):
        return torque["kt"], table, torque["max_current"], "the config's ANO table"
    return torque["kt"], OVERBOT_ANO, OVERBOT_ANO.hi, (
        f"Overbot's ANO map (0 .. {OVERBOT_ANO.hi:g} A): the profile needs {peak:.3g} A at kt = {torque['kt']:g} N m/A, "
        f"outside the config's table ({table.describe()})")


def _emulator_cost(nominal: Plant, u: np.ndarray, dt: float, s: RigSettings) -> float:
    """Seconds per tick of the emulator in lock-step (the driver's bytes of one tick, no I/O)."""
    emu = Emulator(nominal, Spread(), count=1, seed=0, dt=dt, kt=s.kt, current_map=s.current_map)
    emu.handle(b"1 HO 0\r1 AB\r1 EN\r1 V 10000\r", 0.0)
    start = time.perf_counter()
    for units in current_units(u, s):
        emu.handle(b"1 POS\r1 EP\r" + command_bytes("current_limit", abs(int(units)) or s.zero_code), 0.0)
    return (time.perf_counter() - start) / u.size


class _Server:
    """`rest2rest rig-emulator` in its own process (as a rig would be), SCHED_FIFO where permitted."""

    def __init__(self, cfg: Path, plant: Path, *extra: str):
        self.proc = subprocess.Popen([str(Path(sys.executable).parent / "rest2rest"), "rig-emulator", "--config", str(cfg),
                                      "--plant", str(plant), "--clock", "realtime", *extra], stdout=subprocess.PIPE,
                                     text=True)
        self.ports = [self.proc.stdout.readline().split()[-1] for _ in range(1 + ("--counter" in extra))]
        try:
            os.sched_setscheduler(self.proc.pid, os.SCHED_FIFO, os.sched_param(EMULATOR_PRIORITY))
            self.fifo = True
        except OSError:
            self.fifo = False

    def close(self) -> None:
        self.proc.terminate()
        self.proc.wait(10)


def _hogs(n: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def _ms_rows(case: str, name: str, seconds) -> list[dict]:
    ms = np.asarray(seconds, dtype=float) * 1e3
    return [{"case": case, "figure": f"{name} {q}", "ms": float(np.percentile(ms, p))}
            for q, p in (("median", 50), ("p99", 99), ("max", 100))]


def rig_benchmark(design_path, config_path, trials: int = 5, hogs: int = 2, probe_rounds: int = 100) -> pd.DataFrame:
    """Timing figures (ms) of `trials` real-time trials of the design with stock scheduling and under
    SCHED_FIFO (`hogs` CPU hogs beside), and the link probe and budget verdict at 19200 baud with a
    33 ms reply delay (encoders through the controller, then from a counter)."""
    if trials < 1 or hogs < 0 or probe_rounds < 1:
        raise Rest2restError(f"bench-rig: --trials and --probe-rounds must be >= 1 and --hogs >= 0, got "
                             f"{trials}, {probe_rounds}, {hogs}")
    config = yaml.safe_load(Path(config_path).read_text())
    u, meta = read_profile(design_path)
    dt = meta["dt"]
    kt, table, max_current, calibration = _calibration(config, u)
    rows, verdicts, notes = [], {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        plant = tmp / "plant.yaml"
        plant.write_text(yaml.safe_dump(meta["plant"]))
        rig = {**config["trials"]["rig"], "torque": {**config["trials"]["rig"]["torque"], "kt": kt,
                                                     "ano": table.as_config(), "max_current": max_current}}
        cfg = tmp / "config.yaml"
        cfg.write_text(yaml.safe_dump({**config, "design": {**config["design"], "dt": dt},
                                       "trials": {**config["trials"], "rig": rig}}))
        base = RigSettings.from_config({**rig, "port": "unused", "between": "none", "max_late_ticks": 10**6,
                                        "timeout": BENCH_TIMEOUT, "probe_rounds": probe_rounds, "status_every": 0},
                                       config["identification"]["counts_per_rev"])
        fast = replace(base, baud=FAST_BAUD, reply_latency=1e-4, encoder_source="controller")
        hogging = _hogs(hogs)
        try:
            for case, priority in ((f"stock scheduling, {hogs} CPU hogs", 0), (f"SCHED_FIFO + mlock, {hogs} CPU hogs", 50)):
                server = _Server(cfg, plant)
                try:
                    s = replace(fast, port=server.ports[0], rt_priority=priority)
                    out = tmp / f"rig-{priority}.parquet"
                    frame = run_rig_trials(plant, design_path, SETTLE, trials, s, out, tmp / f"raw-{priority}",
                                           progress=open(os.devnull, "w"), refuse_slow=False)
                finally:
                    server.close()
                done = artefacts.read(out, "trials").meta
                rt = done["realtime"]
                rows += _ms_rows(case, "lateness", frame["t_send"] - frame["t"])
                rows += _ms_rows(case, "round trip (pty)", frame["t_reply"] - frame["t_send"])
                probe = done["link_probe"]
                rows.append({"case": case, "figure": "probe reply latency p99", "ms": probe["controller"]["latency_p99_ms"]})
                budget = probe["budget"].get("refused", "the budget fits with the measured latency")
                notes[case] = (f"{int(frame['late'].sum())} of {len(frame)} ticks late; link probe: {budget}; loop SCHED_FIFO "
                               f"{'on' if rt['sched_fifo'] else 'off'}, memory {'locked' if rt['mlock'] else 'not locked'}"
                               + (f" ({rt['detail']})" if rt["detail"] else "") + f"; emulator SCHED_FIFO "
                               f"{'on' if server.fifo else 'off'}")
        finally:
            for hog in hogging:
                hog.kill()
                hog.wait()
        for source in ("controller", "counter"):
            case = f"{SLOW['baud']} baud, {SLOW['reply_delay'] * 1e3:g} ms reply delay, encoders: {source}"
            server = _Server(cfg, plant, "--baud", str(SLOW["baud"]), "--reply-delay", str(SLOW["reply_delay"]),
                             *(["--counter"] if source == "counter" else []))
            try:
                s = replace(base, port=server.ports[0], baud=SLOW["baud"], reply_latency=SLOW["reply_delay"],
                            encoder_source=source, counter_port=server.ports[-1], rt_priority=0)
                try:
                    check_budget(s, dt)
                    at_load = "fits"
                except Rest2restError as exc:
                    at_load = str(exc)
                port = open_port(s.port, s.baud, s.timeout)
                counter_port = open_port(s.counter_port, s.counter_baud, s.timeout) if source == "counter" else None
                try:
                    probe = probe_link(Link(port, s.node, s.zero_code), s,
                                       CounterLink(counter_port) if counter_port else None)
                finally:
                    port.close()
                    if counter_port:
                        counter_port.close()
            finally:
                server.close()
            measured = measured_settings(s, probe)
            try:
                need = check_budget(measured, dt, measured=True)
                verdict = f"fits: {need}"
            except Rest2restError as exc:
                verdict = str(exc)
            c = probe["controller"]
            rows += [{"case": case, "figure": f"probe round trip {q}", "ms": c[f"{q}_ms"]} for q in ("median", "p99", "max")]
            rows.append({"case": case, "figure": "probe reply latency p99", "ms": c["latency_p99_ms"]})
            for link, need in tick_needs(measured).items():
                rows.append({"case": case, "figure": f"budget: a tick on the {link} link", "ms": need * 1e3})
            verdicts[case] = {"at load (configured latency)": at_load, "after the probe (measured latency)": verdict}
    most = int(fast.current_map.code(min(fast.max_current, fast.current_map.hi)))
    for baud in WIRE_BAUDS:
        wire = tick_time(baud, list(ENCODERS), len(command_bytes("current_limit", most, fast.node)), 0.0, fast.node)
        rows.append({"case": "baseline", "figure": f"wire time at {baud} baud (model)", "ms": wire * 1e3})
    rows.append({"case": "baseline", "figure": "emulator cost per tick",
                 "ms": _emulator_cost(Plant(**meta["plant"]), u, dt, fast) * 1e3})
    out = pd.DataFrame(rows)
    out["of_dt"] = out["ms"] / (dt * 1e3)
    out.attrs.update(variant=meta.get("variant"), N=meta["N"], dt=dt, trials=trials, hogs=hogs, notes=notes,
                     verdicts=verdicts, calibration=calibration, probe_rounds=probe_rounds,
                     tolerance_ms=fast.late_tolerance * dt * 1e3, limit_ms=0.9 * dt * 1e3)
    return out


def write_rig_benchmark(table: pd.DataFrame, out: str | Path) -> None:
    a = table.attrs
    notes = "\n".join(f"- {case}: {note}." for case, note in a["notes"].items())
    verdicts = "\n".join(f"- {case}:\n  - at load, with the configured latency: {v['at load (configured latency)']}\n"
                         f"  - after the link probe, with the measured p99 latency: "
                         f"{v['after the probe (measured latency)']}" for case, v in a["verdicts"].items())
    write_benchmark(table, out, "Rig loop timing benchmark",
                    f"{a['trials']} trials of the {a['variant']} design (N = {a['N']}, dt = {a['dt']} s, settle "
                    f"{SETTLE:g} s) per timing case, through `rest2rest rig-emulator --clock realtime` on a pty in its "
                    f"own process, with {a['hogs']} CPU hog(s) (`python -c 'while True: pass'`) beside: once with stock "
                    "scheduling (rt_priority 0), once under SCHED_FIFO with locked memory (rt_priority 50).  Settings: "
                    f"the config's trials.rig except a fast link for the budget ({FAST_BAUD} baud, 0.1 ms latency), status "
                    f"only per trial, no late-tick limit, a {BENCH_TIMEOUT:g} s reply timeout and no refusal of a link the "
                    "probe finds too slow, so that stalls are measured rather than fail the batch; torque "
                    f"calibration: {a['calibration']}.\n\n"
                    "lateness: how long after its deadline each tick's burst went out.  round trip: from the burst to "
                    "the last reply, on the pty (no baud limit).  wire time: what the RS-232 line adds on a real rig "
                    "(POS and EP queried, one ANO sent), the baseline (protocol.tick_time).  of_dt: the figure over dt.\n\n"
                    f"Late ticks are those more than {a['tolerance_ms']:.2f} ms late.\n{notes}\n\n"
                    f"Link cases: the emulator models a {SLOW['baud']} baud line with a {SLOW['reply_delay'] * 1e3:g} ms "
                    f"reply delay; the link probe ({a['probe_rounds']} rounds of POS, EP and ST) measures it, and the "
                    f"budget (a tick within {a['limit_ms']:.2f} ms, 90 % of dt) is checked with the measured latency:\n"
                    f"{verdicts}")
