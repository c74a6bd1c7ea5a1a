"""Statistics of a trial batch: hand-computed cases, the comparison, the paper table and bad batches."""

import numpy as np
import pandas as pd
import pytest
import yaml
from matplotlib import cbook

from conftest import TABLE1
from rest2rest import artefacts, statistics
from rest2rest.cli import main
from rest2rest.errors import Rest2restError

DT = 0.005
PLANT = {**TABLE1, "beta": 1e-3}


def run_cli(*args) -> int:
    return main([str(a) for a in args])


def make_batches(root, count=8) -> dict[str, tuple]:
    """Both designs of the Table-1 plant and a small simulated batch of each: {variant: (design, trials)}."""
    plant = root / "plant.yaml"
    plant.write_text(yaml.safe_dump(PLANT))
    out = {}
    for variant in statistics.LP_VARIANTS:
        design, trials = root / f"design_{variant}.parquet", root / f"trials_{variant}.parquet"
        assert run_cli("design", "--plant", plant, "--variant", variant, "--dt", DT, "--umax", 0.6, "--xf", 1,
                       "--out", design) == 0
        assert run_cli("trials", "--backend", "sim", "--plant", plant, "--profile", design, "--count", count,
                       "--seed", 3, "--out", trials) == 0
        out[variant] = (design, trials)
    return out


@pytest.fixture(scope="module")
def batches(tmp_path_factory):
    return make_batches(tmp_path_factory.mktemp("stats"))


# --------------------------------------------------------------------------- hand-computed cases


def test_box_stats_match_numpy_percentiles_and_matplotlib_whiskers():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(25, 6))
    x[3, 2], x[7, 4] = 9.0, -8.0  # one high and one low outlier
    got = statistics.box_stats(x)
    np.testing.assert_allclose(got["q1"], np.percentile(x, 25, axis=0))
    np.testing.assert_allclose(got["median"], np.median(x, axis=0))
    for j in range(x.shape[1]):
        ref = cbook.boxplot_stats(x[:, j], whis=1.5)[0]
        assert (got["whisker_low"][j], got["whisker_high"][j]) == (ref["whislo"], ref["whishi"])
        assert got["n_outliers"][j] == ref["fliers"].size
    assert got["n_outliers"][2] >= 1 and got["whisker_high"][2] < 9.0 and got["max"][2] == 9.0


def test_whiskers_stop_at_the_last_sample_inside_the_fences():
    # q1 = 2, q3 = 4, IQR 2: fences at -1 and 7. 6.5 is inside (whisker end); 7.5 and -2 are outliers.
    column = np.array([-2.0, 2.0, 2.0, 3.0, 3.0, 4.0, 4.0, 6.5, 7.5])
    x = np.column_stack([column, column[::-1]])
    got = statistics.box_stats(x)
    assert got["q1"][0] == 2.0 and got["q3"][0] == 4.0
    assert got["whisker_low"][0] == 2.0 and got["whisker_high"][0] == 6.5
    rows = statistics.outlier_rows(x, np.array([0.0, 0.005]), disk=1)
    assert rows[["t", "trial", "th"]].values.tolist() == [[0.0, 0, -2.0], [0.0, 8, 7.5], [0.005, 0, 7.5], [0.005, 8, -2.0]]


def test_a_sample_exactly_on_a_fence_ends_the_whisker():
    # q1 = 0, q3 = 4, IQR 4: fences at -6 and 10, each a sample, neither an outlier (matplotlib too).
    column = np.array([-6.0, 0.0, 2.0, 4.0, 10.0])
    got = statistics.box_stats(column[:, None])
    assert (got["q1"][0], got["q3"][0]) == (0.0, 4.0)
    assert (got["whisker_low"][0], got["whisker_high"][0]) == (-6.0, 10.0) and got["n_outliers"][0] == 0
    ref = cbook.boxplot_stats(column, whis=1.5)[0]
    assert (ref["whislo"], ref["whishi"]) == (-6.0, 10.0)
    assert statistics.outlier_rows(column[:, None], np.array([0.0]), disk=1).empty


def test_the_spread_is_the_sample_std_of_the_trials_errors():
    """steady_state_error_spread: std with n - 1 (err1 1, 2, 4 %: squares 14/3 over 2), in the comparison too."""
    make = lambda err: pd.DataFrame({"err1_pct": err, "max_spring_torque": [0.1, 0.2, 0.3],  # noqa: E731
                                     "residual_energy": [1.0, 2.0, 3.0], "residual_vibration": [0.1, 0.1, 0.2]})
    trials = {"nonrobust": make([1.0, 2.0, 4.0]), "robust": make([1.0, 1.0, 2.5])}
    row = statistics.comparison_table(trials, 200, 0).set_index("quantity").loc["steady_state_error_spread"]
    assert row["nonrobust"] == pytest.approx(np.sqrt(7 / 3)) and row["robust"] == pytest.approx(np.sqrt(0.75))
    assert statistics._std(np.array([[5.0]]))[0] == 0.0  # one trial: no spread


