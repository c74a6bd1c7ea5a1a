"""The emulated controller and rig: protocol, status word, line model, the encoder counter, physics
against simulate_batch, faults, pty and TCP."""

import argparse
import queue
import socket
import threading
from pathlib import Path

import numpy as np
import pytest
import serial
import yaml

from rest2rest.encoder import quantise
from rest2rest.errors import Rest2restError
from rest2rest.plant import PARAMETERS, Plant
from rest2rest.trials import counter, protocol
from rest2rest.trials.emulator import (COUNTER_OFFSETS, EP_OFFSET, FIRMWARE, Emulator, Fault, add_arguments, from_args,
                                       parse_fault, serve_pty, serve_tcp)
from rest2rest.trials.protocol import (EPICS_ANO, STATUS_DISABLED, STATUS_ERROR, STATUS_ESTOP, STATUS_IN_POSITION,
                                       STATUS_LIMIT_HIGH, STATUS_TRAJECTORY_COMPLETE, STATUS_VELOCITY_MODE, CurrentMap,
                                       ProtocolError, parse_reply)
from rest2rest.simulation import simulate_batch
from rest2rest.trials.spread import Spread, draw

DT = 0.005
KT = 0.1  # N m/A
MAP = CurrentMap(amps=(0.001, 20.0), codes=(2049.0, 22048.0), zero=2048)  # ANO = 2048 + 1000 x A: fine steps
C = 8192
NOMINAL = Plant(J1=0.00214, J2=0.01129, k=1.585, fc=0.1190, fs=0.25, beta=0.001)
EXACT = Spread(model_error={p: 0.0 for p in PARAMETERS}, friction_drift=0.0, ripple_amplitude=0.0,
               clock_scale=0.0, clock_jitter=0.0)
PROFILE = [0.4] * 8 + [0.0] * 80  # N m: break loose, slide, stick by friction while disk 2 rings
START = "1 HO\r1 AB\r1 EN\r1 V 100\r"  # a trial starts: HO, AB (EN fails while ST ends in 8), EN, velocity mode


def emulator(spread=EXACT, **kw) -> Emulator:
    kw = {"count": 5, "seed": 7, "dt": DT, "kt": KT, "current_map": MAP, **kw}
    return Emulator(NOMINAL, spread, **kw)


def send(emu: Emulator, text: str, now: float = 0.0) -> list[bytes]:
    return [data for _, data in emu.handle(text.encode("ascii"), now)]


def query(emu: Emulator, name: str, now: float = 0.0) -> int:
    (reply,) = send(emu, f"1 {protocol.COMMANDS[name].mnemonic}\r", now)
    return parse_reply(reply, name)


def ano(u: float) -> int:
    return int(MAP.code(u / KT))


def applied(u: float) -> float:
    """The torque the emulator applies for a commanded u (its own float arithmetic), N m."""
    return float(MAP.current(ano(u))) * KT


def run_profile(emu: Emulator, profile, nows=None) -> np.ndarray:
    """A driver's loop: per tick POS, EP, then the torque command; (ticks, 2) counts [POS, EP]."""
    send(emu, "1 HO\r1 AB\r1 EN\r1 V 5000\r")  # HO: a trial starts; AB: EN fails while the status ends in 8
    counts = []
    for j in range(len(profile) + 1):
        now = 0.0 if nows is None else nows[j]
        pos, ep = emu.handle(b"1 POS\r1 EP\r", now)
        counts.append((parse_reply(pos[1], "position"), parse_reply(ep[1], "external_position") - EP_OFFSET))
        if j < len(profile):
            send(emu, f"1 ANO {ano(profile[j])}\r", now)
    return np.array(counts)


def reference_counts(plants: dict, profile, ripple=None) -> np.ndarray:
    out = simulate_batch(plants, [applied(u) for u in profile], DT, 0.0, ripples=ripple)
    step = 2 * np.pi / C
    return np.stack([np.round(quantise(out[name][0], C) / step) for name in ("th1", "th2")], axis=1)


