"""The controller's and the encoder counter's serial links, and the link probe measured before a batch."""

from __future__ import annotations

import signal
import time
from dataclasses import replace

import numpy as np
import pandas as pd

from ...errors import Rest2restError
from .. import counter as counter_protocol
from .. import watchdog
from ..protocol import BITS_PER_BYTE, COMMANDS, EPICS_ANO, ProtocolError, command_bytes, exchange_bytes, parse_reply, \
    reply_size
from .settings import COUNTER_EXCHANGE, RigSettings

INTERRUPTS = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP, watchdog.PDEATHSIG}
PROBE_QUERIES = ("position", "external_position", "status")
TEXT_REPLY_MAX = 80  # bytes read at most for a text reply (FV)


class RigFault(Rest2restError):
    """A fault during a trial: `reason`, at `tick` (None before the first tick)."""

    def __init__(self, reason: str, tick: int | None = None):
        super().__init__(reason)
        self.reason, self.tick = reason, tick
        self.rows: pd.DataFrame | None = None  # the ticks logged before the fault
        self.disabled = True  # False: the disable command could not be sent (the port is gone)


# --------------------------------------------------------------------------- the links


class Link:
    """Commands and queries over the controller's open serial port (a pyserial Serial or anything
    with its write/read/reset_input_buffer).  Port errors become RigFault('port failed: ...').
    zero: the ANO code of zero current, sent before every DI."""

    def __init__(self, port, node: int = 1, zero: int = EPICS_ANO.zero):
        self.port, self.node, self.zero = port, node, int(zero)

    def send(self, payload: bytes) -> None:
        try:
            self.port.write(payload)
        except (OSError, ValueError) as exc:  # SerialException is an OSError; ValueError: closed port
            raise RigFault(f"port failed on write: {exc}") from None

    def replies(self, names: list[str]) -> list[int]:
        """The values of the replies to `names`, read as one block: a reply carries no name, so a
        missing one would shift the others onto the wrong queries; counting the bytes cannot."""
        sizes = [reply_size(n) for n in names]
        try:
            data = self.port.read(sum(sizes))
        except (OSError, ValueError) as exc:
            raise RigFault(f"port failed on read: {exc}") from None
        what = ", ".join(names)
        if not data:
            raise RigFault(f"no reply to {what} (timeout)")
        if len(data) < sum(sizes):
            raise RigFault(f"short reply to {what}: {len(data)} of {sum(sizes)} bytes (a reply missing or cut)")
        values, start = [], 0
        for name, size in zip(names, sizes):
            try:
                values.append(parse_reply(data[start:start + size], name, self.node))
            except ProtocolError as exc:
                raise RigFault(str(exc)) from None
            start += size
        return values

    def flush(self) -> None:
        """Drop whatever the port has received and not been read."""
        try:
            self.port.reset_input_buffer()
        except (OSError, ValueError) as exc:
            raise RigFault(f"port failed: {exc}") from None

    def command(self, name: str, arg: int | None = None) -> None:
        self.send(command_bytes(name, arg, self.node))

    def query(self, *names: str) -> list[int]:
        self.send(b"".join(command_bytes(n, None, self.node) for n in names))
        return self.replies(list(names))

    def optional_query(self, name: str) -> int | None:
        """A query whose answer is informative only (SR): None, not a fault, if it gets no valid reply."""
        try:
            return self.query(name)[0]
        except RigFault:
            self.flush()
            return None

    def text_query(self, name: str) -> str | None:
        """A query with a text reply (FV): the reply's text after the node number, None without a reply.
        Read byte by byte up to the closing CR LF (its length is not documented)."""
        try:
            self.send(command_bytes(name, None, self.node))
            data = b""
            while len(data) < TEXT_REPLY_MAX:
                chunk = self.port.read(1)
                if not chunk:
                    break
                data += chunk
                if len(data) > 2 and data.endswith(b"\r\n"):
                    break
        except (OSError, ValueError, RigFault):
            return None
        text = data.decode("ascii", errors="replace").strip()
        head, _, rest = text.partition(" ")
        return (rest if head.isdigit() and rest else text) or None

    def disable(self) -> bool:
        """Motor off: zero-current limit and disable; False if the port no longer takes it.

        Ctrl-C, SIGTERM, SIGHUP and the watchdog's PDEATHSIG are held off meanwhile (a second
        Ctrl-C, or Snakemake's SIGTERM after it, must not cut this short; they arrive once it is
        sent).  The leading CR ends any command line an interrupted write left half sent."""
        held = signal.pthread_sigmask(signal.SIG_BLOCK, INTERRUPTS)
        try:
            self.send(b"\r" + command_bytes("current_limit", self.zero, self.node) + command_bytes("disable", None, self.node))
            return True
        except RigFault:
            return False
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)


