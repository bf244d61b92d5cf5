"""Metrics on hand-computed examples, and the bootstrap intervals' coverage of a known binomial."""

import numpy as np
import pytest

from plate_jax import metrics


def test_hand_computed_example_where_per_batch_and_per_sample_miou_differ():
    pred, gt = [[1, 2, 3], [1, 1, 2]], [[1, 2, 3], [2, 1, 3]]
    # sample 1: right at one step of three; its action sets {1, 2} and {1, 2, 3} overlap in 2 of 3.
    result = metrics.compute(pred, gt, batch_size=2)
    assert result["sr"] == 0.5
    assert result["accuracy"] == pytest.approx(4 / 6)
    assert result["miou"] == pytest.approx((1 + 2 / 3) / 2)
    assert result["miou_batch"] == 1.0  # one batch: {1, 2, 3} against {1, 2, 3}
    assert metrics.miou_per_batch(pred, gt, 1) == pytest.approx(result["miou"])


def test_per_batch_miou_weights_a_short_last_batch_by_its_size():
    pred, gt = [[0, 0], [1, 1], [2, 2]], [[0, 1], [1, 0], [3, 3]]
    assert metrics.miou_per_batch(pred, gt, 2) == pytest.approx(2 / 3)  # batch {0,1} vs {0,1}: 1; {2} vs {3}: 0
    assert metrics.compute(pred, gt)["miou"] == pytest.approx((1 / 2 + 1 / 2 + 0) / 3)
    assert "miou_batch" not in metrics.compute(pred, gt)


def test_legacy_bitwise_miou_reproduces_its_published_defect():
    assert metrics.legacy_bitwise_miou([[10, 20, 30]], [[40, 50, 60]]) == pytest.approx(52 / 158)  # 32.9 %, all wrong
    assert metrics.legacy_bitwise_miou([[3, 5, 6]], [[3, 5, 7]]) == pytest.approx(14 / 15)  # 93.3 %
    assert metrics.compute([[3, 5, 6]], [[3, 5, 7]])["miou"] == pytest.approx(0.5)  # the set IoU of the same plans
    pred, gt = [[10, 20, 30], [3, 5, 6], [1, 1, 1]], [[40, 50, 60], [3, 5, 7], [1, 1, 1]]
    assert metrics.legacy_bitwise_miou(pred, gt) == pytest.approx((52 + 14 + 3) / (158 + 15 + 3))  # one batch
    assert metrics.legacy_bitwise_miou(pred, gt, batch_size=2) == pytest.approx((2 * 66 / 173 + 1) / 3)


def test_macro_precision_is_scikit_learns_macro_precision():
    pred, gt = [[1, 1, 2], [3, 1, 2]], [[1, 2, 2], [1, 1, 4]]
    # id 1: predicted 3 times, right 2; id 2: 2 and 1; id 3: 1 and 0; id 4: never predicted, 0
    assert metrics.macro_precision(pred, gt) == pytest.approx((2 / 3 + 1 / 2 + 0 + 0) / 4)
    assert metrics.macro_precision(gt, gt) == 1.0


def test_step_accuracy_by_hand():
    gt = np.array([[1, 2, 3], [1, 2, 3], [4, 5, 6], [4, 5, 6]])
    pred = np.array([[1, 2, 3], [1, 0, 3], [4, 0, 0], [0, 5, 0]])  # the last step: right, right, wrong, wrong
    # the step before it: right, wrong, wrong, right -> after a right one 1 of 2, after a wrong one 1 of 2
    got = metrics.step_accuracy(pred, gt)
    np.testing.assert_allclose(got["per_step"], [0.75, 0.5, 0.5])
    assert got["last_after_right"] == 0.5 and got["last_after_wrong"] == 0.5
    seeds = metrics.step_accuracy(np.stack([pred, gt]), gt)  # a perfect second seed: the means over the two
    np.testing.assert_allclose(seeds["per_step"], [0.875, 0.75, 0.75])
    assert seeds["last_after_right"] == 0.75 and seeds["last_after_wrong"] == 0.5  # the second seed has no wrong step
    with pytest.raises(ValueError, match="at least 2 steps"):
        metrics.step_accuracy(pred[:, :1], gt[:, :1])


