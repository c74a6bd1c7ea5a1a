"""Benchmark of the rig loop's timing: a batch through the emulator on a real pty, in real time.

Measured per tick: how late each burst went out after its deadline, and the round trip of its
replies.  The baseline, in the same run, is the RS-232 line itself: the wire time of the same
tick at the config's baud rate (protocol.tick_time), which a real rig adds to the round trip.
Also the emulator's own cost per tick, against dt, which bounds how fast it can stand in for the rig.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from ..errors import Rest2restError
from ..plant import Plant
from ..trials.batch import SETTLE, read_profile
from ..trials.emulator import Emulator
from ..trials.protocol import command_bytes, tick_time
from ..trials.rig import ENCODERS, RigSettings, current_units, run_rig_trials
from ..trials.spread import Spread
from . import write_benchmark

BENCH_TIMEOUT = 0.5  # s


def _emulator_cost(nominal: Plant, u: np.ndarray, dt: float, s: RigSettings) -> float:
    """Seconds per tick of the emulator in lock-step (the driver's bytes of one tick, no I/O)."""
    emu = Emulator(nominal, Spread(), count=1, seed=0, dt=dt, kt=s.kt, units_per_amp=s.units_per_amp)
    emu.handle(b"1 HO 0\r1 V 10000\r1 EN\r", 0.0)
    start = time.perf_counter()
    for units in current_units(u, s):
        emu.handle(b"1 POS\r1 EP\r" + command_bytes("current_limit", abs(int(units))), 0.0)
    return (time.perf_counter() - start) / u.size


def rig_benchmark(design_path, config_path, trials: int = 5) -> pd.DataFrame:
    """Timing figures (ms) of `trials` real-time trials of the design through a `rest2rest rig-emulator`
    subprocess (its own process, as a rig would be), with the config's trials.rig settings."""
    if trials < 1:
        raise Rest2restError(f"bench-rig: --trials must be >= 1, got {trials}")
    config = yaml.safe_load(Path(config_path).read_text())
    u, meta = read_profile(design_path)
    dt = meta["dt"]
    with tempfile.TemporaryDirectory() as tmp:
        plant = Path(tmp) / "plant.yaml"
        plant.write_text(yaml.safe_dump(meta["plant"]))
        cfg = Path(tmp) / "config.yaml"
        cfg.write_text(yaml.safe_dump({**config, "design": {**config["design"], "dt": dt}}))
        server = subprocess.Popen([str(Path(sys.executable).parent / "rest2rest"), "rig-emulator", "--config", str(cfg),
                                   "--plant", str(plant), "--clock", "realtime"], stdout=subprocess.PIPE, text=True)
        try:
            port = server.stdout.readline().split()[-1]
            rig = config["trials"]["rig"]
            # Measure, do not fail: no late-tick limit, and a timeout long enough to see a stall's length.
            s = RigSettings.from_config({**rig, "port": port, "between": "none", "max_late_ticks": 10**6,
                                         "timeout": BENCH_TIMEOUT}, config["identification"]["counts_per_rev"])
            frame = run_rig_trials(plant, design_path, SETTLE, trials, s, Path(tmp) / "rig.parquet", Path(tmp) / "raw",
                                   progress=open(os.devnull, "w"))
        finally:
            server.terminate()
            server.wait(10)
    late_ms = (frame["t_send"] - frame["t"]).to_numpy() * 1e3
    trip_ms = (frame["t_reply"] - frame["t_send"]).to_numpy() * 1e3
    wire_ms = tick_time(s.baud, list(ENCODERS), len(command_bytes("current_limit", 10**4, s.node)), s.reply_latency,
                        s.node) * 1e3
    cost_ms = _emulator_cost(Plant(**meta["plant"]), u, dt, s) * 1e3
    rows = [{"figure": f"lateness {q}", "ms": float(np.percentile(late_ms, p))} for q, p in
            (("median", 50), ("p99", 99), ("max", 100))]
    rows += [{"figure": f"round trip (pty) {q}", "ms": float(np.percentile(trip_ms, p))} for q, p in
             (("median", 50), ("p99", 99), ("max", 100))]
    rows += [{"figure": f"wire time at {s.baud} baud (model)", "ms": wire_ms},
             {"figure": "emulator cost per tick", "ms": cost_ms}]
    table = pd.DataFrame(rows)
    table["of_dt"] = table["ms"] / (dt * 1e3)
    table.attrs.update(variant=meta.get("variant"), N=meta["N"], dt=dt, trials=trials, ticks=len(frame),
                       late=int(frame["late"].sum()), tolerance_ms=s.late_tolerance * dt * 1e3,
                       pty_over_wire=float(np.median(trip_ms)) / wire_ms)
    return table


def write_rig_benchmark(table: pd.DataFrame, out: str | Path) -> None:
    a = table.attrs
    write_benchmark(table, out, "Rig loop timing benchmark",
                    f"{a['trials']} trials of the {a['variant']} design (N = {a['N']}, dt = {a['dt']} s, settle "
                    f"{SETTLE:g} s): {a['ticks']} ticks through `rest2rest rig-emulator --clock realtime` on a pty, in its "
                    "own process, with the trials.rig settings of the config except: no late-tick limit and a "
                    f"{BENCH_TIMEOUT:g} s reply timeout, so that stalls are measured rather than fail the batch.\n\n"
                    "lateness: how long after its deadline each tick's burst went out.  round trip: from the burst to "
                    "the last reply, on the pty (no baud limit).  wire time: what the RS-232 line adds on a real rig, "
                    "the baseline (protocol.tick_time).  of_dt: the figure over dt.\n\n"
                    f"Late ticks (more than {a['tolerance_ms']:.2f} ms late): {a['late']} of {a['ticks']}.  "
                    f"Median pty round trip / wire time: {a['pty_over_wire']:.3f}.")