# --------------------------------------------------------------------------- protocol


def test_replies_are_byte_exact():
    emu = emulator()
    assert send(emu, "1 ST\r1 POS\r1 EP\r") == [b"\r\n0001 0108\r\n", b"\r\n0001 00000000\r\n",
                                                 b"\r\n0001 0001E240\r\n"]
    send(emu, "1 LA -5\r1 M\r")
    assert send(emu, "1 POS\r1 EP\r") == [b"\r\n0001 FFFFFFFB\r\n", b"\r\n0001 0001E23B\r\n"]
    assert np.allclose(emu.state, [-5 * 2 * np.pi / C] * 2 + [0, 0])
    send(emu, "1 HO 500\r")
    assert query(emu, "position") == 500 and query(emu, "external_position") == EP_OFFSET - 5
    send(emu, "1 HO\r")
    assert query(emu, "position") == 0
    send(emu, START)
    assert send(emu, "1 ST\r") == [b"\r\n0001 0004\r\n"]  # enabled, velocity mode
    assert send(emu, "1 SR\r1 FV\r") == [b"\r\n0001 01F4\r\n", f"\r\n0001 {FIRMWARE} clock=lockstep\r\n".encode()]
    assert emu.trial == 2 and emu.tick == -1  # each of the three HO started a trial


def test_en_fails_while_the_status_ends_in_8_and_ab_clears_it(capsys):
    emu = emulator()
    assert query(emu, "status") == STATUS_DISABLED | STATUS_TRAJECTORY_COMPLETE  # power-up: ends in 8
    send(emu, "1 EN\r")
    assert not emu.enabled and "ends in 8" in capsys.readouterr().err
    send(emu, "1 AB\r1 EN\r")
    assert emu.enabled and query(emu, "status") == 0
    send(emu, "1 DI\r1 EN\r")  # DI: the status ends in 8 again
    assert not emu.enabled
    send(emu, "1 AB\r1 EN\r1 LA 10\r1 M\r")
    assert query(emu, "status") == STATUS_IN_POSITION | STATUS_TRAJECTORY_COMPLETE  # 0xA: EN would work
    send(emu, "1 V 100\r")
    assert query(emu, "status") == STATUS_VELOCITY_MODE


def test_counts_wrap_at_32_bits():
    emu = emulator()
    send(emu, f"1 HO {2**31 - 1}\r1 LA {2**31}\r1 M\r")
    assert send(emu, "1 POS\r") == [b"\r\n0001 80000000\r\n"]


def test_node_number_in_replies():
    emu = emulator(node=12)
    assert send(emu, "12 POS\r") == [b"\r\n0012 00000000\r\n"]
    assert send(emu, "1 POS\r") == []


def test_any_chunking():
    emu = emulator()
    assert emu.handle(b"1 P", 0.0) == []
    assert emu.handle(b"OS\r1 E", 0.0) == [(0.0, protocol.reply_bytes("position", 0))]
    assert emu.handle(b"P", 0.0) == []
    assert emu.handle(b"\r\r", 0.0) == [(0.0, protocol.reply_bytes("external_position", EP_OFFSET))]
    assert [line for *_, line in emu.transcript] == ["1 POS", "1 EP"]


def test_bad_commands_get_no_reply(capsys):
    emu = emulator()
    bad = ["1 FOO", "1 POS 3", "1 EN 1", "1 V", "1 ANO -1", "hello", "1 V x", "1 M", "\xff", "1 SD -1", "1 FV 2"]
    for line in bad:
        assert emu.handle(line.encode("latin-1") + b"\r", 0.0) == []
    assert len(capsys.readouterr().err.strip().splitlines()) == len(bad)
    assert send(emu, "2 POS\r2 AB\r2 EN\r") == [] and not emu.enabled
    assert capsys.readouterr().err == ""  # another node's traffic is not an error
    assert len(emu.transcript) == len(bad) + 3