def test_sign_changes_skip_standstill_and_count_reversals():
    steps = np.array([[1, 1, 0, 0, -1, 0, 1, 1], [0, 0, 0, 0, 0, 0, 0, 0], [2, 0, 3, 0, 0, 1, 0, 1]], dtype=float)
    assert statistics.sign_changes(steps).tolist() == [2, 0, 0]


def test_time_to_rest_is_the_start_of_the_last_stay_in_the_band():
    t = np.arange(6) * 0.1
    th = np.array([[0.0, 0.5, 1.05, 0.99, 1.0, 1.0], [0.0, 1.0, 0.5, 1.0, 1.0, 1.5], [0.0, 0.5, 0.5, 0.5, 0.5, 1.0]])
    got = statistics.time_to_rest(t, th, np.array([1.0, 1.0, 1.0]), band=0.02, hold=0.2)
    assert got[0] == pytest.approx(0.3) and np.isnan(got[1])
    assert np.isnan(got[2])  # inside the band only at the last sample: shorter than hold


def test_bootstrap_ci_covers_a_known_difference_and_is_seeded():
    rng = np.random.default_rng(1)
    a, b = rng.normal(1.0, 0.2, 400), rng.normal(1.5, 0.2, 400)
    got = statistics.bootstrap_difference(a, b, statistics._mean, 2000, seed=5)
    assert got["ci_low"] < 0.5 < got["ci_high"] and got["ci_high"] - got["ci_low"] < 0.1
    assert got["difference"] == pytest.approx(b.mean() - a.mean())
    assert got["relative_ci_low"] < 50 < got["relative_ci_high"]
    assert got == statistics.bootstrap_difference(a, b, statistics._mean, 2000, seed=5)
    same = statistics.bootstrap_difference(np.ones(10), np.full(10, 2.0), statistics._std, 500, seed=1)
    assert same["ci_low"] == same["ci_high"] == 0.0