def test_shape_mismatch_is_a_clear_error():
    with pytest.raises(ValueError, match=r"must be \[N, T\] or \[S, N, T\]"):
        metrics.compute([[1, 2]], [[1, 2, 3]])


def test_bootstrap_interval_matches_the_binomial_standard_error():
    rng = np.random.default_rng(0)
    gt = rng.integers(0, 5, (400, 3))
    pred = np.where(rng.random(400)[:, None] < 0.5, gt, (gt + 1) % 5)  # about half the plans exactly right
    sr = metrics.compute(pred, gt)["sr"]
    values = metrics.bootstrap(pred, gt, metrics.resample_indices(400, num_resamples=2000), batch_size=32)
    low, high = metrics.interval(values["sr"])
    assert low < sr < high
    assert high - low == pytest.approx(2 * 1.96 * np.sqrt(sr * (1 - sr) / 400), rel=0.15)
    assert set(values) == set(metrics.METRICS)


def test_paired_difference_resamples_the_episodes_of_both_planners_together():
    a, b = [1, 1, 0, 0, 1], [0, 1, 0, 1, 1]  # differences +1, 0, 0, -1, 0
    indices = [np.array([0, 0, 1, 2, 3]), np.array([3, 3, 3, 4, 4]), np.array([0, 1, 2, 3, 4])]
    mean, (low, high) = metrics.paired_difference(a, b, indices, level=0.5)
    assert mean == 0.0  # 3 successes each
    assert (low, high) == tuple(np.quantile([0.2, -0.6, 0.0], [0.25, 0.75]))  # each resample's mean difference
    shifted = metrics.paired_difference(np.add(b, 1), b, indices)
    assert shifted == (1.0, (1.0, 1.0))  # a constant difference has no spread, however wide each side's own is
    with pytest.raises(ValueError, match=r"two \[N\] arrays of one length, got \(5,\) and \(4,\)"):
        metrics.paired_difference(a, b[:4], indices)


def test_cluster_bootstrap_draws_whole_groups():
    groups = np.repeat([7, 3, 9], [2, 3, 4])[np.random.default_rng(1).permutation(9)]
    for idx in metrics.resample_indices(9, groups=groups, num_resamples=50):
        drawn, counts = np.unique(groups[idx], return_counts=True)
        sizes = dict(zip([3, 7, 9], [3, 2, 4], strict=True))
        assert all(count % sizes[g] == 0 for g, count in zip(drawn.tolist(), counts.tolist(), strict=True))
        assert len(np.unique(idx)) == sum(sizes[g] for g in drawn.tolist())  # every member of a drawn group


def test_paired_resamples_give_a_zero_difference_for_equal_planners():
    gt = np.arange(30).reshape(10, 3) % 4
    pred = gt.copy()
    pred[::3, 0] += 1
    indices = metrics.resample_indices(10, num_resamples=100, seed=3)
    a, b = (metrics.bootstrap(p, gt, indices)["accuracy"] for p in (pred, pred.copy()))
    assert metrics.interval(a - b) == (0.0, 0.0)


