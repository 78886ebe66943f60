"""metrics.csv writing/reading, the run's figures, the comparison figure and table."""

import math

import cv2
import numpy as np
import pytest
import torch
from tests.helpers.eval_factories import FixedLogits, LearnerMixture

from pipeline.eval.session import EvalSpec, evaluate_policy
from pipeline.build.parts import WorldFactory
from pipeline.reporting.figures import REQUIRED, draw_run_figures
from pipeline.runs.files import read_metrics, replace_rows, write_metrics_row
from pipeline.reporting.plot import PALETTE, nice_ticks, tick_label


def row(runs, states, success, **extra):
    return {"agent_runs": runs, "dataset_size": states, "learner_updates": 10 * runs,
            "wall_seconds": 2.5 * runs, "success": success, "distance": 10 * (1 - success),
            "accuracy": 0.5 + 0.4 * success, "episode_length": 100.0, "spl": 0.9 * success,
            **extra}


def write_run(path, rate, points=6, **extra):
    for i in range(points):
        success = 1 - math.exp(-i / 2)
        write_metrics_row(path, row(i * 4, i * rate, success,
                                    **{k: v * success for k, v in extra.items()}))
    return path


def pixels_of(image_rgb, colour, tol=30):
    return (np.abs(image_rgb.astype(int) - colour).max(axis=-1) <= tol).sum()


def load(path):
    image = cv2.imread(str(path))
    assert image is not None, f"{path} is not a readable image"
    return image[..., ::-1]


def test_metrics_rows_round_trip_with_the_header_written_once(tmp_path):
    path = tmp_path / "run" / "metrics.csv"
    write_metrics_row(path, row(0, 0, 0.0, note="start"))
    write_metrics_row(path, row(np.int64(4), torch.tensor(120), np.float32(0.5), note="x"))
    write_metrics_row(path, {**row(8, 300, 0.75, note="y"), "success": math.nan})
    lines = path.read_text().splitlines()
    assert len(lines) == 4 and lines[0].split(",") == list(row(0, 0, 0.0, note=""))
    metrics = read_metrics(path)
    assert metrics["dataset_size"].tolist() == [0, 120, 300]
    assert metrics["success"][:2].tolist() == [0.0, 0.5] and math.isnan(metrics["success"][2])
    assert metrics["note"].tolist() == ["start", "x", "y"]  # extra text column tolerated


def test_replace_rows_writes_the_file_whole_and_keeps_the_old_one_on_a_bad_row(tmp_path):
    path = tmp_path / "episodes.csv"
    replace_rows(path, [row(0, 0, 0.0), row(4, 10, 0.5)])
    replace_rows(path, [row(8, 20, 1.0)])  # replaced, not appended
    assert read_metrics(path)["success"].tolist() == [1.0]
    with pytest.raises(ValueError, match="missing"):
        replace_rows(path, [row(1, 1, 0.0), {"runs": 2}])
    with pytest.raises(ValueError, match="no rows"):
        replace_rows(path, [])
    assert read_metrics(path)["success"].tolist() == [1.0]  # the old file stays


def test_rows_whose_keys_differ_from_the_header_are_refused(tmp_path):
    path = tmp_path / "metrics.csv"
    write_metrics_row(path, row(0, 0, 0.0))
    bad = row(4, 10, 0.5)
    del bad["spl"]
    bad["sucess"] = 0.5
    with pytest.raises(ValueError, match=r"missing \['spl'\], unexpected \['sucess'\]"):
        write_metrics_row(path, bad)
    with pytest.raises(TypeError, match="'success'.*not a number"):
        write_metrics_row(path, {**row(4, 10, 0.5), "success": [0.5]})
    with pytest.raises(TypeError, match="'note'"):
        write_metrics_row(tmp_path / "other.csv", row(4, 10, 0.5, note="a,b"))
    with pytest.raises(ValueError, match="non-empty dict"):
        write_metrics_row(path, {})
    assert len(path.read_text().splitlines()) == 2  # nothing appended by the refused rows
    write_metrics_row(path, dict(reversed(list(row(4, 10, 0.5).items()))))  # order is free
    assert read_metrics(path)["dataset_size"].tolist() == [0, 10]


def test_a_line_cut_short_by_a_killed_writer_is_dropped(tmp_path):
    path = write_run(tmp_path / "metrics.csv", 100, points=3)
    with path.open("a") as f:
        f.write("12,300,1")
    assert read_metrics(path)["agent_runs"].tolist() == [0, 4, 8]


def test_run_figures_have_three_panels_and_a_legend_only_with_several_curves(tmp_path):
    plain = write_run(tmp_path / "plain" / "metrics.csv", 100)
    both = write_run(tmp_path / "both" / "metrics.csv", 100, success_random=0.6,
                     distance_random=5.0, accuracy_random=0.7)
    paths = draw_run_figures(plain)
    assert [p.name for p in paths] == ["figure-runs.png", "figure-states.png"]
    assert all(p.parent == plain.parent for p in paths)
    blue, orange = PALETTE[0], PALETTE[1]
    for path in paths:
        image = load(path)
        assert image.shape[:2] == (34 + 3 * 250, 760)
        for panel in range(3):  # a curve in each of the three panels
            strip = image[34 + 250 * panel:34 + 250 * (panel + 1)]
            assert pixels_of(strip, blue) > 100, (path.name, panel)
        assert pixels_of(image, orange) == 0
        assert (image < 100).all(axis=-1).sum() > 2000  # axes, ticks and texts
    for path in draw_run_figures(both, tmp_path / "out"):
        image = load(path)
        for panel in range(3):
            strip = image[34 + 250 * panel:34 + 250 * (panel + 1)]
            assert pixels_of(strip, orange) > 100, (path.name, panel)


def test_figures_name_a_missing_column(tmp_path):
    path = tmp_path / "metrics.csv"
    values = row(0, 0, 0.0)
    del values["dataset_size"]
    write_metrics_row(path, values)
    with pytest.raises(ValueError, match=r"\['dataset_size'\]"):
        draw_run_figures(path)
    with pytest.raises(FileNotFoundError, match="no metrics file"):
        draw_run_figures(tmp_path / "nowhere.csv")


def test_ticks_are_round_and_labels_short():
    assert nice_ticks(0, 42000) == [0, 10000, 20000, 30000, 40000]
    assert nice_ticks(0, 1) == [0, 0.2, 0.4, 0.6, 0.8, 1.0]
    assert nice_ticks(3, 3) == [2, 2.5, 3, 3.5, 4]
    assert [tick_label(v) for v in (0.25, 40, 9000, 40000, 1.5e6)] == [
        "0.25", "40", "9000", "40k", "1.5M"]


def test_evaluation_results_feed_the_metrics_file_and_figures(tmp_path):
    policy = LearnerMixture(FixedLogits)  # a stand-in network: always "forward"
    corridor = "*******\n*S...G*\n*.....*\n*******"
    world = WorldFactory("course-test", "static",
                         {"image_size": (16, 16), "depth": False, "layouts": (corridor,)})
    path = tmp_path / "run" / "metrics.csv"
    for runs in (0, 5):
        result = evaluate_policy(EvalSpec(world, policy), policy().state_dict())
        write_metrics_row(path, {"agent_runs": runs, "dataset_size": 40 * runs,
                                 "learner_updates": 0, "wall_seconds": 1.0, **result})
    assert read_metrics(path)["success"].tolist() == [1.0, 1.0]
    assert all(p.exists() for p in draw_run_figures(path))
