"""``make compare STUDY=target``: seed 001's Table 1 and Figure 4 from our presets and
baselines, each run driven on trained targets, held-out targets and (where its network can)
held-out scenes."""

import json
import math

import numpy as np
import pytest

from pipeline.studies.compare import STUDIES, compare, compare_options
from pipeline.studies.compare_target import pool
from pipeline.reporting.bars import Bar, draw_bars
from pipeline.reporting.plot import MARGIN_TOP, PALETTE


def test_compare_target_writes_table1_and_figure4_with_each_suite(tmp_path):
    o = {"eval.every_minutes": "10", "eval.layouts": "1", "log.progress": "false",
         "minutes": "0", "log.every_updates": "5", "image_size": "16,32", "time_limit": "3",
         "runs_dir": str(tmp_path), "run_name": "tg", "learner_updates": "5",
         "eval.video": "false", "deterministic": "true", "study": "target",
         "algos": "target-dagger,target-random", "final_layouts": "1"}
    folder = compare(o, **compare_options(o))
    dagger, walk = folder / "target-dagger-seed0", folder / "target-random-seed0"
    for run in (dagger, walk):
        for suite, name in (("target-train", "final-eval.json"),
                            ("target-heldout-targets", "final-eval-target-heldout-targets.json")):
            final = json.loads((run / name).read_text())
            assert final["suite"] == suite and final["episodes"] == 5
    # one head per training scene cannot drive strange scenes; the random walk can
    skipped = json.loads((dagger / "final-eval-target-heldout-scenes.json").read_text())
    assert "net.shared_head=true" in skipped["skipped"]
    walked = json.loads((walk / "final-eval-target-heldout-scenes.json").read_text())
    assert walked["suite"] == "target-heldout-scenes" and walked["episodes"] == 5
    assert json.loads((walk / "config.json").read_text())["budget"]["frames"] == 2048
    table = (folder / "table1.md").read_text()
    assert "| target-dagger | end |" in table and "233.4 (Deep DAgger Collision-Avoiding)" in table
    assert "| target-random | end |" in table and "2744.3 (Random Walk)" in table
    assert "2,048 frames" in table and "Table 1" in (folder / "comparison.md").read_text()
    report = json.loads((folder / "target-report.json").read_text())
    assert report["target-dagger"]["suites"]["target-heldout-scenes"] == {}
    assert report["target-random"]["suites"]["target-heldout-scenes"]["episodes"] == 5
    assert (folder / "figure4.png").stat().st_size > 1000


def test_the_target_study_compares_every_preset_and_baseline_in_both_collision_modes():
    study = STUDIES["target"]
    modes = {(v.algo, v.overrides.get("world.collisions", "end")) for v in study.variants}
    assert {("target-dagger", "end"), ("target-dagger", "ignore"), ("target-mindagger", "end"),
            ("target-mindagger", "ignore"), ("target-a3c", "end"),
            ("target-random", "end")} == modes
    assert study.final_suite == "target-train"
    assert study.extra_suites == ("target-heldout-targets", "target-heldout-scenes")


def test_pool_weights_lengths_by_successes_and_rates_by_episodes():
    seeds = [{"successes": 3, "episodes": 4, "success_length": 10.0, "path_ratio": 1.0,
              "episode_length": 20.0, "collision_rate": 0.25},
             {"successes": 1, "episodes": 16, "success_length": 50.0, "path_ratio": 2.0,
              "episode_length": 100.0, "collision_rate": 0.5},
             {"successes": 0, "episodes": 4, "success_length": None, "path_ratio": None,
              "episode_length": 500.0, "collision_rate": 0.0}, {"skipped": "per-scene heads"}]
    p = pool(seeds)
    assert (p["successes"], p["episodes"]) == (4, 24)
    assert p["success_lo"] < 4 / 24 < p["success_hi"]
    assert p["success_length"] == pytest.approx((3 * 10 + 50) / 4)
    assert p["path_ratio"] == pytest.approx((3 * 1 + 2) / 4)
    assert p["episode_length"] == pytest.approx((4 * 20 + 16 * 100 + 4 * 500) / 24)
    assert p["collision_rate"] == pytest.approx((1 + 8) / 24)
    assert pool([{"skipped": "x"}]) == {} and math.isnan(pool(seeds[2:3])["success_length"])


def test_bars_are_as_tall_as_their_values(tmp_path):
    import cv2

    png = draw_bars(tmp_path / "b.png", {"a": [Bar(1.0), Bar(0.25, 0.1, 0.4)],
                                         "b": [Bar(0.5), Bar(math.nan)]},
                    ["trained", "held-out"], title="t", ylabel="success", width=400, height=300)
    image = cv2.imread(str(png))[..., ::-1]
    plot = image[MARGIN_TOP + 26:]  # below the legend
    full, quarter = ((plot == PALETTE[i]).all(-1).sum(0).max() for i in (0, 1))
    assert 3.5 < full / quarter < 4.5  # the 1.0 bar is four times the 0.25 one