def test_torque_from_velocity_sign_and_the_current_map():
    emu = emulator()
    send(emu, f"1 V -3000\r1 ANO {ano(0.25)}\r")
    assert emu.torque == 0.0  # drive off
    send(emu, "1 AB\r1 EN\r1 V -3000\r1 SM 200\r")
    assert emu.torque == pytest.approx(-0.25)
    send(emu, f"1 ANO {MAP.zero}\r")
    assert emu.torque == 0.0  # the zero-current code
    send(emu, f"1 ANO {ano(0.25)}\r1 AB\r")
    assert emu.torque == 0.0  # AB: motion aborted, velocity mode off
    epics = emulator(current_map=EPICS_ANO, kt=1.0)
    send(epics, "1 AB\r1 EN\r1 V 100\r1 ANO 2969\r")  # the EPICS line: 1 A is code 2969
    assert epics.torque == pytest.approx(1.0, abs=2e-3)


def test_sd_sets_the_reply_delay_and_the_line_model_times_the_bytes():
    emu = emulator()
    assert [d for d, _ in emu.handle(b"1 ST\r", 0.0)] == [0.0]
    send(emu, "1 SD 66\r")  # 66 x 500 us
    assert emu.reply_delay == pytest.approx(0.033)
    assert [d for d, _ in emu.handle(b"1 ST\r", 1.0)] == pytest.approx([0.033])
    line = emulator(baud=19200, reply_delay=0.002)
    byte = 10 / 19200
    (delay, reply), = line.handle(b"1 POS\r", 0.0)  # 6 bytes in, 2 ms, 17 bytes out
    assert delay == pytest.approx(6 * byte + 0.002 + 17 * byte)
    pos, ep = line.handle(b"1 POS\r1 EP\r", 1.0)  # the second reply waits for the first to go out
    assert pos[0] == pytest.approx(6 * byte + 0.002 + 17 * byte)
    assert ep[0] == pytest.approx(max(11 * byte + 0.002, pos[0]) + 17 * byte)
    assert line.transcript[-1][0] == pytest.approx(1.0 + 11 * byte)  # a command acts once its last byte is in


def test_bad_construction():
    with pytest.raises(Rest2restError, match="kt"):
        emulator(kt=0.0)
    with pytest.raises(Rest2restError, match="clock"):
        emulator(clock="wall")
    with pytest.raises(Rest2restError, match="count"):
        emulator(count=0)
    with pytest.raises(Rest2restError, match="encoders"):
        emulator(encoders="laser")
    with pytest.raises(Rest2restError, match="baud"):
        emulator(baud=0)
    with pytest.raises(Rest2restError, match="current_map"):
        emulator(current_map=1000)


# --------------------------------------------------------------------------- the encoder counter


def test_the_counter_answers_both_counts_and_its_query_is_the_tick():
    emu = emulator(encoders="counter")
    assert counter.parse_reply(emu.handle_counter(b"E\r", 0.0)[0][1]) == COUNTER_OFFSETS
    send(emu, f"{START}1 ANO {ano(0.4)}\r")
    assert query(emu, "position") == 0 and emu.tick == -1  # POS is no tick with a counter
    ticks = [counter.parse_reply(emu.handle_counter(b"E\r", 0.0)[0][1]) for _ in range(20)]
    assert emu.tick == 19 and ticks[-1][0] - COUNTER_OFFSETS[0] == query(emu, "position") > 0
    assert ticks[0] == COUNTER_OFFSETS and len(emu.counter_log) == 21
    assert emu.handle_counter(b"X\r", 0.0) == []  # nothing but its query gets a reply
    assert counter.reply_bytes(-1, 300) == b"FFFFFFFF 0000012C\r\n"
    for bad, what in ((b"FFFFFFFF 0000012C\r", "short"), (b"FFFFFFFF_0000012C\r\n", "garbled"),
                      (b"FFFFFFFF 000Z012C\r\n", "not two hexadecimal")):
        with pytest.raises(ProtocolError, match=what):
            counter.parse_reply(bad)


