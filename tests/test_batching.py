"""The stages that simulate several designs in one batch give each design's own outcome, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from rest2rest import robustness
from rest2rest.design.lp import design
from rest2rest.design.spec import DesignSpec
from rest2rest.plant import TABLE1, scaled_plants

SETTLE = 1.0


def _run(variant: str, dt: float, plants: dict) -> tuple[dict, np.ndarray, dict]:
    d = design(TABLE1, DesignSpec(variant=variant, dt=dt, umax=0.6, xf=1.0))
    return plants, d.u, {"dt": dt, "xf": 1.0, "N": d.N}


@pytest.fixture(scope="module")
def runs() -> list[tuple[dict, np.ndarray, dict]]:
    """Designs of different N and dt, each on its own plants (5 and 4 of them)."""
    five = scaled_plants(TABLE1, {"k": np.linspace(0.8, 1.2, 5), "fc": np.linspace(1.1, 0.9, 5)})
    four = scaled_plants(TABLE1, {"k": np.linspace(0.9, 1.1, 4)})
    out = [_run("rigid", 0.005, five), _run("nonrobust", 0.005, four), _run("zv", 0.01, five),
           _run("robust", 0.005, five)]
    assert len({u.size for _, u, _ in out}) == len(out)
    return out


@pytest.mark.parametrize("block_rows", [None, 3])
def test_open_loop_outcomes_of_designs_in_one_batch_are_each_designs_own(runs, monkeypatch, block_rows):
    alone = [robustness.batch_outcome(plants, u, meta, SETTLE) for plants, u, meta in runs]
    calls = []
    original = robustness.simulate_batch
    monkeypatch.setattr(robustness, "simulate_batch", lambda p, *a, **k: calls.append(p["k"].size) or original(p, *a, **k))
    if block_rows is not None:  # blocks that cut across the designs' rows
        longest = max(u.size for _, u, meta in runs if meta["dt"] == 0.005)
        monkeypatch.setattr(robustness, "BLOCK_BYTES", block_rows * robustness.BYTES_PER_SAMPLE * (longest + 201))
    together = robustness.open_loop_outcomes(runs, SETTLE)
    # dt 5 ms: the 14 plants of three designs in one batch (or blocks of 3); dt 10 ms: its own batch
    assert calls[0] == (14 if block_rows is None else 3)
    assert sum(calls) == 19 and calls[-1] == 5
    for got, want in zip(together, alone):
        assert got.keys() == want.keys()
        for key in want:
            np.testing.assert_array_equal(got[key], want[key])


def test_the_pareto_checks_of_several_designs_are_each_designs_own(runs):
    box = {"k": 0.1, "fc": 0.05}
    designs = [(u, meta) for _, u, meta in runs]
    together = robustness.box_outcomes(TABLE1, designs, box, 3, SETTLE)
    assert together == [robustness.box_outcome(TABLE1, u, meta, box, 3, SETTLE) for u, meta in designs]
    assert len({w["worst_th1_err_pct"] for w in together}) == len(designs)  # not one design's figures repeated


def test_a_corrected_batch_without_its_record_has_the_same_moves_and_stops():
    from rest2rest.corrections import box_grid
    from rest2rest.encoder import COUNTS_PER_REV
    from rest2rest.trials.correction import Correction
    from rest2rest.trials.moves import first_move
    from rest2rest.trials.sim import corrected_batch

    d = design(TABLE1, DesignSpec(variant="nonrobust", dt=0.005, umax=0.6, xf=1.0))
    meta = {"variant": "nonrobust", "dt": 0.005, "umax": 0.6, "xf": 1.0, "N": d.N, "plant": TABLE1.as_dict()}
    corr = Correction(moves=1, aim=0.85)
    plants, _, _ = box_grid(TABLE1, {"k": 0.1, "fc": 0.05}, 2)
    u0 = first_move(d.u, meta, corr.aim)
    full = corrected_batch(robustness.exact_draw(plants), TABLE1, u0, meta, SETTLE, COUNTS_PER_REV, corr)
    bare = corrected_batch(robustness.exact_draw(plants), TABLE1, u0, meta, SETTLE, COUNTS_PER_REV, corr, record=False)
    assert bare[0] is None and full[0]["th1"].shape[0] == 4
    assert bare[2:] == full[2:]
    assert any(len(moves) == 2 for moves in full[2])  # a correction was made