def test_trial_figures_on_a_crafted_batch():
    """Disk 1 parks at xf (1 + i/100) at tf; disk 2 rings about it with amplitude a_i; k = 2."""
    ctx = {"dt": 0.01, "tf": 0.5, "xf": 1.0, "plant": {"J1": 0.01, "J2": 2.0 * (0.5 / (2 * np.pi)) ** 2, "k": 2.0}}
    period = statistics.ringing_period(ctx["plant"])  # 0.5 s: 50 samples
    t = np.arange(0, 1.5 + 1e-9, 0.01)
    final = 1.0 + np.arange(3)[:, None] / 100
    th1 = np.where(t <= 0.5, final * t / 0.5, final)
    amp = np.array([[0.0], [0.01], [0.05]])
    th2 = th1 + np.where(t >= 0.5, amp * np.sin(2 * np.pi * (t - 0.5) / period), 0.0)
    got = statistics.trial_table(t, th1, th2, {}, ctx, rest_band=0.03)
    np.testing.assert_allclose(got["err1_pct"], [0.0, 1.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(got["th2_ss"], final[:, 0], atol=1e-12)  # one full period averages the ringing out
    np.testing.assert_allclose(got["residual_vibration"], amp[:, 0], rtol=3e-3)  # sampled sine peak
    np.testing.assert_allclose(got["max_spring_torque"], 2.0 * amp[:, 0], rtol=3e-3)
    # Disk 1 is inside the band from 0.49 s but still moving until tf = 0.5 s: not at rest before.
    assert got["time_to_rest"].iloc[0] == pytest.approx(0.5) and np.isnan(got["time_to_rest"].iloc[2])
    assert got["w1_sign_changes"].tolist() == [0, 0, 0] and got["residual_energy_true"].isna().all()
    np.testing.assert_allclose(got["disk1_last_step"], 0.5)  # its last new position shows at tf
    # At tf disk 1 has just stopped: the central difference sees half its ramp speed; disk 2 adds its ringing.
    w1 = final[:, 0] / 0.5 / 2
    w2 = w1 + amp[:, 0] * np.sin(2 * np.pi * 0.01 / period) / 0.02
    np.testing.assert_allclose(got["residual_energy"], 0.5 * 0.01 * w1**2 + 0.5 * ctx["plant"]["J2"] * w2**2, rtol=1e-9)


def test_the_steady_state_is_the_mean_over_exactly_one_ringing_period():
    """A ringing period of 50 samples: the window holds the record's last 50, over which disk 2's
    cosine ringing about its stop sums to zero (one sample more would add its amplitude / 51)."""
    ctx = {"dt": 0.01, "tf": 0.5, "xf": 1.0, "plant": {"J1": 0.01, "J2": 2.0 * (0.5 / (2 * np.pi)) ** 2, "k": 2.0}}
    t = np.arange(0, 1.5 + 1e-9, 0.01)
    th1 = np.where(t <= 0.5, t / 0.5, 1.0)[None, :]
    th2 = th1 + np.where(t >= 0.5, 0.05 * np.cos(2 * np.pi * (t - 0.5) / 0.5), 0.0)
    got = statistics.trial_table(t, th1, th2, {}, ctx, rest_band=0.1)
    assert got["th2_ss"].iloc[0] == pytest.approx(1.0, abs=1e-12)


def test_the_bootstrap_takes_100_samples_and_no_fewer(tmp_path):
    with pytest.raises(Rest2restError, match=r"--samples: must be an integer in \[100, 1000000\], got 99"):
        statistics.run_comparison([], 99, 0, tmp_path / "c.parquet", tmp_path / "p.parquet")
    with pytest.raises(Rest2restError, match="no trial statistics of nonrobust, robust given"):
        statistics.run_comparison([], 100, 0, tmp_path / "c.parquet", tmp_path / "p.parquet")


# --------------------------------------------------------------------------- the stage on simulated batches


def _stats(tmp_path, batches, variant="nonrobust"):
    design, trials = batches[variant]
    out = tmp_path / variant
    assert run_cli("statistics", "--trials", trials, "--design", design, "--rest-band", 0.02, "--out-dir", out) == 0
    return out


def test_statistics_artefacts_of_a_simulated_batch(batches, tmp_path):
    out = _stats(tmp_path, batches)
    batch = artefacts.read(batches["nonrobust"][1], "trials")
    trials = artefacts.read(out / "trials.parquet", "trial_stats")
    assert trials.frame["trial"].tolist() == list(range(8))  # no trial dropped
    assert trials.provenance["inputs"]["trials"] == artefacts.file_hash(batches["nonrobust"][1])
    # Encoder-derived figures agree with the simulator's true states to within the encoder's resolution.
    final = batch.frame.groupby("trial")["th1_true"].last().to_numpy()
    np.testing.assert_allclose(trials.frame["th1_ss"], final, atol=2e-3)
    # Quantisation alone: the same central differences on the true positions give the energy the
    # encoder estimate must match to within one count / (2 dt) per velocity and one count per angle.
    p, count, dt = batch.meta["nominal_plant"], 2 * np.pi / 8192, batch.meta["dt"]
    th1_true, th2_true = (batch.frame.pivot(index="trial", columns="t", values=c).to_numpy() for c in ("th1_true", "th2_true"))
    ctx = statistics.design_context(artefacts.read(batches["nonrobust"][0], "design"), batch, batches["nonrobust"][0],
                                    batches["nonrobust"][1])
    t = np.sort(batch.frame["t"].unique())
    smooth = statistics.trial_table(t, th1_true, th2_true, {}, ctx, rest_band=0.02)
    j = int(np.searchsorted(t, ctx["tf"] - 1e-9))
    w1, w2 = (np.abs(np.gradient(x, dt, axis=1)[:, j]) for x in (th1_true, th2_true))
    dw, twist = count / (2 * dt), np.abs(th1_true[:, j] - th2_true[:, j])
    bound = (p["J1"] * w1 + p["J2"] * w2) * dw + 0.5 * (p["J1"] + p["J2"]) * dw**2 + p["k"] * (2 * count * twist + 2 * count**2)
    gap = np.abs(trials.frame["residual_energy"] - smooth["residual_energy"]).to_numpy()
    assert np.all(gap <= bound), (gap, bound)
    # ...and the true energy within a factor of two on average (central differences at a stop are rough).
    ratio = trials.frame["residual_energy"].mean() / trials.frame["residual_energy_true"].mean()
    assert 0.5 < ratio < 2.0
    positions = artefacts.read(out / "positions.parquet", "position_stats").frame
    assert len(positions) == 2 * batch.meta["samples_per_trial"]
    th1 = batch.frame.pivot(index="trial", columns="t", values="th1").to_numpy()
    np.testing.assert_allclose(positions.loc[positions["disk"] == 1, "median"], np.median(th1, axis=0))
    spring = artefacts.read(out / "spring.parquet", "spring_stats").frame
    assert spring["max"].max() == pytest.approx(trials.frame["max_spring_torque"].max())
    worst = trials.meta["extreme_trials"]["disk1"]["worst"]
    assert abs(trials.frame["err1_pct"][worst]) == trials.frame["err1_pct"].abs().max()


def test_a_corrected_batch_has_each_move_s_landing_moves_used_and_total_time(batches, tmp_path):
    design, _ = batches["nonrobust"]
    trials, out = tmp_path / "corrected.parquet", tmp_path / "stats"
    assert run_cli("trials", "--backend", "sim", "--plant", design.parent / "plant.yaml", "--profile", design,
                   "--count", 3, "--seed", 3, "--correction", "moves=1", "--out", trials) == 0
    assert run_cli("statistics", "--trials", trials, "--design", design, "--rest-band", 0.02, "--out-dir", out) == 0
    table = artefacts.read(out / "trials.parquet", "trial_stats").frame
    records = artefacts.read(trials, "trials").meta["trial_table"]
    count = 100 * 2 * np.pi / 8192  # one encoder count, % of xf = 1 rad
    for row, record in zip(table.itertuples(), records):
        moves = record["moves"]
        assert row.moves_used == len(moves) - 1 <= 1 and row.stopped == record["stopped"]
        assert row.total_time == moves[-1]["stuck"] and moves[-1]["start"] < row.total_time
        first = 100 * (moves[0]["landing_true"] - 1.0)
        assert row.err1_move0_pct_true == pytest.approx(first) and abs(row.err1_move0_pct - first) <= count
        if row.moves_used:  # the correction lands closer, and where the record ends (disk 1 stays stuck)
            assert abs(row.err1_move1_pct_true) < abs(first) / 5
            assert row.err1_move1_pct_true == pytest.approx(row.err1_pct_true, abs=1e-9)
        else:
            assert np.isnan(row.err1_move1_pct_true)
    assert table["moves_used"].sum() >= 1
    # The report's statistics table shows them: corrections made, median over min .. max.
    from rest2rest import report
    page = report.statistics_section({"nonrobust": artefacts.read(out / "trials.parquet", "trial_stats")}, {},
                                     {"nonrobust": artefacts.read(trials, "trials")})
    used = table["moves_used"]
    assert (f"<td class=\"text\">corrections made</td><td class=\"text\">-</td><td class=\"text\">encoders</td>"
            f"<td class=\"text\">{int(used.median()) if used.median().is_integer() else used.median()}<br><small>"
            f"{used.min()} .. {used.max()}</small></td>") in page
    assert page.count("landing after the first move") == 2  # encoders and true states


def test_comparison_and_paper_table(batches, tmp_path):
    stats = [_stats(tmp_path, batches, v) / "trials.parquet" for v in statistics.LP_VARIANTS]
    cmp_path, paper_path = tmp_path / "c.parquet", tmp_path / "p.parquet"
    assert run_cli("compare", "--stats", *stats[::-1], "--samples", 500, "--seed", 1, "--out", cmp_path,
                   "--paper", paper_path) == 0
    frame = artefacts.read(cmp_path, "comparison").frame
    # A sim batch: every quantity on the encoders and on the true states, from the same resamples.
    assert list(zip(frame["quantity"], frame["measured_on"])) == [
        (c[0], basis) for c in statistics.COMPARED for basis in ("encoder", "true states")]
    comparison = frame.set_index(["quantity", "measured_on"])
    assert (comparison["ci_low"] <= comparison["difference"]).all() and (comparison["difference"] <= comparison["ci_high"]).all()
    assert comparison.loc[("max_spring_torque", "encoder"), "relative_pct"] < 0  # robust gentler on the spring
    enc, true = comparison.xs("encoder", level=1), comparison.xs("true states", level=1)
    # One count is fine enough for the positions (the energy from velocities at a stop is rougher).
    figures = ["steady_state_error_spread", "max_spring_torque", "residual_vibration"]
    np.testing.assert_allclose(enc.loc[figures, ["nonrobust", "robust"]], true.loc[figures, ["nonrobust", "robust"]], rtol=0.02)
    paper = artefacts.read(paper_path, "paper_claims").frame
    assert len(paper) == 8 and paper["holds"].dtype == bool and paper["claim"].str.len().min() > 10
    assert paper["measured_on"].tolist() == ["design"] + ["true states"] * 7
    assert (paper["encoder"].iloc[1:] != "").all() and paper["encoder"].iloc[0] == ""


def _claims(nr_true_reversals: int, nr_encoder_reversals: int, true: bool = True):
    """The paper table of two hand-made 10-trial batches: err1 within the paper's bands, and disk 1 of the
    nonrobust batch reversing in the given numbers of trials (true velocity / encoder steps)."""
    def trials(err, reversals_true, reversals_encoder, vib):
        n = len(err)
        frame = pd.DataFrame({"trial": np.arange(n), "err1_pct": err, "residual_vibration": vib,
                              "max_spring_torque": np.full(n, 0.4), "residual_energy": np.full(n, 1e-3),
                              "w1_sign_changes": (np.arange(n) < reversals_encoder) * 2})
        for c in ("err1_pct", "residual_vibration", "max_spring_torque", "residual_energy"):
            frame[f"{c}_true"] = frame[c] if true else np.nan
        frame["w1_sign_changes_true"] = (np.arange(n) < reversals_true) * 2.0 if true else np.nan
        return frame
    nr = trials(np.linspace(-8, 17, 10), nr_true_reversals, nr_encoder_reversals, np.full(10, 0.03))
    rb = trials(np.linspace(-4, 4, 10), 0, 0, np.full(10, 0.01))
    rb["max_spring_torque"] = 0.32  # 20 % below the nonrobust 0.4
    rb["max_spring_torque_true"] = 0.32 if true else np.nan
    table = {"nonrobust": nr, "robust": rb}
    comparison = statistics.comparison_table(table, 200, 0)
    designs = {"nonrobust": {"xf": 1.0, "dt": 0.005, "tf": 0.575}}
    return statistics.paper_table(table, comparison, designs).set_index("claim")


def test_in_a_sim_batch_the_true_states_decide_a_claim_and_the_encoder_stands_beside():
    reversals = "nonrobust: occasional sign changes of w1"
    # The encoder sees 2 reversing trials of 10 ("occasional"), the true velocity 7: the claim fails.
    paper = _claims(nr_true_reversals=7, nr_encoder_reversals=2)
    row = paper.loc[reversals]
    assert (row["measured_on"], row["this_run"], row["encoder"], bool(row["holds"])) == (
        "true states", "7 of 10 trials reverse", "2 of 10 trials reverse", False)
    assert paper.loc["robust: maximum spring torque about 20 % lower", "this_run"].startswith("-20.0 %")
    assert bool(_claims(nr_true_reversals=3, nr_encoder_reversals=0).loc[reversals, "holds"])


def test_in_a_rig_batch_the_encoders_decide_alone():
    paper = _claims(nr_true_reversals=0, nr_encoder_reversals=2, true=False)
    row = paper.loc["nonrobust: occasional sign changes of w1"]
    assert (row["measured_on"], row["this_run"], row["encoder"], bool(row["holds"])) == (
        "encoder", "2 of 10 trials reverse", "", True)
    assert (paper["measured_on"].iloc[1:] == "encoder").all() and (paper["encoder"] == "").all()
    comparison = statistics.comparison_table({"nonrobust": pd.DataFrame({"err1_pct": [1.0, 2.0]}).assign(
        max_spring_torque=1.0, residual_energy=1.0, residual_vibration=1.0, err1_pct_true=np.nan,
        w1_sign_changes_true=np.nan), "robust": pd.DataFrame({"err1_pct": [1.0, 3.0]}).assign(
        max_spring_torque=1.0, residual_energy=1.0, residual_vibration=1.0, err1_pct_true=np.nan,
        w1_sign_changes_true=np.nan)}, 200, 0)
    assert set(comparison["measured_on"]) == {"encoder"}


def test_true_state_figures_and_rest_diagnosis_of_a_simulated_batch(batches, tmp_path):
    out = _stats(tmp_path, batches)
    trials = artefacts.read(out / "trials.parquet", "trial_stats").frame
    batch = artefacts.read(batches["nonrobust"][1], "trials").frame
    # The true steady state is the same window's mean of the true positions; the encoder's is within a count.
    np.testing.assert_allclose(trials["err1_pct_true"], trials["err1_pct"], atol=100 * 2 * np.pi / 8192)
    assert (trials["w1_sign_changes_true"] >= 0).all() and trials["max_spring_torque_true"].notna().all()
    # Disk 1's last encoder step and disk 2's ringing over the last ringing period, from the encoder record.
    for i in (0, 3):
        th1 = batch[batch["trial"] == i]["th1"].to_numpy()
        t = batch[batch["trial"] == i]["t"].to_numpy()
        steps = np.flatnonzero(np.diff(th1) != 0)
        assert trials["disk1_last_step"][i] == pytest.approx(t[steps[-1] + 1] if steps.size else 0.0)
    assert (trials["ringing_at_end"] <= trials["residual_vibration"] + 1e-12).all()


def _rewrite(tmp_path, trials_path, change):
    art = artefacts.read(trials_path, "trials")
    frame, meta = change(art.frame.copy(), dict(art.meta))
    bad = tmp_path / "bad.parquet"
    artefacts.write(bad, "trials", frame, meta, art.provenance)
    return bad


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda f, m: (f[f["trial"] != 3], m), "trial ids are not 0..6 (missing [3]"),
        (lambda f, m: (f[f["trial"] != 7], m), "metadata count = 8 but the batch holds 7 trials"),
        (lambda f, m: (f.drop(index=f.index[(f["trial"] == 2)][-1]), m), "unequal sample counts: trial 0 has"),
        (lambda f, m: (f.assign(t=f["t"] * 1.001), m), "time grid t is not uniform from 0 at the design dt = 0.005 s"),
        (lambda f, m: (f.assign(t=np.where(f["trial"] == 4, f["t"] + 0.001, f["t"])), m),
         "trial 4 has a different time grid"),
        (lambda f, m: (f, {k: v for k, v in m.items() if k != "variant"}), "metadata variant = None"),
        (lambda f, m: (f, {**m, "variant": "robust"}), "a robust batch, but"),
        (lambda f, m: (f.drop(columns="th2"), m), "lacks column(s) th2"),
        (lambda f, m: (f.assign(th1=np.where(f.index == 5, np.nan, f["th1"])), m), "'th1' has a non-finite value"),
    ],
)
def test_bad_batch_is_one_line_error_and_no_artefact(batches, tmp_path, capsys, change, message):
    design, trials = batches["nonrobust"]
    bad = _rewrite(tmp_path, trials, change)
    out = tmp_path / "stats"
    assert run_cli("statistics", "--trials", bad, "--design", design, "--out-dir", out) == 2
    err = capsys.readouterr().err
    assert message in err and "bad.parquet" in err and err.count("\n") == 1
    assert not out.exists()