def test_counter_faults_hit_the_counter_reply():
    emu = emulator(encoders="counter", faults=[Fault("drop", 0, 1), Fault("short", 0, 2), Fault("glitch", 0, 3, 50.0)])
    send(emu, START)
    sizes = [[len(r) for _, r in emu.handle_counter(b"E\r", 0.0)] for _ in range(5)]
    assert sizes == [[19], [], [9], [19], [19]]
    assert len(send(emu, "1 POS\r1 EP\r")) == 2  # the controller's replies are untouched
    assert counter.parse_reply(emu.handle_counter(b"E\r", 0.0)[0][1])[1] == COUNTER_OFFSETS[1] + 50


# --------------------------------------------------------------------------- physics


def test_lockstep_counts_match_simulate_batch():
    emu = emulator()
    rng = np.random.default_rng(1)
    counts = run_profile(emu, PROFILE, nows=rng.uniform(0, 100, len(PROFILE) + 1))  # wall time is irrelevant
    ref = reference_counts({p: [getattr(NOMINAL, p)] for p in PARAMETERS}, PROFILE)
    assert counts[-1, 0] > 150 and counts[-1, 0] == counts[-20, 0] and counts[-1, 1] != counts[-20, 1]  # stuck, ringing
    assert np.array_equal(counts, ref)  # same steps from the same start: bit-identical states
    assert emu.tick == len(PROFILE)


def test_trial_k_runs_draw_plant_k_with_its_ripple():
    spread = Spread()
    emu = emulator(spread)
    d = draw(NOMINAL, spread, 5, 7, DT, 1)
    run_profile(emu, PROFILE)  # trial 0 moves disk 1: trial 1 starts elsewhere
    send(emu, "1 DI\r")
    assert emu.state[0] > 0.1 and np.all(emu.state[2:] == 0) and emu.state[1] == emu.state[0]
    ep0 = query(emu, "external_position") - EP_OFFSET
    counts = run_profile(emu, PROFILE) - [0, ep0]
    assert emu.trial == 1 and emu.plant == Plant(**{p: float(d.plants[p][1]) for p in PARAMETERS})
    ref = reference_counts({p: d.plants[p][1:2] for p in PARAMETERS}, PROFILE, d.ripples[1:2])
    assert np.abs(counts - ref).max() <= 1
    for _ in range(5):  # trials 2..6: the plants cycle
        send(emu, "1 DI\r" + START)
    assert emu.trial == 6 and emu.plant == Plant(**{p: float(d.plants[p][1]) for p in PARAMETERS})


def test_realtime_torque_takes_effect_at_arrival():
    emu = emulator(clock="realtime")
    u = 0.5
    send(emu, "1 HO\r1 AB\r1 EN\r", 0.0)
    send(emu, f"1 V 100\r1 ANO {ano(u)}\r", 0.0)
    send(emu, "1 POS\r", 0.01)
    send(emu, f"1 ANO {MAP.zero}\r", 0.02)
    send(emu, "1 ST\r", 0.02)  # a zero interval is skipped
    send(emu, "1 POS\r", 0.035)
    out = simulate_batch([NOMINAL], [applied(u), applied(u), 0.0], 0.01, 0.0, intervals=[[0.01, 0.01, 0.015]])
    assert np.allclose(emu.state, [out[name][0, -1] for name in ("th1", "th2", "w1", "w2")], rtol=1e-9, atol=1e-12)
    assert emu.tick == 1
    assert send(emu, "1 FV\r", 0.04) == [f"\r\n0001 {FIRMWARE}\r\n".encode()]  # real time: no lock-step word


