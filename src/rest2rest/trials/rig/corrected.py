"""A trial with corrections on the rig (config trials.correction, docs/method.md section 11).

The first move's ticks, then zero-torque ticks reading POS and EP until disk 1 has read one count
for the observation window (a RigFault if it has not within `settle` s of the move's end); then,
with no tick due, the estimate and the correction LP (trials/moves.py, the sim backend's
functions) in the process that holds the port, timed on the wall clock; then the zero-torque
ticks of the solve wait (trials.correction.wait) and the correction's ticks, on the same tick clock as the
sim backend's samples (trials/sim.py corrected_samples).  A solve that fails or takes longer than
the wait is a RigFault (on a lock-step controller a late solve is recorded, not enforced);
a correction the stop rule or the LP turns down ends the corrections, not the trial.
"""

from __future__ import annotations

import gc
from dataclasses import dataclass, replace

import numpy as np

from ...encoder import rad_per_count
from ...errors import Rest2restError
from ...plant import Plant
from ..correction import Correction
from ..moves import estimate_fc, landing_stop, next_move, stick_sample, window_estimate
from ..sim import corrected_samples
from .link import RigFault
from .settings import RigSettings, check_current, current_units, units_torque


@dataclass(frozen=True)
class CorrectedPlan:
    """What every corrected trial of a batch shares: the first move u0 (N m), the design's metadata,
    the model plant the corrections start from, trials.correction, the settle window (s) and the rig."""

    u0: np.ndarray
    design_meta: dict
    nominal: Plant
    corr: Correction
    settle: float
    s: RigSettings

    def check(self) -> None:
        """Refuse, before any port opens, a design umax (the most a correction may ask) outside the
        ANO table."""
        umax = self.design_meta["umax"]
        check_current(self.s, umax / self.s.kt, f"trials.correction: a correction move of up to umax = {umax:g} N m")

    def trial(self) -> "CorrectedTrial":
        return CorrectedTrial(self)