def test_short_record_and_bad_options_are_refused(batches, tmp_path, capsys):
    design, trials = batches["nonrobust"]
    short = _rewrite(tmp_path, trials, lambda f, m: (f[f["t"] < 0.9], m))
    assert run_cli("statistics", "--trials", short, "--design", design, "--out-dir", tmp_path / "s") == 2
    assert "the steady state needs one ringing period" in capsys.readouterr().err
    assert run_cli("statistics", "--trials", trials, "--design", design, "--rest-band", 0, "--out-dir", tmp_path / "s") == 2
    assert "--rest-band: must be a positive number" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


def test_comparison_needs_both_variants_once(batches, tmp_path, capsys):
    one = _stats(tmp_path, batches) / "trials.parquet"
    out = tmp_path / "c.parquet"
    assert run_cli("compare", "--stats", one, "--out", out, "--paper", tmp_path / "p.parquet") == 2
    assert "no trial statistics of robust given" in capsys.readouterr().err
    assert run_cli("compare", "--stats", one, one, "--out", out, "--paper", tmp_path / "p.parquet") == 2
    assert "a second nonrobust batch" in capsys.readouterr().err
    assert run_cli("compare", "--stats", one, "--samples", 10, "--out", out, "--paper", tmp_path / "p.parquet") == 2
    assert "--samples: must be an integer in [100, 1000000]" in capsys.readouterr().err
    assert not out.exists()