class CounterLink:
    """The separate encoder counter (counter.py) over its own open port; faults name the counter."""

    def __init__(self, port):
        self.port = port

    def send_query(self) -> None:
        try:
            self.port.write(counter_protocol.QUERY)
        except (OSError, ValueError) as exc:
            raise RigFault(f"counter: port failed on write: {exc}") from None

    def read_reply(self) -> tuple[int, int]:
        try:
            data = self.port.read(counter_protocol.REPLY_SIZE)
        except (OSError, ValueError) as exc:
            raise RigFault(f"counter: port failed on read: {exc}") from None
        if not data:
            raise RigFault("counter: no reply (timeout)")
        try:
            return counter_protocol.parse_reply(data)
        except ProtocolError as exc:
            raise RigFault(str(exc)) from None

    def query(self) -> list[int]:
        self.send_query()
        return list(self.read_reply())

    def flush(self) -> None:
        try:
            self.port.reset_input_buffer()
        except (OSError, ValueError) as exc:
            raise RigFault(f"counter: port failed: {exc}") from None


def open_port(url: str, baud: int, timeout: float):
    """The serial port at url (serial_for_url: device, socket://, loop://), timeouts on read and write."""
    import serial

    try:
        return serial.serial_for_url(url, baudrate=baud, timeout=timeout, write_timeout=timeout)
    except (OSError, ValueError) as exc:
        raise Rest2restError(f"cannot open {url!r}: {exc}") from None


# --------------------------------------------------------------------------- the link probe


def _quantiles(seconds) -> dict:
    ms = np.asarray(seconds, dtype=float) * 1e3
    return {"median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max())}


def probe_link(link: Link, s: RigSettings, counter: CounterLink | None = None, clock=time.perf_counter) -> dict:
    """Measure the links with the motor off: probe_rounds rounds of POS, EP and ST round trips on the
    controller (and as many counter queries), the firmware reply (FV) and the sample period (SR).
    The reply latency of each round trip is its time less the wire time of its bytes at the baud
    rate (the pty of the emulator has no wire time, so that difference is clipped at 0).  RigFault if
    a probe query fails."""
    link.flush()
    link.disable()  # whatever a previous session left on
    if s.sd is not None:
        link.command("reply_delay", s.sd)
    byte = BITS_PER_BYTE / s.baud
    trips = {q: [] for q in PROBE_QUERIES}
    excess = []
    for _ in range(s.probe_rounds):
        for q in PROBE_QUERIES:
            t0 = clock()
            try:
                link.query(q)
            except RigFault as exc:
                raise RigFault(f"link probe: {exc.reason}") from None
            trip = clock() - t0
            trips[q].append(trip)
            excess.append(trip - sum(exchange_bytes(q, s.node)) * byte)
    every = [t for q in PROBE_QUERIES for t in trips[q]]
    controller = {"baud": s.baud, "round_trips": len(every), **_quantiles(every),
                  "latency_p99_ms": max(0.0, float(np.percentile(excess, 99))) * 1e3,
                  "per_query": {COMMANDS[q].mnemonic: _quantiles(trips[q]) for q in PROBE_QUERIES}}
    out = {"controller": controller, "firmware": link.text_query("firmware"),
           "sample_period_us": link.optional_query("sample_period"), "counter": None}
    link.flush()
    if counter is not None:
        counter.flush()
        cbyte = BITS_PER_BYTE / s.counter_baud
        ctrips = []
        for _ in range(s.probe_rounds):
            t0 = clock()
            try:
                counter.query()
            except RigFault as exc:
                raise RigFault(f"link probe: {exc.reason}") from None
            ctrips.append(clock() - t0)
        cexcess = np.asarray(ctrips) - sum(COUNTER_EXCHANGE) * cbyte
        out["counter"] = {"baud": s.counter_baud, "round_trips": len(ctrips), **_quantiles(ctrips),
                          "latency_p99_ms": max(0.0, float(np.percentile(cexcess, 99))) * 1e3}
    return out


def measured_settings(s: RigSettings, probe: dict) -> RigSettings:
    """The settings with the probe's p99 reply latencies in place of the configured ones."""
    changes = {"reply_latency": probe["controller"]["latency_p99_ms"] / 1e3}
    if probe.get("counter"):
        changes["counter_latency"] = probe["counter"]["latency_p99_ms"] / 1e3
    return replace(s, **changes)


def link_summary(meta: dict) -> dict:
    """One row about a rig batch's links and scheduling, for the report: the last run's probe."""
    probe, rt = meta.get("link_probe") or {}, meta.get("realtime") or {}
    c, k = probe.get("controller") or {}, probe.get("counter") or {}
    row = {"encoders": (meta.get("rig") or {}).get("encoder_source"), "baud": c.get("baud"),
            "round trips": c.get("round_trips"), "round trip median (ms)": c.get("median_ms"),
            "round trip p99 (ms)": c.get("p99_ms"), "reply latency p99 (ms)": c.get("latency_p99_ms"),
            "FV": probe.get("firmware"), "SR (us)": probe.get("sample_period_us"),
            "counter p99 (ms)": k.get("p99_ms"), "SCHED_FIFO": rt.get("sched_fifo"), "memory locked": rt.get("mlock"),
            "timing": "recorded, not enforced (lock-step clock)" if probe.get("lockstep") else "enforced"}
    return {name: "n/a" if value is None else value for name, value in row.items()}