# --------------------------------------------------------------------------- faults


def tick(emu: Emulator, now: float = 0.0) -> list[tuple[float, bytes]]:
    return emu.handle(b"1 POS\r1 EP\r1 ST\r", now)


def test_drop_fires_once():
    emu = emulator(faults=[Fault("drop", 0, 2)])
    send(emu, START)
    replies = [tick(emu) for _ in range(4)]
    assert [len(r) for r in replies] == [3, 3, 1, 3]  # tick 2: only ST answered
    send(emu, "1 DI\r" + START)
    assert [len(tick(emu)) for _ in range(4)] == [3, 3, 3, 3]


@pytest.mark.parametrize("kind", ["garbage", "short"])
def test_garbled_position_reply(kind):
    emu = emulator(faults=[Fault(kind, 0, 1)])
    send(emu, START)
    good = tick(emu)
    (_, pos), ep, st = tick(emu)
    assert len(pos) == (protocol.reply_size("position") if kind == "garbage" else protocol.reply_size("position") // 2)
    assert pos != good[0][1]
    with pytest.raises(ProtocolError):
        parse_reply(pos, "position")
    assert (ep, st) == (good[1], good[2])
    assert tick(emu) == good


def test_delay_every_reply_of_the_tick():
    emu = emulator(faults=[Fault("delay", 0, 1, 0.2), Fault("delay", 0, 2)])
    send(emu, START)
    assert [d for d, _ in tick(emu)] == [0.0] * 3
    assert [d for d, _ in tick(emu)] == [0.2] * 3
    assert [d for d, _ in tick(emu)] == [0.05] * 3
    assert [d for d, _ in tick(emu)] == [0.0] * 3


def test_estop_until_di(capsys):
    emu = emulator(faults=[Fault("estop", 0, 2)])
    send(emu, f"{START}1 ANO {ano(0.5)}\r")
    tick(emu), tick(emu)
    assert emu.state[2] > 0
    (_, _), (_, _), (_, st) = tick(emu)
    assert parse_reply(st, "status") == STATUS_DISABLED | STATUS_ESTOP | STATUS_VELOCITY_MODE
    assert emu.estop and emu.torque == 0.0 and np.all(emu.state[2:] == 0) and emu.state[1] == emu.state[0]
    send(emu, "1 AB\r1 EN\r")
    assert not emu.enabled and emu.trial == 0 and "e-stop" in capsys.readouterr().err
    send(emu, "1 DI\r")
    assert query(emu, "status") == STATUS_DISABLED | STATUS_TRAJECTORY_COMPLETE and not emu.estop
    send(emu, START)
    assert emu.enabled and emu.trial == 1 and query(emu, "status") == STATUS_VELOCITY_MODE


@pytest.mark.parametrize("kind, bit", [("error", STATUS_ERROR), ("limit", STATUS_LIMIT_HIGH)])
def test_error_and_limit_bits_from_their_tick_until_di(kind, bit):
    emu = emulator(faults=[Fault(kind, 0, 1)])
    send(emu, START)
    words = [parse_reply(tick(emu)[2][1], "status") for _ in range(3)]
    assert [w & bit for w in words] == [0, bit, bit] and emu.enabled  # the drive stays on: the driver must act
    send(emu, "1 DI\r")
    assert not query(emu, "status") & bit


def test_off_disables_the_drive_with_no_fault_bit_until_en():
    emu = emulator(faults=[Fault("off", 0, 2)])
    send(emu, f"{START}1 ANO {ano(0.5)}\r")
    tick(emu), tick(emu)
    assert emu.state[2] > 0
    (_, _), (_, _), (_, st) = tick(emu)
    assert parse_reply(st, "status") == STATUS_DISABLED | STATUS_VELOCITY_MODE  # only "not enabled" tells
    assert not emu.enabled and emu.torque == 0.0 and np.all(emu.state[2:] == 0) and emu.state[1] == emu.state[0]
    still = emu.state
    tick(emu)
    assert emu.tick == 2 and np.array_equal(emu.state, still)  # off: no ticks, nothing moves
    send(emu, "1 EN\r")  # no DI, no AB: the drive comes back as it was, with the torque last commanded
    assert emu.enabled and emu.trial == 0 and query(emu, "status") == STATUS_VELOCITY_MODE
    assert emu.torque == pytest.approx(applied(0.5))
    tick(emu)
    assert emu.tick == 3


def test_disconnect_then_reconnect():
    emu = emulator(faults=[Fault("disconnect", 0, 1)])
    send(emu, START)
    assert len(tick(emu)) == 3
    assert tick(emu) == [] and emu.disconnected
    assert send(emu, "1 ST\r") == []
    emu.reconnect()
    assert not emu.disconnected and len(tick(emu)) == 3


@pytest.mark.parametrize("fault, jump", [(Fault("glitch", 0, 1, -500.0), -500), (Fault("glitch", 0, 1), 1000)])
def test_glitch_jumps_ep_from_that_tick_on(fault, jump):
    emu = emulator(faults=[fault])
    send(emu, START)  # no torque: nothing moves
    eps = [parse_reply(tick(emu)[1][1], "external_position") for _ in range(4)]
    assert eps == [EP_OFFSET, EP_OFFSET + jump, EP_OFFSET + jump, EP_OFFSET + jump]


def test_parse_fault():
    assert parse_fault("drop@0:3") == Fault("drop", 0, 3)
    assert parse_fault("delay@2:10=0.5") == Fault("delay", 2, 10, 0.5)
    assert parse_fault("glitch@1:0").amount == 1000
    assert parse_fault("limit@0:5") == Fault("limit", 0, 5)
    assert parse_fault("off@1:40") == Fault("off", 1, 40)
    for text in ("foo@1:2", "drop@1", "drop@1:2=3", "delay@0:1=-1", "glitch@0:1=1.5", "delay@0:1=abc", "drop@-1:2",
                 "error@0:1=2", "off@0:1=2"):
        with pytest.raises(Rest2restError, match=text.replace("@", ".")):
            parse_fault(text)


# --------------------------------------------------------------------------- CLI and servers


def test_from_args(tmp_path):
    shipped = Path(__file__).parents[1] / "config" / "config.yaml"
    config = yaml.safe_load(shipped.read_text())
    override = tmp_path / "rig.yaml"  # merged key by key into the shipped config, as Snakemake does
    override.write_text(yaml.safe_dump({"trials": {"rig": {"node": 3, "torque": {"kt": KT, "ano": MAP.as_config()}}}}))
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    emu = from_args(parser.parse_args(["--config", str(shipped), str(override), "--count", "3", "--fault", "drop@0:1",
                                       "--clock", "realtime", "--counter", "--baud", "19200", "--reply-delay", "0.033"]))
    assert (emu.count, emu.clock, emu.kt, emu.node, emu.dt) == (3, "realtime", KT, 3, config["design"]["dt"])
    assert (emu.current_map, emu.encoders, emu.reply_delay) == (MAP, "counter", 0.033)
    assert from_args(parser.parse_args(["--config", str(shipped)])).current_map == EPICS_ANO
    del config["trials"]["rig"]["torque"]["ano"]
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(config))
    with pytest.raises(Rest2restError, match="trials.rig.torque.ano is missing"):
        from_args(parser.parse_args(["--config", str(path)]))
    with pytest.raises(Rest2restError, match="nowhere.yaml: no such file"):
        from_args(parser.parse_args(["--config", str(path), str(tmp_path / "nowhere.yaml")]))