def test_planner_table_rows_and_paired_differences():
    gt = np.array([[0, 1], [1, 2], [2, 0], [0, 0], [1, 1], [2, 2]])
    plans = {"right": gt.copy(), "half": np.where(np.arange(6)[:, None] % 2, gt, (gt + 1) % 3), "again": gt.copy()}
    groups = np.array([5, 5, 6, 6, 7, 7])  # three videos of two windows
    rows, differences = metrics.planner_table(
        plans, gt, [("right", "half"), ("right", "again")], groups=groups, batch_size=2, num_resamples=300, seed=1
    )
    assert [row["method"] for row in rows] == list(plans)
    for row in rows:
        point = metrics.compute(plans[row["method"]], gt, batch_size=2)
        assert {key: row[key] for key in metrics.METRICS} == point
        for key in metrics.METRICS:
            low, high = row[f"{key}_interval"]
            assert low <= row[key] <= high
    right_minus_half, right_minus_again = differences
    assert (right_minus_half["method"], right_minus_half["baseline"]) == ("right", "half")
    assert right_minus_half["sr"] == pytest.approx(0.5)
    # every video holds one right and one wrong plan of "half": every resample gives the same difference
    assert right_minus_half["sr_interval"] == pytest.approx((0.5, 0.5))
    assert right_minus_again["accuracy_interval"] == (0.0, 0.0)  # paired: the same resamples for both
    indices = metrics.resample_indices(6, groups=groups, num_resamples=300, seed=1)
    samples = metrics.bootstrap(plans["half"], gt, indices, batch_size=2, seed=1)
    assert rows[1]["miou_interval"] == metrics.interval(samples["miou"])


def test_plans_of_several_seeds_give_the_seeds_mean_of_every_metric():
    gt = np.array([[0, 1, 2], [1, 1, 0], [2, 0, 1], [0, 0, 0]])
    seeds = np.stack([gt, np.where(np.arange(4)[:, None] < 2, gt, 3), (gt + 1) % 4])
    per_seed = [metrics.compute(plans, gt, batch_size=2) for plans in seeds]
    together = metrics.compute(seeds, gt, batch_size=2)
    for key in metrics.METRICS:
        assert together[key] == pytest.approx(np.mean([m[key] for m in per_seed]))


def test_seed_interval_is_the_student_t_interval():
    values = [0.50, 0.55, 0.52, 0.58, 0.49]  # 5 seeds: t(0.975, 4) = 2.7764
    half = 2.7764 * np.std(values, ddof=1) / np.sqrt(5)
    low, high = metrics.seed_interval(values, 0.95)
    assert (low, high) == pytest.approx((np.mean(values) - half, np.mean(values) + half), rel=1e-4)


def test_top_k_success_counts_the_true_plan_among_live_beams():
    beams = np.array([[[1, 2], [3, 4]], [[5, 6], [7, 8]], [[1, 1], [2, 2]]])
    gt = np.array([[3, 4], [5, 6], [9, 9]])
    np.testing.assert_array_equal(metrics.top_k_success(beams, gt), [True, True, False])
    live = np.array([[True, False], [True, True], [True, True]])
    np.testing.assert_array_equal(metrics.top_k_success(beams, gt, live), [False, True, False])


def test_expected_calibration_error_known_answer():
    # two bins: confidence 0.9 right 3 of 4 times (gap 0.15), confidence 0.2 right 1 of 4 (gap 0.05)
    confidence = [0.9] * 4 + [0.2] * 4
    correct = [1, 1, 1, 0, 1, 0, 0, 0]
    ece = metrics.expected_calibration_error(confidence, correct, num_bins=10)
    assert ece == pytest.approx(0.5 * 0.15 + 0.5 * 0.05)
    assert metrics.expected_calibration_error([1.0, 0.0], [1, 0]) == 0.0  # the edges fall in the end bins


def test_beam_probabilities_renormalise_over_live_beams_and_the_temperature_is_recovered():
    w = metrics.beam_probabilities(np.log([[0.3, 0.1, 0.0]]))
    np.testing.assert_allclose(w, [[0.75, 0.25, 0.0]])
    # two beams 2 log 3 nats apart; the best is right 3 times in 4: calibrated, 1 / (1 + 3^(-2 / t)) = 0.75, t = 2
    log_prob = np.tile([0.0, -2 * np.log(3)], (400, 1))
    correct = np.arange(400) % 4 != 0
    assert metrics.fit_temperature(log_prob, correct) == pytest.approx(2.0, rel=0.04)  # the grid's spacing