class CorrectedTrial:
    """One corrected trial as it runs: its move records (as the sim backend's) and why it stopped
    correcting; `run` streams its ticks."""

    def __init__(self, plan: CorrectedPlan):
        self.plan = plan
        dt = plan.design_meta["dt"]
        self.n_obs, self.n_budget = plan.corr.samples(dt)
        _, self.total, self.n_wait = corrected_samples(plan.u0.size, plan.corr, dt, plan.settle)
        self.moves = [{"move": 0, "N": plan.u0.size, "start": 0.0, "fc": plan.nominal.fc, "k": plan.nominal.k,
                       "target": plan.design_meta["xf"] * plan.corr.aim}]
        self.starts = [0]  # the tick each move starts at
        self.stopped = ""

    def move_column(self, ticks: np.ndarray) -> np.ndarray:
        """The move (0: the first) each tick belongs to: from its start tick on."""
        return (np.searchsorted(np.asarray(self.starts), ticks, side="right") - 1).astype(np.int8)

    def run(self, ticks) -> None:
        """Stream the trial through `ticks` (loop.Ticks), tick 0 .. total."""
        p = self.plan
        corr = p.corr
        model, x0, u, j = p.nominal, np.zeros(4), p.u0, 0
        for m in range(corr.moves + 1):
            for code in current_units(u, p.s):
                ticks.tick(j, int(code))
                j += 1
            if m == corr.moves:
                break
            stuck, j = self._observe(ticks, j, m)
            t0 = ticks.clock()
            move, why = self._solve(ticks.rows, m, stuck, model, x0, u)
            solve_s = ticks.clock() - t0
            if why is not None:
                self.stopped = why
                break
            late = solve_s > corr.wait
            if late and not ticks.lockstep:
                raise RigFault(f"correction move {m + 1}: the solve took {solve_s * 1e3:.1f} ms, more than the "
                               f"{corr.wait * 1e3:g} ms wait (trials.correction.wait)", j)
            begin = stuck + self.n_obs + self.n_budget
            while j < begin:  # the solve wait: ticks whose deadline passed while the LP was solved go out now
                ticks.tick(j, 0, late_ok=True)
                j += 1
            self.moves.append({**move.record, "solve_ms": solve_s * 1e3, "late_solve": late})
            self.starts.append(begin)
            model, x0, u = move.plant, np.array(move.x0), move.design.u
        while j <= self.total:
            ticks.tick(j, 0)
            j += 1
        if not self.stopped:
            self._last_landing(ticks.rows, len(self.moves) - 1, u.size)

    def _observe(self, ticks, j: int, m: int) -> tuple[int, int]:
        """Zero-torque ticks from j (the move's end) until encoder 1 has read one count over n_obs
        ticks from a tick in [j, j + n_wait]: (that tick, the next tick to send).  RigFault if disk 1
        does not stick in time."""
        after, run = j, j
        while True:
            ticks.tick(j, 0)
            if j > after and ticks.rows[j][1] != ticks.rows[j - 1][1]:
                run = j
            if run > after + self.n_wait:
                raise RigFault(f"tick {j}: disk 1 did not stick within {self.plan.settle:g} s after move {m}", j)
            if j - run == self.n_obs:
                self._landed(ticks.rows, run)
                return run, j + 1
            j += 1

    def _landed(self, rows: list, stuck: int) -> None:
        step = rad_per_count(self.plan.s.counts_per_rev)
        self.moves[-1].update(landing=float((rows[stuck][1] - rows[0][1]) * step),
                              stuck=float(stuck * self.plan.design_meta["dt"]))

    def _last_landing(self, rows: list, m: int, n: int) -> None:
        """The last move's landing, where disk 1 stuck after it (stick_sample, as the sim backend)."""
        start = self.starts[-1]
        enc1 = np.array([r[1] for r in rows[start:]], dtype=float)
        j = stick_sample(enc1, n, self.n_obs, self.n_wait)
        if j is None:
            self.stopped = f"disk 1 did not stick within {self.plan.settle} s after move {m}"
            return
        self._landed(rows, start + j)
        self.stopped = f"all {self.plan.corr.moves} correction move(s) made"

    def _solve(self, rows: list, m: int, stuck: int, model: Plant, x0: np.ndarray, u: np.ndarray):
        """Correction move m + 1 from the encoder record of move m (next_move): (the move, None) or
        (None, why not; the stop rule is asked before any fc estimate).  RigFault if the estimate or
        the solve fails, or the move's current is outside the ANO table; the collector runs
        meanwhile (no tick is due)."""
        p = self.plan
        dt, counts_per_rev = p.design_meta["dt"], p.s.counts_per_rev
        start, step = self.starts[-1], rad_per_count(counts_per_rev)
        record = np.array([(r[1], r[2]) for r in rows[start:stuck + self.n_obs + 1]], dtype=float)
        enc = (record - np.array(rows[0][1:3], dtype=float)) * step
        t = (start + np.arange(len(record))) * dt
        applied = units_torque(current_units(u, p.s), p.s)  # the torque the integer codes gave
        collecting = gc.isenabled()
        gc.enable()
        try:
            ringing, k = window_estimate(t, enc[:, 0], enc[:, 1], stuck - start, self.n_obs, model, p.corr,
                                         counts_per_rev)
            why = landing_stop(ringing, p.design_meta, p.corr, counts_per_rev)
            if why is not None:
                return None, why
            fc = estimate_fc([replace(model, k=k)], applied[None, :], x0[None, :],
                             np.array([stuck - start + self.n_obs]), np.array([ringing.th1]), dt)[0]
            move, why = next_move(model, float(fc), k, ringing, (stuck + self.n_obs + self.n_budget) * dt, m + 1,
                                  p.design_meta, p.corr, p.u0.size, counts_per_rev)
            if move is not None:
                check_current(p.s, float(np.abs(move.design.u).max()) / p.s.kt, f"correction move {m + 1}")
        except Rest2restError as exc:
            raise RigFault(f"correction move {m + 1}: {exc}", stuck + self.n_obs) from None
        except Exception as exc:  # a solver that breaks must still leave the motor off and the trial journalled
            raise RigFault(f"correction move {m + 1}: the solve failed: {type(exc).__name__}: {exc}",
                           stuck + self.n_obs) from None
        finally:
            if not collecting:
                gc.disable()
        return move, why