def serving(target, *args, lines=1, **kw):
    """Run a server in a thread; (its announced addresses, the stop event, the thread)."""
    announced, stop = queue.Queue(), threading.Event()
    thread = threading.Thread(target=target, args=args, kwargs={"announce": announced.put, "stop": stop, **kw},
                              daemon=True)
    thread.start()
    addresses = [announced.get(timeout=5).split()[-1] for _ in range(lines)]
    return (addresses[0] if lines == 1 else addresses), stop, thread


def test_pty_server_survives_reopen_and_stops_on_disconnect():
    path, stop, thread = serving(serve_pty, emulator(faults=[Fault("disconnect", 0, 0)]))
    try:
        for _ in range(2):  # two sessions in a row
            with serial.serial_for_url(path, baudrate=115200, timeout=0.5) as port:
                port.write(b"1 POS\r")
                assert port.read(protocol.reply_size("position")) == protocol.reply_bytes("position", 0)
        with serial.serial_for_url(path, baudrate=115200, timeout=0.5) as port:
            port.write(START.encode() + b"1 POS\r")
            thread.join(timeout=5)
            assert not thread.is_alive()
    finally:
        stop.set()


def test_pty_server_with_a_counter_keeps_reading_while_a_reply_waits():
    (path, counter_path), stop, thread = serving(serve_pty, emulator(reply_delay=0.3), lines=2, counter=True)
    try:
        with serial.serial_for_url(path, timeout=2) as port, serial.serial_for_url(counter_path, timeout=2) as count:
            port.write(b"1 ST\r")
            count.write(b"E\r")
            assert count.read(counter.REPLY_SIZE) == counter.reply_bytes(*COUNTER_OFFSETS)  # not held up by ST's delay
            port.write(b"1 DI\r")
            assert port.read(13) == protocol.reply_bytes("status", STATUS_DISABLED | STATUS_TRAJECTORY_COMPLETE)
    finally:
        stop.set()
        thread.join(timeout=5)


