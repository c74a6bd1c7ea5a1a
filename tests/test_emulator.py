"""The emulated controller and rig: protocol, physics against simulate_batch, faults, pty and TCP."""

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
from rest2rest.trials import protocol
from rest2rest.trials.emulator import EP_OFFSET, Emulator, Fault, add_arguments, from_args, parse_fault, serve_pty, serve_tcp
from rest2rest.errors import Rest2restError
from rest2rest.plant import PARAMETERS, Plant
from rest2rest.trials.protocol import STATUS_DISABLED, STATUS_ESTOP, ProtocolError, parse_reply
from rest2rest.simulation import simulate_batch
from rest2rest.trials.spread import Spread, draw

DT = 0.005
KT, UPA = 0.1, 1000.0  # N m/A, ANO units per A: ANO = u / KT * UPA
C = 8192
NOMINAL = Plant(J1=0.00214, J2=0.01129, k=1.585, fc=0.1190, fs=0.25, beta=0.001)
EXACT = Spread(model_error={p: 0.0 for p in PARAMETERS}, friction_drift=0.0, ripple_amplitude=0.0,
               clock_scale=0.0, clock_jitter=0.0)
PROFILE = [0.4] * 8 + [0.0] * 80  # N m: break loose, slide, stick by friction while disk 2 rings


def emulator(spread=EXACT, **kw) -> Emulator:
    kw = {"count": 5, "seed": 7, "dt": DT, "kt": KT, "units_per_amp": UPA, **kw}
    return Emulator(NOMINAL, spread, **kw)


def send(emu: Emulator, text: str, now: float = 0.0) -> list[bytes]:
    return [data for _, data in emu.handle(text.encode("ascii"), now)]


def query(emu: Emulator, name: str, now: float = 0.0) -> int:
    (reply,) = send(emu, f"1 {protocol.COMMANDS[name].mnemonic}\r", now)
    return parse_reply(reply, name)


def ano(u: float) -> int:
    return round(u / KT * UPA)


def applied(u: float) -> float:
    """The torque the emulator applies for a commanded u (its own float arithmetic), N m."""
    return ano(u) / UPA * KT


def run_profile(emu: Emulator, profile, nows=None) -> np.ndarray:
    """A driver's loop: per tick POS, EP, then the torque command; (ticks, 2) counts [POS, EP]."""
    send(emu, "1 HO\r1 EN\r1 V 5000\r")  # HO: a trial starts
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
    assert send(emu, "1 ST\r1 POS\r1 EP\r") == [b"\r\n0001 0100\r\n", b"\r\n0001 00000000\r\n",
                                                 b"\r\n0001 0001E240\r\n"]
    send(emu, "1 LA -5\r1 M\r")
    assert send(emu, "1 POS\r1 EP\r") == [b"\r\n0001 FFFFFFFB\r\n", b"\r\n0001 0001E23B\r\n"]
    assert np.allclose(emu.state, [-5 * 2 * np.pi / C] * 2 + [0, 0])
    send(emu, "1 HO 500\r")
    assert query(emu, "position") == 500 and query(emu, "external_position") == EP_OFFSET - 5
    send(emu, "1 HO\r")
    assert query(emu, "position") == 0
    send(emu, "1 HO\r1 EN\r")
    assert send(emu, "1 ST\r") == [b"\r\n0001 0000\r\n"]
    assert emu.trial == 2 and emu.tick == -1  # each of the three HO started a trial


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
    bad = ["1 FOO", "1 POS 3", "1 EN 1", "1 V", "1 ANO -1", "hello", "1 V x", "1 M", "\xff"]
    for line in bad:
        assert emu.handle(line.encode("latin-1") + b"\r", 0.0) == []
    assert len(capsys.readouterr().err.strip().splitlines()) == len(bad)
    assert send(emu, "2 POS\r2 EN\r") == [] and not emu.enabled
    assert capsys.readouterr().err == ""  # another node's traffic is not an error
    assert len(emu.transcript) == len(bad) + 2