def test_platt_scaling_recovers_the_map_that_made_the_outcomes():
    # at confidence q the best beam is right with probability sigmoid(2 logit(q) - 0.5), 1,000 plans per level
    q = np.repeat([0.2, 0.4, 0.6, 0.8], 1000)
    truth = 1 / (1 + np.exp(-(2 * np.log(q / (1 - q)) - 0.5)))
    correct = np.concatenate([np.arange(1000) < round(1000 * p) for p in truth[::1000]])
    slope, intercept = metrics.fit_platt(q, correct)
    assert slope == pytest.approx(2.0, rel=0.07) and intercept == pytest.approx(-0.5, abs=0.15)  # the grid's spacing
    np.testing.assert_allclose(metrics.platt_scale(q, 1.0, 0.0), q)  # the identity map
    fitted = metrics.platt_scale(q, slope, intercept)
    assert metrics.expected_calibration_error(fitted, correct) < 0.02 < metrics.expected_calibration_error(q, correct)


def test_held_out_ece_fits_on_one_half_of_the_videos_and_measures_on_the_other():
    videos = np.repeat(np.arange(6), 5)
    log_prob = np.arange(30.0)[:, None]  # each window's index: which windows a fit receives
    correct = videos % 2 == 0  # three videos right, three wrong
    seen = []

    def fit(lp, c):
        seen.append(set(videos[lp[:, 0].astype(int)]))
        return (c.mean(),)

    def confidence(lp, params):
        assert not seen[-1] & set(videos[lp[:, 0].astype(int)])  # measured on the other videos only
        return np.full(len(lp), params[0])

    eces = metrics.held_out_ece(fit, confidence, log_prob, correct, videos, halvings=4, seed=0)
    assert eces.shape == (8,) and all(len(s) == 3 for s in seen)
    # fitted: the share right of e right videos in 3; measured on the other 3, of which 3 - e are right
    right = np.array([sum(v % 2 == 0 for v in s) for s in seen])
    np.testing.assert_allclose(eces, np.abs(3 - 2 * right) / 3)
    one_video = metrics.held_out_ece(fit, confidence, log_prob, correct, np.zeros(30), halvings=2, seed=0)
    assert one_video.shape == (4,) and np.isnan(one_video).all()  # nothing to halve


def test_plan_distribution_known_answers():
    gt = np.array([[0, 1, 2], [0, 3, 2], [4, 4, 4]])  # windows 0 and 1 share their ends: each other's references
    beams = np.array([[[0, 1, 2], [0, 3, 2]], [[0, 1, 2], [1, 1, 1]], [[4, 4, 4], [4, 4, 4]]])
    weights = np.array([[0.6, 0.4], [0.25, 0.75], [1.0, 0.0]])
    out = metrics.plan_distribution(beams, weights, gt, num_actions=5)
    np.testing.assert_allclose(out["mode_precision"], [1.0, 0.25, 1.0])
    np.testing.assert_allclose(out["mode_recall"], [1.0, 0.5, 1.0])
    assert out["kl"][2] == pytest.approx(0.0, abs=1e-12)  # the beams' histogram is the reference's
    # window 0, position 2: reference {1: 0.5, 3: 0.5}, beams {1: 0.6, 3: 0.4}; scaled by 10 and softmaxed over 5
    ref, beam = (
        np.exp([5, 5, 0, 0, 0]) / np.exp([5, 5, 0, 0, 0]).sum(),
        np.exp([6, 4, 0, 0, 0]) / np.exp([6, 4, 0, 0, 0]).sum(),
    )
    assert out["kl"][0] == pytest.approx((ref * np.log(ref / beam)).sum() / 3) and out["kl"][1] > out["kl"][0]
    assert np.all(out["nll"] >= out["kl"])  # the cross-entropy is KL plus the reference's entropy
