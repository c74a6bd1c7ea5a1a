"""The two-mass torsional oscillator: parameters, linear models and their exact ZOH sampling.

State order for the design model: x = [th1, th2, w1, w2] (rad, rad, rad/s, rad/s).
A model robust to parameters p (SENSITIVE: k, J1, J2) appends one sensitivity per p to the
positions and its rate to the rates: [th1, th2, s..., w1, w2, s'...].  For k it is the paper's
s2 = d th2 / d k (rad per N m/rad; s1 = -(J2/J1) s2); for J1, J2 the sensitivity of the twist,
q = d (th1 - th2) / d J (rad per kg m^2): docs/method.md derives both.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .errors import Rest2restError

PARAMETERS = ("J1", "J2", "k", "fc", "fs", "beta")
UNITS = {"J1": "kg m^2", "J2": "kg m^2", "k": "N m/rad", "fc": "N m", "fs": "N m", "beta": "N m s/rad"}
# The order the pages and figures show parameters in: k first (the robust LP's parameter), then
# friction and the inertias.
DISPLAY_ORDER = ("k", "fc", "fs", "J1", "J2", "beta")


def display_order(names) -> list[str]:
    """The distinct names in DISPLAY_ORDER, any others after them in alphabetical order."""
    names = set(names)
    return [p for p in DISPLAY_ORDER if p in names] + sorted(names - set(DISPLAY_ORDER))


# The largest magnitude of a plant parameter, SI units: far beyond any bench rig, and small enough
# that the products a design or simulation forms (J1 + J2, xf J, tf / dt) stay finite and sized.
MAX_PARAMETER = 1e12


@dataclass(frozen=True)
class Plant:
    """Physical parameters.

    J1, J2: inertias of disk 1 (motor, brake) and disk 2, kg m^2.
    k: spring stiffness, N m/rad.  fc: Coulomb (sliding) friction, N m.
    fs: static (breakaway) friction, N m.  beta: viscous damping of the spring, N m s/rad.
    """

    J1: float
    J2: float
    k: float
    fc: float
    fs: float
    beta: float = 0.0

    def __post_init__(self) -> None:
        for name in PARAMETERS:
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
                raise Rest2restError(f"plant.{name}: must be a finite number, got {value!r}")
            if abs(value) > MAX_PARAMETER:
                raise Rest2restError(f"plant.{name}: {value:g} is beyond {MAX_PARAMETER:g} (SI units), off any "
                                     "scale a design or simulation can work at")
        for name in ("J1", "J2", "k"):
            if getattr(self, name) <= 0:
                raise Rest2restError(f"plant.{name}: must be > 0, got {getattr(self, name)}")
        for name in ("fc", "beta"):
            if getattr(self, name) < 0:
                raise Rest2restError(f"plant.{name}: must be >= 0, got {getattr(self, name)}")
        if self.fs < self.fc:
            raise Rest2restError(f"plant.fs: static friction {self.fs} must be >= Coulomb friction fc = {self.fc}")

    @classmethod
    def from_mapping(cls, values: dict, source: str | None = None) -> "Plant":
        """Build from a mapping with exactly the keys J1, J2, k, fc, fs, beta.

        Errors are prefixed with source (e.g. the file name) when given.
        """
        try:
            if not isinstance(values, dict):
                raise Rest2restError(f"expected a mapping of {', '.join(PARAMETERS)}")
            missing = [p for p in PARAMETERS if p not in values]
            extra = sorted(map(str, set(values) - set(PARAMETERS)))
            if missing:
                raise Rest2restError(f"plant: missing key(s) {', '.join(missing)}")
            if extra:
                raise Rest2restError(f"plant: unknown key(s) {', '.join(extra)}")
            return cls(**{p: values[p] for p in PARAMETERS})
        except Rest2restError as exc:
            raise Rest2restError(f"{source}: {exc}" if source else str(exc)) from None

    def as_dict(self) -> dict[str, float]:
        return {key: float(value) for key, value in asdict(self).items()}

    @property
    def omega(self) -> float:
        """Natural frequency of the flexible mode with disk 1 free, rad/s."""
        return math.sqrt(self.k * (1.0 / self.J1 + 1.0 / self.J2))

    def check_sampling(self, dt: float, samples: int, where: str) -> None:
        """Refuse a period dt (s) and a sample count that no design or simulation can mean (check_sampling)."""
        check_sampling(self.omega, dt, samples, where)


# The most samples a design or a simulated record may have: 100 s at 1 ms, or 1 s at 10 us.
MAX_SAMPLES = 100_000
# The most half periods of the flexible mode within one sample.  The exact simulator cuts a sample
# at every extremum of the mode's jerk, so a mode this fast costs it about MAX_HALF_PERIODS pieces
# per sample; the sampled design model of so stiff a spring is the rigid body's to within 1e-6.
MAX_HALF_PERIODS = 1000


def check_sampling(omega: float, dt: float, samples: int, where: str) -> None:
    """Refuse what cannot be meant, before a search or a simulation that could not finish: a flexible
    mode omega (rad/s) of more than MAX_HALF_PERIODS half periods per hold period dt (s) (a plant
    such as k = 1e300 or J1 = 1e-300 lands here), or more than MAX_SAMPLES samples (dt = 1e-9 s over
    a manoeuvre)."""
    if not omega * dt <= MAX_HALF_PERIODS * math.pi:
        raise Rest2restError(f"{where}: the flexible mode omega = {omega:.4g} rad/s rings {omega * dt / math.pi:.3g} half "
                             f"periods per sample of dt = {dt:g} s, more than the {MAX_HALF_PERIODS} a design or "
                             "simulation allows (a stiffness or inertia far off its scale?)")
    if samples > MAX_SAMPLES:
        raise Rest2restError(f"{where}: {samples} samples at dt = {dt:g} s exceed the {MAX_SAMPLES} a profile "
                             "or record may have")


# Table 1 of Kased & Singh (2010).  beta is not in Table 1: 0.001 N m s/rad is this project's
# value for the simulator (config/README.md); the design model has no damping.
TABLE1 = Plant(J1=0.00214, J2=0.01129, k=1.585, fc=0.1190, fs=0.25, beta=0.001)


def scaled_plants(model: Plant, factors: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Plant parameter arrays (T,) with each named parameter times its factors (T,); fs scales with fc.

    A point where fs would fall below fc (fs scaled alone) is refused, naming it."""
    size = np.broadcast_shapes(*(np.shape(f) for f in factors.values()))
    plants = {p: np.full(size, getattr(model, p), dtype=float) for p in PARAMETERS}
    for name, factor in factors.items():
        plants[name] = plants[name] * factor
        if name == "fc":
            plants["fs"] = plants["fs"] * factor
    bad = np.flatnonzero(plants["fs"] < plants["fc"])
    if bad.size:
        raise Rest2restError(f"grid: at {', '.join(f'{p} x {np.broadcast_to(f, size)[bad[0]]:g}' for p, f in factors.items())} "
                             f"fs = {plants['fs'][bad[0]]:.4g} N m falls below fc = {plants['fc'][bad[0]]:.4g} N m")
    return plants