def test_torque_from_velocity_sign_and_current_limit():
    emu = emulator()
    send(emu, "1 V -3000\r1 ANO 2500\r")
    assert emu.torque == 0.0  # drive off
    send(emu, "1 EN\r1 SM 200\r")
    assert emu.torque == pytest.approx(-0.25)
    send(emu, "1 V 0\r")
    assert emu.torque == 0.0


def test_bad_construction():
    with pytest.raises(Rest2restError, match="kt"):
        emulator(kt=0.0)
    with pytest.raises(Rest2restError, match="clock"):
        emulator(clock="wall")
    with pytest.raises(Rest2restError, match="count"):
        emulator(count=0)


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
        send(emu, "1 DI\r1 HO\r1 EN\r")
    assert emu.trial == 6 and emu.plant == Plant(**{p: float(d.plants[p][1]) for p in PARAMETERS})


def test_realtime_torque_takes_effect_at_arrival():
    emu = emulator(clock="realtime")
    u = 0.5
    send(emu, "1 HO\r1 EN\r", 0.0)
    send(emu, f"1 V 100\r1 ANO {ano(u)}\r", 0.0)
    send(emu, "1 POS\r", 0.01)
    send(emu, "1 ANO 0\r", 0.02)
    send(emu, "1 ST\r", 0.02)  # a zero interval is skipped
    send(emu, "1 POS\r", 0.035)
    out = simulate_batch([NOMINAL], [applied(u), applied(u), 0.0], 0.01, 0.0, intervals=[[0.01, 0.01, 0.015]])
    assert np.allclose(emu.state, [out[name][0, -1] for name in ("th1", "th2", "w1", "w2")], rtol=1e-9, atol=1e-12)
    assert emu.tick == 1


# --------------------------------------------------------------------------- faults


def tick(emu: Emulator) -> list[tuple[float, bytes]]:
    return emu.handle(b"1 POS\r1 EP\r1 ST\r", 0.0)


def test_drop_fires_once():
    emu = emulator(faults=[Fault("drop", 0, 2)])
    send(emu, "1 HO\r1 EN\r")
    replies = [tick(emu) for _ in range(4)]
    assert [len(r) for r in replies] == [3, 3, 1, 3]  # tick 2: only ST answered
    send(emu, "1 DI\r1 HO\r1 EN\r")
    assert [len(tick(emu)) for _ in range(4)] == [3, 3, 3, 3]


@pytest.mark.parametrize("kind", ["garbage", "short"])
def test_garbled_position_reply(kind):
    emu = emulator(faults=[Fault(kind, 0, 1)])
    send(emu, "1 HO\r1 EN\r")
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
    send(emu, "1 HO\r1 EN\r")
    assert [d for d, _ in tick(emu)] == [0.0] * 3
    assert [d for d, _ in tick(emu)] == [0.2] * 3
    assert [d for d, _ in tick(emu)] == [0.05] * 3
    assert [d for d, _ in tick(emu)] == [0.0] * 3


def test_estop_until_di(capsys):
    emu = emulator(faults=[Fault("estop", 0, 2)])
    send(emu, f"1 HO\r1 EN\r1 V 100\r1 ANO {ano(0.5)}\r")
    tick(emu), tick(emu)
    assert emu.state[2] > 0
    (_, _), (_, _), (_, st) = tick(emu)
    assert parse_reply(st, "status") == STATUS_DISABLED | STATUS_ESTOP
    assert emu.estop and emu.torque == 0.0 and np.all(emu.state[2:] == 0) and emu.state[1] == emu.state[0]
    send(emu, "1 EN\r")
    assert not emu.enabled and emu.trial == 0 and "e-stop" in capsys.readouterr().err
    send(emu, "1 DI\r")
    assert query(emu, "status") == STATUS_DISABLED and not emu.estop
    send(emu, "1 HO\r1 EN\r")
    assert emu.enabled and emu.trial == 1 and query(emu, "status") == 0


def test_disconnect_then_reconnect():
    emu = emulator(faults=[Fault("disconnect", 0, 1)])
    send(emu, "1 HO\r1 EN\r")
    assert len(tick(emu)) == 3
    assert tick(emu) == [] and emu.disconnected
    assert send(emu, "1 ST\r") == []
    emu.reconnect()
    assert not emu.disconnected and len(tick(emu)) == 3