def test_bootstrap_ci_width_is_the_analytic_one_of_a_difference_of_means():
    """Two batches of known variance: the 95 % percentile interval of a difference of means is
    +-1.96 sqrt(s_a^2/n_a + s_b^2/n_b) (the plug-in standard error; the bootstrap's is that times
    sqrt((n-1)/n)).  A 90 % interval (+-1.645 se), or resampling one batch only (se from one term),
    falls outside the 3 % this allows with 20 000 resamples."""
    rng = np.random.default_rng(7)
    a, b = rng.normal(0.0, 1.0, 200), rng.normal(0.3, 2.0, 300)
    se = np.sqrt(a.var(ddof=0) / a.size + b.var(ddof=0) / b.size)
    got = statistics.bootstrap_difference(a, b, statistics._mean, 20_000, seed=3)
    assert (got["ci_high"] - got["ci_low"]) / 2 == pytest.approx(1.959964 * se, rel=0.03)
    assert (got["ci_low"] + got["ci_high"]) / 2 == pytest.approx(b.mean() - a.mean(), abs=0.05 * se)


def test_bootstrap_relative_ci_width_is_the_delta_method_one_of_a_ratio_of_means():
    """The relative interval, 100 (mean_b / mean_a - 1), of two batches with means well away from 0:
    its 95 % percentile interval is +-1.96 times the delta-method standard error
    100 sqrt(s_b^2 / (n_b m_a^2) + m_b^2 s_a^2 / (n_a m_a^4)), to within the 3 % this allows with
    20 000 resamples (a 90 % interval is 16 % narrower)."""
    rng = np.random.default_rng(11)
    a, b = rng.normal(10.0, 1.0, 200), rng.normal(12.0, 2.0, 300)
    ma, mb = a.mean(), b.mean()
    se = 100 * np.sqrt(b.var() / b.size / ma**2 + mb**2 * a.var() / a.size / ma**4)
    got = statistics.bootstrap_difference(a, b, statistics._mean, 20_000, seed=3)
    assert got["relative_pct"] == pytest.approx(100 * (mb / ma - 1))
    assert (got["relative_ci_high"] - got["relative_ci_low"]) / 2 == pytest.approx(1.959964 * se, rel=0.03)
    assert (got["relative_ci_low"] + got["relative_ci_high"]) / 2 == pytest.approx(100 * (mb / ma - 1), abs=0.1 * se)