SENSITIVE = ("k", "J1", "J2")  # the parameters a design can be made robust to, in state order


def design_matrices(plant: Plant, robust_to: tuple[str, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (A, B) of the design model (beta = 0, disk 1 sliding forward), x' = A x + B (u - fc),
    u and fc in N m, augmented with the sensitivities to robust_to (a subset of SENSITIVE, any order;
    the states follow SENSITIVE's order).  With r = th1 - th2 and mu = 1/J1 + 1/J2:

        k:  s2'' = r/J2 - k mu s2                       (s2 = d th2/d k)
        J1: q''  = -k mu q + (k/J1^2) r - (u - fc)/J1^2  (q = d r/d J1)
        J2: q''  = -k mu q + (k/J2^2) r                  (q = d r/d J2)
    """
    J1, J2, k = plant.J1, plant.J2, plant.k
    mu = 1.0 / J1 + 1.0 / J2
    sens = [p for p in SENSITIVE if p in robust_to]
    m = len(sens)
    half = 2 + m
    A = np.zeros((2 * half, 2 * half))
    B = np.zeros(2 * half)
    w1, w2 = half, half + 1
    for i in range(half):
        A[i, half + i] = 1.0  # positions' rates
    A[w1, :2] = [-k / J1, k / J1]
    A[w2, :2] = [k / J2, -k / J2]
    B[w1] = 1.0 / J1
    twist = np.array([1.0, -1.0])
    for i, p in enumerate(sens):
        rate = half + 2 + i
        A[rate, 2 + i] = -k * mu
        if p == "k":
            A[rate, :2] = twist / J2
        elif p == "J1":
            A[rate, :2] = twist * k / J1**2
            B[rate] = -1.0 / J1**2
        else:
            A[rate, :2] = twist * k / J2**2
    return A, B


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold sampling with period dt (s): x(j+1) = Ad x(j) + Bd v(j).

    Both come from one block exponential expm([[A, B], [0, 0]] dt).
    """

    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A
    M[:n, n] = B
    E = expm(M * dt)
    return E[:n, :n], E[:n, n]


# Taylor terms of `expm` after scaling to a 1-norm <= 1/2: the remainder is below 0.5^19 / 19! ~ 1e-23.
_EXPM_TERMS = 18


def expm(M: np.ndarray) -> np.ndarray:
    """exp(M) of a small square matrix by scaling and squaring a Taylor series, as exact as scipy's
    Pade form (to round-off) without importing scipy.linalg (a third of a small design's start-up)."""
    norm = float(np.abs(M).sum(axis=0).max())
    squarings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    X = M / 2.0**squarings
    term = E = np.eye(len(M))
    for k in range(1, _EXPM_TERMS + 1):
        term = term @ X / k
        E = E + term
    for _ in range(squarings):
        E = E @ E
    return E


def sensitivity_names(robust_to: tuple[str, ...]) -> tuple[str, ...]:
    """The sensitivity states of a model robust to robust_to: s2 for k, q_J1 / q_J2 for the inertias."""
    return tuple("s2" if p == "k" else f"q_{p}" for p in SENSITIVE if p in robust_to)


def state_names(robust_to: tuple[str, ...] = ()) -> tuple[str, ...]:
    """[th1, th2, sensitivities, w1, w2, their rates (name + "d")] of design_matrices(plant, robust_to)."""
    sens = sensitivity_names(robust_to)
    return ("th1", "th2", *sens, "w1", "w2", *(f"{s}d" for s in sens))