@pytest.mark.parametrize("fault, jump", [(Fault("glitch", 0, 1, -500.0), -500), (Fault("glitch", 0, 1), 1000)])
def test_glitch_jumps_ep_from_that_tick_on(fault, jump):
    emu = emulator(faults=[fault])
    send(emu, "1 HO\r1 EN\r")  # no torque: nothing moves
    eps = [parse_reply(tick(emu)[1][1], "external_position") for _ in range(4)]
    assert eps == [EP_OFFSET, EP_OFFSET + jump, EP_OFFSET + jump, EP_OFFSET + jump]


def test_parse_fault():
    assert parse_fault("drop@0:3") == Fault("drop", 0, 3)
    assert parse_fault("delay@2:10=0.5") == Fault("delay", 2, 10, 0.5)
    assert parse_fault("glitch@1:0").amount == 1000
    for text in ("foo@1:2", "drop@1", "drop@1:2=3", "delay@0:1=-1", "glitch@0:1=1.5", "delay@0:1=abc", "drop@-1:2"):
        with pytest.raises(Rest2restError, match=text.replace("@", ".")):
            parse_fault(text)


# --------------------------------------------------------------------------- CLI and servers


def test_from_args(tmp_path):
    config = yaml.safe_load((Path(__file__).parents[1] / "config" / "config.yaml").read_text())
    config["trials"]["rig"] = {"node": 3, "torque": {"kt": KT, "units_per_amp": UPA}}
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(config))
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    emu = from_args(parser.parse_args(["--config", str(path), "--count", "3", "--fault", "drop@0:1", "--clock", "realtime"]))
    assert (emu.count, emu.clock, emu.kt, emu.node, emu.dt) == (3, "realtime", KT, 3, config["design"]["dt"])
    del config["trials"]["rig"]["torque"]["units_per_amp"]
    path.write_text(yaml.safe_dump(config))
    with pytest.raises(Rest2restError, match="trials.rig.torque.units_per_amp is missing"):
        from_args(parser.parse_args(["--config", str(path)]))


def serving(target, *args):
    """Run a server in a thread; (its announced address, the stop event, the thread)."""
    lines, stop = queue.Queue(), threading.Event()
    thread = threading.Thread(target=target, args=args, kwargs={"announce": lines.put, "stop": stop}, daemon=True)
    thread.start()
    return lines.get(timeout=5).split()[-1], stop, thread


def test_pty_server_survives_reopen_and_stops_on_disconnect():
    path, stop, thread = serving(serve_pty, emulator(faults=[Fault("disconnect", 0, 0)]))
    try:
        for _ in range(2):  # two sessions in a row
            with serial.serial_for_url(path, baudrate=115200, timeout=0.5) as port:
                port.write(b"1 POS\r")
                assert port.read(protocol.reply_size("position")) == protocol.reply_bytes("position", 0)
        with serial.serial_for_url(path, baudrate=115200, timeout=0.5) as port:
            port.write(b"1 HO\r1 EN\r1 POS\r")
            thread.join(timeout=5)
            assert not thread.is_alive()
    finally:
        stop.set()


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
        assert session(b"1 HO\r1 EN\r1 POS\r", 17) == b""  # the fault closes the connection
        assert session(b"1 ST\r", 13) == protocol.reply_bytes("status", 0)  # next client, state kept
    finally:
        stop.set()
        thread.join(timeout=5)


def test_a_position_move_holds_the_disks_with_no_torque_and_no_ticks():
    emu = emulator()
    send(emu, f"1 HO\r1 V 100\r1 ANO {ano(0.5)}\r1 EN\r")
    assert emu.torque > 0
    send(emu, "1 LA 40\r1 M\r")
    assert emu.torque == 0.0 and query(emu, "position") == 40 and emu.tick == -1
    assert np.allclose(emu.state, [40 * 2 * np.pi / C] * 2 + [0, 0])
    send(emu, "1 V 100\r")  # velocity mode again: the next POS is tick 0
    query(emu, "position")
    assert emu.tick == 0 and emu.torque > 0