# --------------------------------------------------------------------------- each paper claim's criterion

# The figures each criterion of paper_table reads, on one basis (encoder or true states), for two
# hand-made 10-trial batches (xf = 1 rad): disk 1's steady-state error range (%) of each batch, the
# number of nonrobust trials whose w1 reverses, the nonrobust residual vibration (rad, per trial or
# one value for all), and (value, ci_low, ci_high) of the comparison's spread and vibration differences
# (pp, rad) and of the relative torque difference (%).
HOLD = {"nr_err": (-8.0, 17.0), "reversing": 3, "nr_vib": 0.03, "rb_err": (-5.0, 5.0),
        "spread": (-2.0, -3.0, -1.0), "torque": (-20.0, -22.0, -18.0), "vibration": (-0.02, -0.03, -0.01)}
# The same figures failing every criterion but the design's.
FAIL = {"nr_err": (-30.0, 40.0), "reversing": 8, "nr_vib": 0.001, "rb_err": (-30.0, 30.0),
        "spread": (-1.0, -2.0, 1.0), "torque": (5.0, 2.0, 8.0), "vibration": (0.0, -0.01, 0.02)}
TRIALS = 10


def _paper(encoder: dict, true: dict | None, tf: float = 0.575, dt: float = 0.005) -> pd.DataFrame:
    """paper_table on trial tables and a comparison frame built from the figures; true None: a rig batch."""
    def frame(variant):
        cols = {"trial": np.arange(TRIALS)}
        for suffix, k in (("", encoder), ("_true", true)):
            if k is None:
                cols.update({f"{c}{suffix}": np.full(TRIALS, np.nan)
                             for c in ("err1_pct", "w1_sign_changes", "residual_vibration")})
                continue
            nr = variant == "nonrobust"
            cols[f"err1_pct{suffix}"] = np.linspace(*k["nr_err" if nr else "rb_err"], TRIALS)
            cols[f"w1_sign_changes{suffix}"] = (np.arange(TRIALS) < (k["reversing"] if nr else 0)) * 2.0
            cols[f"residual_vibration{suffix}"] = np.broadcast_to(np.asarray(k["nr_vib"] if nr else 0.001, float), TRIALS)
        return pd.DataFrame(cols)

    rows = []
    for basis, k in (("encoder", encoder), ("true states", true)):
        for quantity, key in (("steady_state_error_spread", "spread"), ("max_spring_torque", "torque"),
                              ("residual_vibration", "vibration")):
            if k is None:
                continue
            # The nonrobust figure is 1: the relative difference (%) is 100 times the absolute one.
            value, low, high = k[key]
            rel = (value, low, high) if key == "torque" else tuple(100 * v for v in (value, low, high))
            diff = tuple(v / 100 for v in rel)
            rows.append({"quantity": quantity, "measured_on": basis, "nonrobust": 1.0, "robust": 1.0 + diff[0],
                         "difference": diff[0], "ci_low": diff[1], "ci_high": diff[2],
                         "relative_pct": rel[0], "relative_ci_low": rel[1], "relative_ci_high": rel[2]})
    trials = {v: frame(v) for v in statistics.LP_VARIANTS}
    return statistics.paper_table(trials, pd.DataFrame(rows), {"nonrobust": {"xf": 1.0, "dt": dt, "tf": tf}})


