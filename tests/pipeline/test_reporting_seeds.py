"""Several seeds: t-intervals, ratios of states, first-reaching x, bands, and the comparison
table and figure written from finished runs."""

import json
import math

import numpy as np
import pytest

from pipeline.reporting import seeds as stats


def test_t_interval_of_known_values():
    mean, lo, hi = stats.mean_interval([0.6, 0.7, 0.8])
    # mean 0.7, sd 0.1, t(2) = 4.303: half-width 4.303 * 0.1 / sqrt(3) = 0.2484
    assert mean == pytest.approx(0.7) and hi - mean == pytest.approx(0.24844, abs=1e-4)
    assert lo == pytest.approx(2 * mean - hi)
    one = stats.mean_interval([0.5])
    assert one[0] == 0.5 and math.isnan(one[1]) and math.isnan(one[2])
    assert all(math.isnan(v) for v in stats.mean_interval([]))
    with pytest.raises(ValueError, match="df=0"):
        stats.t95(0)


def test_ratio_of_geometric_means_with_its_interval():
    ratio, lo, hi = stats.ratio_interval([100, 100, 100], [1000, 1000, 1000])
    assert (ratio, lo, hi) == pytest.approx((0.1, 0.1, 0.1))
    ratio, lo, hi = stats.ratio_interval([80, 100, 125], [1000, 1000, 1000])
    assert ratio == pytest.approx(0.1) and lo < 0.1 < hi
    # log-sd of (80, 100, 125) is 0.2231; se 0.1288; Welch df = 2: half-width 4.303 * 0.1288
    assert math.log(hi / ratio) == pytest.approx(4.303 * 0.2231 / math.sqrt(3), rel=1e-3)


def test_first_reaching_and_bands():
    x, y = np.array([0, 10, 20, 30]), np.array([0.0, 0.4, 0.6, 0.5])
    assert stats.first_reaching(x, y, 0.5) == 20 and math.isnan(stats.first_reaching(x, y, 0.7))
    grid, mean, lo, hi = stats.banded([(x + 5, y), (x * 2, y), (x, y + 0.2)], points=5)
    assert list(grid) == [5, 18.75, 32.5, 46.25, 60]  # latest first x to largest last x
    assert (lo <= mean).all() and (mean <= hi).all() and (hi > lo).all()
    # at x = 60 the first and third seeds keep their last values (0.5 and 0.7)
    assert mean[-1] == pytest.approx((0.5 + 0.5 + 0.7) / 3)
    single = stats.banded([(x, y)], points=4)
    assert np.isnan(single[2]).all() and single[1][-1] == 0.5


def test_summary_table_and_figure_from_finished_runs(tmp_path):
    from pipeline.studies.compare import STUDIES, Variant, write_summary
    from pipeline.runs.files import write_metrics_row

    variants, seeds, runs = [Variant("mindagger", "mindagger"), Variant("dagger", "dagger")], (0, 1, 2), {}
    for v, scale, hits in (("mindagger", 1_000, (70, 75, 80)), ("dagger", 10_000, (72, 70, 78))):
        for seed, k in zip(seeds, hits):
            path = tmp_path / f"{v}-seed{seed}"
            for row, share in enumerate((0.2, 0.55, k / 100)):
                write_metrics_row(path / "metrics.csv", {"evaluation": row, "success": share,
                                                         "dataset_size": scale * (row + 1 + seed)})
            runs[(v, seed)] = {"path": str(path), "final": {"successes": k, "episodes": 100}}
    folder = write_summary(tmp_path, STUDIES["imitation"], variants, seeds, runs)
    table = (folder / "comparison.md").read_text()
    mind = next(line for line in table.splitlines() if line.startswith("| mindagger |"))
    assert "75 (" in mind and "225/300 (70–80 %)" in mind and "3/3" in mind
    assert "10.0 (" in mind  # states are a tenth of DAgger's in every seed
    assert "intervals overlap: no difference measured" in table
    saved = json.loads((folder / "comparison.json").read_text())
    assert [r["successes"] for r in saved["variants"]["dagger"]] == [72, 70, 78]
    assert (folder / "comparison.png").stat().st_size > 1000


def test_slow_runs_are_named_against_their_variants_median(tmp_path):
    from pipeline.studies.compare import STUDIES, Variant, write_summary
    from pipeline.runs.files import write_metrics_row

    variants, seeds, runs = [Variant("mindagger", "mindagger"), Variant("dagger", "dagger")], (0, 1, 2), {}
    updates = {"mindagger": (28_000, 29_000, 10_000), "dagger": (27_000, 21_000, 29_000)}
    for v, counts in updates.items():
        for seed, count in zip(seeds, counts):
            path = tmp_path / f"{v}-seed{seed}"
            write_metrics_row(path / "metrics.csv", {"evaluation": 0, "success": 0.9,
                                                     "dataset_size": 1000 * (seed + 1),
                                                     "learner_updates": count})
            runs[(v, seed)] = {"path": str(path), "final": {"successes": 90, "episodes": 100}}
    table = (write_summary(tmp_path, STUDIES["imitation"], variants, seeds, runs)
             / "comparison.md").read_text()
    # 10,000 is 36 % of 28,000; dagger's 21,000 is 78 % of its median 27,000: not slow
    assert "mindagger seed 2: 10,000 learner updates, 36 % of its variant's median (28,000)" in table
    assert "dagger seed 1" not in table
    saved = json.loads((tmp_path / "comparison.json").read_text())
    assert [r["updates"] for r in saved["variants"]["mindagger"]] == [28_000, 29_000, 10_000]


def test_slow_runs_skip_variants_it_cannot_judge():
    one = stats.VariantSummary("a", [stats.SeedResult(0, 1, 2, updates=5.0)])
    idle = stats.VariantSummary("b", [stats.SeedResult(s, 1, 2, updates=0.0) for s in (0, 1)])
    unknown = stats.VariantSummary("c", [stats.SeedResult(s, 1, 2) for s in (0, 1)])
    assert stats.slow_runs({"a": one, "b": idle, "c": unknown}) == []
    pair = stats.VariantSummary("d", [stats.SeedResult(0, 1, 2, updates=100.0),
                                      stats.SeedResult(1, 1, 2, updates=20.0)])
    assert stats.slow_runs({"d": pair}) == [("d", 1, 20.0, 60.0)]
