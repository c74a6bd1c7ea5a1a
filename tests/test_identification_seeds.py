"""Identification's accuracy and 95 % intervals over seeds: random truths from synthetic logs of the
shipped format, then the same truths with stretches at rest added and with the pulse logs joined into
one log (issue 21). Apart from tests/test_identification.py, so that pytest-xdist runs these
studies beside the rest of the identification tests."""

import numpy as np
import pytest
from scipy import stats

from rest2rest.bench import identification as study
from rest2rest.identification import estimator, excitation, segments
from rest2rest.identification import logs as log_io
from rest2rest.plant import PARAMETERS

SEEDS = (11, 12, 13, 14)


def _sessions() -> dict:
    """(truth, imperfections) by seed: a random truth and torque offset drawn from the seed."""
    sessions = {}
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        sessions[seed] = study.random_truth(rng), excitation.Imperfections(offset=float(rng.uniform(-0.01, 0.01)))
    return sessions


@pytest.fixture(scope="module")
def random_truths():
    """(truth, identification) of synthetic logs of a random truth, by seed (each identified once; every
    seed's logs simulated in one batch, bit for bit each seed's own)."""
    sessions = _sessions()
    out = {}
    for seed, frames in zip(SEEDS, excitation.synthetic_log_sets([(*sessions[s], s, (0, 0, 0)) for s in SEEDS])):
        truth, imp = sessions[seed]
        logs = [log_io.frame_log(n, f, imp.counts_per_rev) for n, f in frames.items()]
        out[seed] = (truth, estimator.identify(logs, imp.counts_per_rev))
    return out


@pytest.mark.parametrize("seed", SEEDS)
def test_identification_meets_the_accuracy_targets_on_random_truths(random_truths, seed):
    truth, result = random_truths[seed]
    for name, target in study.TARGETS.items():
        true = getattr(truth, name)
        assert abs(result.estimate[name] / true - 1) < target / 100, (name, result.estimate[name], true)
        assert result.ci[name][0] < result.estimate[name] < result.ci[name][1]


def test_the_95_percent_intervals_cover_the_truth_over_the_seeds(random_truths):
    """Honest 95 % intervals miss the truth of 4 seeds x 6 parameters in more than 5 of the 24 cases with
    probability 0.1 % (binomial; the benchmark's coverage is 0.88-1 per parameter); intervals narrowed 15x
    cover about a fifth."""
    covered = [result.ci[p][0] <= getattr(truth, p) <= result.ci[p][1]
               for truth, result in random_truths.values() for p in PARAMETERS]
    least = int(stats.binom.ppf(0.001, len(covered), 0.95))
    assert sum(covered) >= least, f"{sum(covered)} of {len(covered)} intervals cover the truth (at least {least})"


# --------------------------------------------------------------------------- logs as a rig writes them

# (before, between the halves of a pulse log, after) samples of zero torque, simulated: short and long stretches
RESTS = {11: (1500, 40, 600), 12: (40, 600, 1500), 13: (600, 1500, 40), 14: (0, 40, 1500)}
# the joined pulse log: before pulses_1, between them, after pulses_3
JOINED = {11: (600, 40, 1500, 40), 12: (1500, 600, 40, 600), 13: (40, 1500, 600, 1500), 14: (0, 600, 600, 0)}


@pytest.fixture(scope="module")
def rested_truths():
    """(truth, identification) by variant ('rest': every log with stretches at rest, 'joined': the pulse logs
    as one log) and seed: the truths and imperfections of `random_truths`."""
    sessions = _sessions()
    # every seed's logs in one batch of the simulator (bit for bit each seed's own)
    rested = excitation.synthetic_log_sets([(*sessions[seed], seed, RESTS[seed]) for seed in SEEDS])
    joined = excitation.joined_pulse_logs([(*sessions[seed], seed, JOINED[seed]) for seed in SEEDS])
    out = {}
    for seed, frames, session in zip(SEEDS, rested, joined):
        truth, imp = sessions[seed]
        logs = [log_io.frame_log(n, f, imp.counts_per_rev) for n, f in frames.items()]
        out["rest", seed] = truth, estimator.identify(logs, imp.counts_per_rev)
        logs = [log for log in logs if log.breakaway] + [log_io.frame_log("session", session, imp.counts_per_rev)]
        out["joined", seed] = truth, estimator.identify(logs, imp.counts_per_rev)
    return out


@pytest.mark.parametrize("variant", ["rest", "joined"])
@pytest.mark.parametrize("seed", SEEDS)
def test_stretches_at_rest_and_joined_logs_keep_the_accuracy_targets(rested_truths, variant, seed):
    truth, result = rested_truths[variant, seed]
    for name, target in study.TARGETS.items():
        true = getattr(truth, name)
        assert abs(result.estimate[name] / true - 1) < target / 100, (name, result.estimate[name], true)
    fitted = result.diagnostics["segments"]
    assert len(fitted) == 3  # one segment per pulse log's worth of pulses: the rest is never fitted
    for seg in fitted:
        assert sum(b - a for a, b in seg["spans_s"]) <= 2 * segments.SEGMENT_SAMPLES * excitation.DT


@pytest.mark.parametrize("variant", ["rest", "joined"])
def test_the_95_percent_intervals_keep_their_coverage_with_rest_and_joined(rested_truths, variant):
    covered = [result.ci[p][0] <= getattr(truth, p) <= result.ci[p][1]
               for (v, _), (truth, result) in rested_truths.items() if v == variant for p in PARAMETERS]
    least = int(stats.binom.ppf(0.001, len(covered), 0.95))
    assert sum(covered) >= least, f"{sum(covered)} of {len(covered)} intervals cover the truth (at least {least})"