def test_the_hand_made_figures_hold_or_fail_every_claim():
    assert _paper(HOLD, None)["holds"].tolist() == [True] * 8
    assert _paper(FAIL, None)["holds"].tolist() == [True] + [False] * 7
    # A sim batch is decided on its true states, whatever the encoders say.
    sim = _paper(FAIL, HOLD)
    assert sim["holds"].tolist() == [True] * 8 and sim["measured_on"].tolist() == ["design"] + ["true states"] * 7
    assert _paper(HOLD, FAIL)["holds"].tolist() == [True] + [False] * 7


# (claim row, figure, value, whether the claim holds); every other figure as in HOLD.  The boundaries
# are exact: "within" and "at least" include them, "CI below 0" does not include a CI ending at 0.
CRITERIA = [
    # steady state of nonrobust th1 within -10 % to +20 %, +-2 pp, at both ends
    (1, "nr_err", (-12.0, 17.0), True), (1, "nr_err", (-12.5, 17.0), False),
    (1, "nr_err", (-8.0, 22.0), True), (1, "nr_err", (-8.0, 22.5), False), (1, "nr_err", (-9.0, -8.0), True),
    # occasional reversals: at least one nonrobust trial, at most half
    (2, "reversing", 0, False), (2, "reversing", 1, True), (2, "reversing", 5, True), (2, "reversing", 6, False),
    # visible residual vibration: the median amplitude >= 1 % of xf (not the mean)
    (3, "nr_vib", 0.01, True), (3, "nr_vib", 0.0099, False),
    (3, "nr_vib", [0.0] * 4 + [0.011] * 6, True), (3, "nr_vib", [0.0] * 6 + [0.05] * 4, False),
    # robust steady-state error within +-10 %, +-2 pp, at both ends
    (4, "rb_err", (-12.0, 12.0), True), (4, "rb_err", (-12.5, 0.0), False), (4, "rb_err", (0.0, 12.5), False),
    # closer trajectories: the whole 95 % CI of the spread difference below 0 (its upper end decides)
    (5, "spread", (-0.5, -1.0, -0.001), True), (5, "spread", (-0.5, -1.0, 0.0), False),
    (5, "spread", (-1.0, -2.0, 1.0), False), (5, "spread", (1.0, 0.5, 2.0), False),
    # max spring torque about 20 % lower: the relative difference (not its CI) within -20 % +- 10 pp
    (6, "torque", (-30.0, -31.0, -29.0), True), (6, "torque", (-10.0, -11.0, -9.0), True),
    (6, "torque", (-30.5, -31.0, -30.0), False), (6, "torque", (-9.5, -10.0, -9.0), False),
    (6, "torque", (20.0, 19.0, 21.0), False), (6, "torque", (-20.0, -40.0, 0.0), True),
    # less residual vibration: the whole 95 % CI of the difference below 0
    (7, "vibration", (-0.01, -0.02, -0.001), True), (7, "vibration", (-0.001, -0.002, 0.0), False),
    (7, "vibration", (-0.01, -0.02, 0.005), False), (7, "vibration", (0.01, 0.005, 0.02), False),
]


