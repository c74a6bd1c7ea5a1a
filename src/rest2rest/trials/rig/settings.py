"""The rig's settings (config trials.rig), its torque calibration (ANO codes) and the bandwidth
budget of a tick on each serial link, checked at load and again with the link probe's latencies."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from ...encoder import COUNTS_PER_REV, MIN_COUNTS_PER_REV
from ...errors import Rest2restError
from ...pairs import parse_pairs
from .. import counter as counter_protocol
from ..protocol import EPICS_ANO, CurrentMap, command_bytes, tick_time

ENCODERS = ("position", "external_position")  # disk 1, disk 2 through the controller
BUDGET = 0.9  # a tick's exchange may use this fraction of dt; the rest is the OS's scheduling slack
STANDARD_BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
SEEN_BAUDS = (9600, 19200)  # the controller baud rates the public drivers show
BETWEEN = ("prompt", "home", "none")
SOURCES = ("controller", "counter")


@dataclass(frozen=True)
class RigSettings:
    """The rig's serial links, torque calibration and fault limits (config trials.rig, config/README.md).

    port: pyserial URL of the controller (/dev/ttyUSB0, socket://host:port, the emulator's pty).
    baud: bit/s.  node: controller node number.  timeout: s, on every read and write.
    reply_latency: s, the controller's turnaround per query, for the budget at load (the link probe
    measures it before each batch).  sd: SD value sent before the probe (reply delay in 500 us
    units), None: left as the controller has it.  status_every: read the status word every this many
    ticks (0: only before each trial and at its end).  late_tolerance: fraction of dt a burst may go
    out after its deadline.  max_late_ticks: late ticks a trial may have.  max_speed: rad/s; an
    encoder step above max_speed x dt in one tick is a jump.  between: prompt (the operator returns
    the rig, then presses Enter), home (a position move back to the previous trial's start) or none.
    probe_rounds: rounds of the link probe (each a POS, an EP and an ST round trip).  rt_priority:
    SCHED_FIFO priority of the loop where permitted (0: none).  encoder_source: controller (POS, EP)
    or counter (a separate quadrature counter on counter_port at counter_baud, whose turnaround is
    counter_latency s).  kt: N m/A.  ano_amps, ano_codes, ano_zero: the ANO calibration (CurrentMap).
    max_current: A, refused above.  home_current: A, the current limit of the homing move.
    velocity: rpm of the saturating velocity command.  pwm_limit: SM value.  counts_per_rev: encoder counts/rev.
    """

    port: str
    baud: int = 19200
    node: int = 1
    timeout: float = 0.1
    reply_latency: float = 0.033
    sd: int | None = None
    status_every: int = 0
    late_tolerance: float = 0.2
    max_late_ticks: int = 3
    max_speed: float = 100.0
    between: str = "prompt"
    probe_rounds: int = 100
    rt_priority: int = 50
    encoder_source: str = "controller"
    counter_port: str = "/dev/ttyUSB1"
    counter_baud: int = 115200
    counter_latency: float = 1e-4
    kt: float = 0.0375
    ano_amps: tuple[float, ...] = EPICS_ANO.amps
    ano_codes: tuple[float, ...] = EPICS_ANO.codes
    ano_zero: int = EPICS_ANO.zero
    max_current: float = 2.3
    home_current: float = 2.0
    velocity: int = 10000
    pwm_limit: int = 1000
    counts_per_rev: int = COUNTS_PER_REV

    def __post_init__(self) -> None:
        object.__setattr__(self, "ano_amps", tuple(float(a) for a in self.ano_amps))
        object.__setattr__(self, "ano_codes", tuple(float(c) for c in self.ano_codes))
        for name in ("timeout", "kt", "max_current", "home_current", "max_speed", "late_tolerance"):
            if not getattr(self, name) > 0:
                raise Rest2restError(f"trials.rig.{name}: must be > 0, got {getattr(self, name)!r}")
        for name, (lo, hi) in _BOUNDS.items():  # the schema's bounds, for the CLI's --rig as for the config
            if not lo <= getattr(self, name) <= hi:
                bounds = f">= {lo}" if hi == math.inf else f"in [{lo}, {hi}]"
                raise Rest2restError(f"trials.rig.{name}: must be {bounds}, got {getattr(self, name)!r}")
        if self.sd is not None and self.sd < 0:
            raise Rest2restError(f"trials.rig.sd: must be >= 0 or null, got {self.sd!r}")
        if self.between not in BETWEEN:
            raise Rest2restError(f"trials.rig.between: must be one of {', '.join(BETWEEN)}, got {self.between!r}")
        if self.encoder_source not in SOURCES:
            raise Rest2restError(f"trials.rig.encoders.source: must be one of {', '.join(SOURCES)}, "
                                 f"got {self.encoder_source!r}")
        if self.encoder_source == "counter" and not self.counter_port:
            raise Rest2restError("trials.rig.encoders.port: the counter's pyserial URL is required with source: counter")
        ano = self.current_map  # checks the table
        if self.home_current > min(self.max_current, ano.hi) or self.home_current < ano.lo:
            raise Rest2restError(f"trials.rig.torque.home_current: {self.home_current:g} A is outside "
                                 f"{ano.lo:g} .. {min(self.max_current, ano.hi):g} A (the ANO table's range, "
                                 f"at most max_current = {self.max_current:g} A)")

    @property
    def current_map(self) -> CurrentMap:
        return CurrentMap(amps=self.ano_amps, codes=self.ano_codes, zero=self.ano_zero)

    @property
    def zero_code(self) -> int:
        """The ANO code of zero current: the motor-off value, sent before every DI."""
        return int(self.ano_zero)

    @classmethod
    def from_config(cls, rig: dict, counts_per_rev: int) -> "RigSettings":
        """From the config's trials.rig mapping (encoders and torque nested) and identification.counts_per_rev."""
        flat = {k: v for k, v in rig.items() if k not in ("torque", "encoders")}
        enc = rig["encoders"]
        torque = {k: v for k, v in rig["torque"].items() if k != "ano"}
        ano = rig["torque"]["ano"]
        return cls(**flat, encoder_source=enc["source"], counter_port=enc["port"], counter_baud=enc["baud"],
                   counter_latency=enc["reply_latency"], **torque, ano_amps=tuple(ano["amps"]),
                   ano_codes=tuple(ano["codes"]), ano_zero=ano["zero"], counts_per_rev=counts_per_rev)

    @classmethod
    def from_pairs(cls, items: list[str]) -> "RigSettings":
        """From KEY=VALUE strings (the CLI's --rig), each value converted to its field's type
        (a tuple as comma-separated numbers, an optional integer as None or a number)."""
        types = {f.name: f.type for f in fields(cls)}
        convert = {"int": int, "float": float, "str": str, "int | None": _optional_int,
                   "tuple[float, ...]": lambda text: tuple(float(x) for x in text.split(","))}
        values = parse_pairs(items, "--rig", {name: convert[t] for name, t in types.items()}, expected=types)
        if "port" not in values:
            raise Rest2restError("--rig: port=URL is required")
        return cls(**values)

    def as_pairs(self) -> list[str]:
        """The KEY=VALUE strings from_pairs reads back to these settings, sorted by key."""
        out = []
        for name, value in sorted(asdict(self).items()):
            if value is None:
                continue
            text = ",".join(repr(float(x)) for x in value) if isinstance(value, tuple) else str(value)
            out.append(f"{name}={text}")
        return out

    @property
    def journal_settings(self) -> dict:
        """What shapes a trial's data: a change starts a new journal instead of resuming an old one."""
        return {k: getattr(self, k) for k in ("kt", "ano_amps", "ano_codes", "ano_zero", "velocity", "pwm_limit",
                                              "counts_per_rev")}


# Closed bounds of RigSettings fields (config/README.md; the schema states the same).
_BOUNDS = {"baud": (300, math.inf), "counter_baud": (300, math.inf), "node": (0, 9999), "timeout": (0, 10),
           "reply_latency": (0, 1), "counter_latency": (0, 1), "status_every": (0, math.inf),
           "late_tolerance": (0, 1), "max_late_ticks": (0, math.inf), "probe_rounds": (1, 10000),
           "rt_priority": (0, 99), "ano_zero": (0, math.inf), "velocity": (1, math.inf), "pwm_limit": (0, math.inf),
           "counts_per_rev": (MIN_COUNTS_PER_REV, math.inf)}


def _optional_int(text: str) -> int | None:
    return None if text in ("", "None", "null") else int(text)


# --------------------------------------------------------------------------- torque


def current_units(u, s: RigSettings) -> np.ndarray:
    """Signed ANO codes for torques u (N m): sign(u) x the code of |u| / kt, and 0 for a torque whose
    code is the zero-current code (the tick sends that code)."""
    u = np.asarray(u, dtype=float)
    codes = s.current_map.code(np.abs(u) / s.kt)
    return np.where(codes <= s.zero_code, 0, np.where(u < 0, -codes, codes)).astype(np.int64)


def units_torque(units, s: RigSettings) -> np.ndarray:
    """The torque (N m) signed ANO codes give: sign x kt x the current of the code (0 for 0)."""
    units = np.asarray(units, dtype=np.int64)
    return np.sign(units) * s.kt * s.current_map.current(np.abs(units))


def check_current(s: RigSettings, peak: float, what: str) -> None:
    """Refuse a peak current (A) outside the ANO table's range or above max_current, saying which
    current is needed and which range the table covers."""
    ano = s.current_map
    need = f"{what} needs {peak:.4g} A at kt = {s.kt:g} N m/A"
    if peak > ano.hi:
        raise Rest2restError(f"{need}; the ANO table (trials.rig.torque.ano) covers {ano.describe()} only: "
                             f"calibrate it further, or use a motor or gearing with a larger kt")
    if peak > s.max_current:
        raise Rest2restError(f"{need}, more than trials.rig.torque.max_current = {s.max_current:g} A")
    if 0 < peak < ano.lo:
        raise Rest2restError(f"{need}, below the ANO table's range {ano.describe()}")


def torque_plan(u, n_ticks: int, s: RigSettings) -> np.ndarray:
    """Signed ANO codes of every tick: the profile u (N m), then 0 through the settle window.
    A profile whose peak current is outside the ANO table's range is refused (before any port opens)."""
    u = np.asarray(u, dtype=float)
    check_current(s, float(np.abs(u).max(initial=0.0)) / s.kt, f"profile: |u| up to {np.abs(u).max(initial=0):.4g} N m")
    units = current_units(u, s)
    return np.concatenate([units, np.zeros(n_ticks - units.size, np.int64)])


# --------------------------------------------------------------------------- the bandwidth budget


def tick_queries(j: int, s: RigSettings) -> list[str]:
    """The controller queries of tick j: both encoders (source controller), and the status word
    every status_every ticks."""
    return (list(ENCODERS) if s.encoder_source == "controller" else []) + \
        (["status"] if s.status_every and j % s.status_every == 0 else [])


COUNTER_EXCHANGE = (len(counter_protocol.QUERY), counter_protocol.REPLY_SIZE)


def tick_needs(s: RigSettings) -> dict[str, float]:
    """Seconds the worst tick takes on each link: the controller's (its queries, and the torque
    commands with the longest current limit and a reversal), and the counter's if it is used."""
    most = int(s.current_map.code(min(s.max_current, s.current_map.hi)))
    torque = len(command_bytes("velocity", -abs(s.velocity), s.node)) + len(command_bytes("current_limit", most, s.node))
    queries = (list(ENCODERS) if s.encoder_source == "controller" else []) + (["status"] if s.status_every else [])
    need = {"controller": tick_time(s.baud, queries, torque, s.reply_latency, s.node)}
    if s.encoder_source == "counter":
        need["counter"] = tick_time(s.counter_baud, [COUNTER_EXCHANGE], 0, s.counter_latency)
    return need


def _fits(s: RigSettings, dt: float) -> bool:
    return all(t <= min(BUDGET * dt, s.timeout) for t in tick_needs(s).values())


def _latency_that_fits(s: RigSettings, dt: float) -> float | None:
    """The largest controller reply latency (s) with which every link fits, None if none does."""
    if not _fits(replace(s, reply_latency=0.0), dt):
        return None
    lo, hi = 0.0, s.reply_latency
    for _ in range(40):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _fits(replace(s, reply_latency=mid), dt) else (lo, mid)
    return lo


def check_budget(s: RigSettings, dt: float, measured: bool = False) -> dict:
    """Refuse links that cannot exchange one tick within BUDGET x dt (each link on its own), and say
    what would work; returns each link's need (ms) and the limit.  measured: the latencies in s come
    from the link probe (the message says so)."""
    need = tick_needs(s)
    limit = BUDGET * dt
    for link, t in need.items():
        baud = s.baud if link == "controller" else s.counter_baud
        if t <= limit:
            if s.timeout < t:
                raise Rest2restError(f"trials.rig.timeout: {s.timeout * 1e3:g} ms is shorter than a tick's exchange, "
                                     f"{t * 1e3:.2f} ms on the {link} link at {baud} baud")
            continue
        latency = s.reply_latency if link == "controller" else s.counter_latency
        how = f"{'measured' if measured else 'assumed'} reply latency {latency * 1e3:.3g} ms"
        key = "trials.rig.baud" if link == "controller" else "trials.rig.encoders.baud"
        raise Rest2restError(
            f"{key}: a tick needs {t * 1e3:.2f} ms on the {link} link at {baud} baud ({how}), more than "
            f"{BUDGET:.0%} of dt = {dt * 1e3:g} ms; would work: {' or '.join(_fixes(s, dt, link, t))}")
    return {"dt_ms": dt * 1e3, "limit_ms": limit * 1e3, **{f"{k}_ms": v * 1e3 for k, v in need.items()}}


def _fixes(s: RigSettings, dt: float, link: str, need: float) -> list[str]:
    fixes = []
    if link == "controller":
        for b in STANDARD_BAUDS:
            if b > s.baud and _fits(replace(s, baud=b), dt):
                fixes.append(f"{b} baud" + ("" if b in SEEN_BAUDS else " (no public source shows the controller "
                                                                      f"above {max(SEEN_BAUDS)})"))
                break
        if s.status_every and _fits(replace(s, status_every=0), dt):
            fixes.append("status_every: 0 (status only before each trial and at its end)")
        if s.encoder_source == "controller" and _fits(replace(s, encoder_source="counter"), dt):
            fixes.append("encoders.source: counter (a separate encoder counter; the controller link then carries "
                         "only the torque commands)")
        fitting = _latency_that_fits(s, dt) if s.reply_latency > 0 else None
        if fitting is not None:
            fixes.append(f"a reply latency <= {fitting * 1e3:.2f} ms (SD sets the controller's reply delay)")
    else:
        for b in STANDARD_BAUDS:
            if b > s.counter_baud and _fits(replace(s, counter_baud=b), dt):
                fixes.append(f"encoders.baud: {b}")
                break
    fixes.append(f"dt >= {need / BUDGET * 1e3:.2f} ms" + (f" with timeout >= {need * 1e3:.2f} ms" if s.timeout < need else ""))
    return fixes


def check_config(rig: dict, counts_per_rev: int, dt: float, umax: float) -> None:
    """The config's trials.rig at load: its settings, design.umax within the ANO table's range (the
    largest torque any design may ask for), and the bandwidth budget with the configured latencies."""
    s = RigSettings.from_config(rig, counts_per_rev)
    try:
        check_current(s, umax / s.kt, f"design.umax = {umax:g} N m")
    except Rest2restError as exc:
        raise Rest2restError(f"trials.rig.torque: {exc}") from None
    check_budget(s, dt)