def test_tcp_server_accepts_the_next_client():
    address, stop, thread = serving(serve_tcp, emulator(faults=[Fault("disconnect", 0, 0)]), "127.0.0.1", 0)
    host, port = address.removeprefix("socket://").rsplit(":", 1)
    try:
        def session(data: bytes, size: int) -> bytes:
            with socket.create_connection((host, int(port)), timeout=2) as s:
                s.sendall(data)
                got = b""
                while len(got) < size and (chunk := s.recv(size)):
                    got += chunk
                return got

        assert session(b"1 POS\r", 17) == protocol.reply_bytes("position", 0)
        assert session(START.encode() + b"1 POS\r", 17) == b""  # the fault closes the connection
        assert session(b"1 ST\r", 13) == protocol.reply_bytes("status", STATUS_VELOCITY_MODE)  # next client, state kept
    finally:
        stop.set()
        thread.join(timeout=5)


def test_tcp_server_serves_the_counter_on_its_own_port():
    (ctrl, cnt), stop, thread = serving(serve_tcp, emulator(), "127.0.0.1", 0, lines=2, counter=True)
    try:
        host, port = cnt.removeprefix("socket://").rsplit(":", 1)
        with socket.create_connection((host, int(port)), timeout=2) as s:
            s.sendall(b"E\r")
            assert s.recv(64) == counter.reply_bytes(*COUNTER_OFFSETS)
    finally:
        stop.set()
        thread.join(timeout=5)


def test_a_position_move_holds_the_disks_with_no_torque_and_no_ticks():
    emu = emulator()
    send(emu, f"1 HO\r1 AB\r1 EN\r1 V 100\r1 ANO {ano(0.5)}\r")
    assert emu.torque > 0
    send(emu, "1 LA 40\r1 M\r")
    assert emu.torque == 0.0 and query(emu, "position") == 40 and emu.tick == -1
    assert np.allclose(emu.state, [40 * 2 * np.pi / C] * 2 + [0, 0])
    send(emu, "1 V 100\r")  # velocity mode again: the next POS is tick 0
    query(emu, "position")
    assert emu.tick == 0 and emu.torque > 0