@pytest.mark.parametrize("basis", ["true states", "encoder"])
@pytest.mark.parametrize(("claim", "figure", "value", "holds"), CRITERIA, ids=[
    f"{c}-{f}={sorted(set(v)) if isinstance(v, list) else v}-{'holds' if h else 'fails'}".replace(" ", "")
    for c, f, v, h in CRITERIA])
def test_each_claim_criterion_on_hand_made_figures(basis, claim, figure, value, holds):
    """One figure changed from HOLD: that claim alone holds or not.  In a sim batch the change is on
    the true states, with the encoders failing every claim; in a rig batch on the encoders."""
    figures = {**HOLD, figure: value}
    paper = _paper(FAIL, figures) if basis == "true states" else _paper(figures, None)
    expected = [True] * 8
    expected[claim] = holds
    assert paper["holds"].tolist() == expected
    assert paper["measured_on"].iloc[claim] == basis


@pytest.mark.parametrize(("dt", "tf", "holds"), [
    (0.005, 0.575, True), (0.005, 0.570, True), (0.005, 0.580, False), (0.005, 0.565, False),
    # One sample either side holds, although in floats abs(0.574 - 0.572) > 0.002.
    (0.002, 0.574, True), (0.002, 0.570, True), (0.002, 0.575, False), (0.002, 0.569, False),
])
def test_the_final_time_claim_allows_one_sample_either_side(dt, tf, holds):
    paper = _paper(HOLD, None, tf=tf, dt=dt)
    assert paper["holds"].tolist() == [holds] + [True] * 7 and paper["measured_on"].iloc[0] == "design"
