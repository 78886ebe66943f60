"""``make study NAME=...``: a paper's table under its protocol and ours, from records that a
rerun reads back; the page's numbers are the runs' own."""

import json
import re

import pytest

from pipeline.config.errors import ConfigError
from pipeline.studies import making, runner
from pipeline.studies.catalogue import CATALOGUE, study_spec
from pipeline.studies.headline import page_headline, update_readme
from pipeline.studies.seed000 import STATIC
from pipeline.studies.spec import protocol_options, run_config

TINY = {"deterministic": "true", "budget.minutes": "0", "budget.learner_updates": "20",
        "budget.agent_runs": "0", "world.image_size": "16,32", "replay.min_size": "16",
        "eval.every_updates": "10", "eval.layouts": "1", "world.time_limit": "3",
        "log.every_updates": "5"}


@pytest.mark.parametrize("name", sorted(CATALOGUE))
def test_paper_and_ours_differ_exactly_by_the_options_the_protocol_names(name):
    spec = study_spec(name)
    for v in spec.variants:
        ours = making.leaves(run_config(spec, "ours", v.name, 0))
        paper = making.leaves(run_config(spec, "paper", v.name, 0))
        named = protocol_options(spec, spec.protocol("paper"), v)
        differ = {k for k in paper if paper[k] != ours[k]}
        assert differ <= set(named), (v.name, differ - set(named))
        for key, value in named.items():  # each named option takes its value in the run
            assert paper[key] == (tuple(value) if isinstance(value, list) else value), key
        assert differ == {k for k in named if named[k] != ours[k]}


def test_the_paper_protocol_is_seed_000_as_written():
    paper = STATIC.protocol("paper")
    m = making.leaves(run_config(STATIC, "paper", "mindagger", 0))
    assert (m["net.compass"], m["world.train_suite"], m["world.spawn_anywhere"]) == (
        False, "course-train", 0.0)
    assert (m["schedule.alpha_decay"], m["replay.keep_margin"], m["world.image_size"]) == (
        0.975, 0.0, (120, 160))
    d = making.leaves(run_config(STATIC, "paper", "dagger", 0))  # DAgger: alpha's mixture per pass
    assert d["schedule.beta0"] == 1.0 and abs(d["schedule.beta_decay"] ** 20 - 0.975) < 1e-12
    assert not STATIC.protocol("ours").options and paper.choices


def test_unknown_names_are_refused_naming_the_known_ones():
    with pytest.raises(ConfigError, match="seed000-static"):
        study_spec("seed000")
    with pytest.raises(ConfigError, match="paper, ours"):
        run_config(STATIC, "theirs", "mindagger", 0)
    with pytest.raises(ConfigError, match="layouts"):
        runner.study_options({"layouts": "all"})


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    base = tmp_path_factory.mktemp("study")
    kwargs = dict(protocols=("ours",), variants=("mindagger", "dagger"), seeds=(0, 1),
                  extra=dict(TINY), results=base / "results", runs=base / "runs", layouts=2)
    page = runner.run_study(STATIC, **kwargs)
    return page, kwargs, base


def _row(page: str, variant: str) -> list[str]:
    line = next(l for l in page.splitlines() if l.startswith(f"| {variant} |"))
    return [c.strip() for c in line.strip("|").split("|")]


def test_a_tiny_study_writes_the_runs_own_numbers(tiny_study):
    page_path, kwargs, base = tiny_study
    page = page_path.read_text()
    for variant in ("mindagger", "dagger"):
        runs = [base / "runs" / "seed000-static" / "ours" / f"{variant}-seed{s}" for s in (0, 1)]
        finals = [json.loads((r / "final-eval-held-out-courses.json").read_text()) for r in runs]
        k = sum(int(f["successes"]) for f in finals)
        n = sum(int(f["episodes"]) for f in finals)
        cells = _row(page, variant)
        assert cells[1] == "0, 1" and cells[2].startswith(f"{k}/{n},") and n == 4
        assert cells[3] == ", ".join(f"{int(f['successes'])}/{int(f['episodes'])}" for f in finals)
        kept = [int(r.joinpath("metrics.csv").read_text().splitlines()[-1].split(",")[
            r.joinpath("metrics.csv").read_text().splitlines()[0].split(",").index(
                "dataset_size")]) for r in runs]
        assert cells[4].split(" ")[0] == f"{sum(kept) / 2:,.0f}"
        curve = json.loads((runs[0] / "curve.json").read_text())
        assert len(curve["points"]) == len(list((runs[0] / "weights").glob("eval-*.pt"))) >= 2
        assert [p["episodes"] for p in curve["points"]] == [2] * len(curve["points"])
    assert "**Headline:** our protocol, 2 and 2 seed(s): `mindagger`" in page
    assert "Not run yet: paper/mindagger-seed0" in page and "ours/mindagger-seed2" in page
    assert STATIC.differences and all(f"\n- {d}\n" in page for d in STATIC.differences)
    assert (page_path.parent / "seed000-static" / "ours-states.png").stat().st_size > 1000


def test_a_page_without_curves_names_no_minutes_curve(tiny_study, tmp_path):
    import dataclasses
    import shutil

    from pipeline.studies.page import write_page

    page_path = tiny_study[0]
    shutil.copytree(page_path.parent, tmp_path / "results")
    plain = write_page(dataclasses.replace(STATIC, curve=()), tmp_path / "results").read_text()
    said = "minutes from the kept weights"
    assert said in page_path.read_text() and "states in the dataset" in plain
    assert said not in plain and "curve scored" not in plain


def test_the_curve_scored_in_two_processes_is_the_curve_scored_in_one(tiny_study, tmp_path):
    """Each kept weights file is scored by a process of its own (two at a time): the points
    must be those of scoring them one after the other, in the run's order."""
    import shutil

    run = tiny_study[2] / "runs" / "seed000-static" / "ours" / "dagger-seed1"
    copy = tmp_path / run.name
    shutil.copytree(run, copy, ignore=shutil.ignore_patterns("dataset", "curve.json"))
    assert len(list((copy / "weights").glob("eval-*.pt"))) >= 2
    serial = making.score_curve(copy, STATIC.evaluations[0], layouts=2, workers=1)
    assert serial == json.loads((run / "curve.json").read_text())
    points = [p["evaluation"] for p in serial["points"]]
    assert points == sorted(points) and len(points) >= 2


def test_a_rerun_trains_nothing_and_a_changed_option_is_refused(tiny_study, monkeypatch):
    page_path, kwargs, base = tiny_study
    records = base / "results" / "seed000-static" / "ours"
    before = {p: p.stat().st_mtime_ns for p in records.rglob("*")}

    def no_training(*args, **kwargs):
        raise AssertionError("a recorded run was trained again")

    monkeypatch.setattr(making, "train", no_training)
    monkeypatch.setattr(making, "evaluate", no_training)
    assert runner.run_study(STATIC, **kwargs) == page_path
    assert {p: p.stat().st_mtime_ns for p in records.rglob("*")} == before
    changed = {**kwargs, "extra": {**TINY, "optim.lr": "0.01"}}
    with pytest.raises(ConfigError, match="optim.lr"):
        runner.run_study(STATIC, **changed)


def test_the_readme_row_is_rewritten_from_the_page(tiny_study, tmp_path):
    page_path = tiny_study[0]
    readme = tmp_path / "README.md"
    readme.write_text("| seed system | ours | the paper's |\n|---|---|---|\n"
                      "| 000, MinDagger in the mazes ([results](old.md)) | old | theirs |\n")
    (tmp_path / "docs").mkdir()
    page = tmp_path / "docs" / "seed000-static.md"
    page.write_text(page_path.read_text())
    assert update_readme(readme, "000, MinDagger in the mazes", page)
    row = readme.read_text().splitlines()[-1]
    assert row == (f"| 000, MinDagger in the mazes ([results](docs/seed000-static.md)) | "
                   f"{page_headline(page)} | theirs |")
    assert re.search(r"`mindagger` \d+/4", row)


def test_every_readme_results_row_is_its_pages_headline():
    from pathlib import Path

    from pipeline.studies.headline import readme_rows

    root = Path(__file__).resolve().parents[2]
    rows = readme_rows(root / "README.md")
    assert [r["label"][:3] for r in rows] == ["000", "001", "002", "003"]  # one per seed
    for row in rows:
        assert row["ours"] == page_headline(root / row["link"]), row["link"]


def test_the_command_line_refuses_an_unknown_study_before_any_work(capsys, tmp_path):
    from pipeline.__main__ import main

    assert main(["study", "seed000", f"results={tmp_path}"]) == 2
    assert "seed000-static" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_a_run_counts_as_trained_only_once_its_budget_is_spent(tmp_path):
    from pipeline.config.resolve import make_config
    from pipeline.runs.rundir import RunDir

    config = make_config("mindagger", {"budget.minutes": "1", "runs_dir": str(tmp_path),
                                       "run_name": "cut"})
    run = RunDir.create(config)
    assert not making.trained(run.path)  # nothing written yet
    counters = {"learner_updates": 10, "agent_runs": 2, "frames": 0}
    for seconds, trained in ((59.0, False), (60.0, True)):
        run.save_checkpoint({"policy": {}, "optimiser": {}, "loop_state": {},
                             "counters": {**counters, "wall_seconds": seconds}})
        assert making.trained(run.path) is trained


def test_a_run_is_named_disturbed_when_other_processes_took_the_host(tiny_study, tmp_path):
    """host.json holds the host's busy CPU and the run's own; the page names a run whose
    training shared the host with other work (a test suite beside it)."""
    from pipeline.studies.loaded import Record
    from pipeline.studies.page import slow_notice

    page_path, kwargs, base = tiny_study
    host = json.loads((base / "runs" / "seed000-static" / "ours" / "mindagger-seed0"
                       / "host.json").read_text())
    train = [p for p in host["parts"] if p["what"] == "train"]
    assert train and all(p["own_cpu_minutes"] > 0 for p in train)

    def record(cpu, own):
        part = {"what": "train", "started": "x", "wall_minutes": 10.0, "cpu_minutes": cpu}
        return Record("ours", "dagger", 0, tmp_path, {}, {}, {"cores": 2, "parts": [
            {**part, **({} if own is None else {"own_cpu_minutes": own})}]})

    assert not record(20.0, 19.5).disturbed() and record(20.0, 18.0).disturbed()
    assert not record(20.0, None).disturbed()  # an older record: not measured, not named
    notice = slow_notice(STATIC, {("ours", "dagger", 0): record(20.0, 17.0)})
    assert "Disturbed runs" in notice and "ours/dagger-seed0 (3.0 CPU-minutes)" in notice
    assert "Disturbed" not in slow_notice(STATIC, {("ours", "dagger", 0): record(20.0, 19.9)})


def _burn(queue):
    import time

    start = time.process_time()
    while time.process_time() - start < 0.5:
        pass
    queue.put(time.process_time())


def test_a_runs_own_cpu_counts_the_processes_below_it_and_nothing_else():
    """The nodes are the forkserver's children, not ours: their CPU must count as the run's
    own (else every run would read as disturbed), and a process beside us must not."""
    import subprocess
    import sys
    import time

    from collectors.start import mp_context
    from pipeline.studies.records import own_cpu_seconds

    ctx = mp_context()
    before = own_cpu_seconds()
    queue = ctx.Queue()
    child = ctx.Process(target=_burn, args=(queue,))
    child.start()
    burnt = queue.get(timeout=60)
    child.join()
    assert own_cpu_seconds() - before >= burnt >= 0.5  # a grandchild, reaped by the server
    # a process beside the run (here: started by a shell that exits at once, so it is no
    # descendant of ours) burns a core; none of it is the run's own
    burner = (f"{sys.executable} -c 'import time; t = time.time()\n"
              "while time.time() - t < 1.5: pass'")
    subprocess.run(["sh", "-c", f"{burner} > /dev/null 2>&1 &"], check=True)
    before, wall = own_cpu_seconds(), time.time()
    time.sleep(1.0)
    assert own_cpu_seconds() - before < 0.3 * (time.time() - wall)


def test_each_part_records_its_cpu_and_the_page_names_a_study_on_two_kinds(tiny_study,
                                                                           tmp_path):
    """A minute budget buys fewer learner updates on a slower CPU (3x fewer on one host of
    ours than on another), so host.json names the CPU of every part and the page says when
    a study's runs trained on more than one kind."""
    from pipeline.studies import records
    from pipeline.studies.loaded import Record
    from pipeline.studies.page import runs_table, slow_notice
    from pipeline.studies.speed import KEY

    page_path, kwargs, base = tiny_study
    host = json.loads((base / "runs" / "seed000-static" / "ours" / "mindagger-seed0"
                       / "host.json").read_text())
    assert host["parts"] and all(p["cpu"] == records.cpu_model() for p in host["parts"])
    assert records.cpu_model() not in ("", "?")
    trains = [p for p in host["parts"] if p["what"] == "train"]  # the speed measured first
    assert trains and all(p[KEY] > 0 for p in trains)
    assert f"| {trains[0][KEY]:.1f} |" in page_path.read_text()  # in the runs table

    def record(seed, cpu):
        part = {"what": "train", "started": "x", "wall_minutes": 10.0, "cpu_minutes": 20.0,
                "own_cpu_minutes": 20.0, **({} if cpu is None else {"cpu": cpu})}
        return Record("ours", "dagger", seed, tmp_path, {"learner_updates": [5.0]}, {},
                      {"cores": 2, "parts": [part]})

    one = {("ours", "dagger", 0): record(0, "A"), ("ours", "dagger", 1): record(1, "A"),
           ("ours", "dagger", 2): record(2, None)}
    assert "kinds of CPU" not in slow_notice(STATIC, one)
    assert "| A |" in runs_table(STATIC, one) and "| not recorded |" in runs_table(STATIC, one)
    two = {**one, ("ours", "dagger", 2): record(2, "B")}
    assert "trained on 2 kinds of CPU (A; B)" in slow_notice(STATIC, two)


def test_the_headline_names_a_slow_or_disturbed_run_among_its_seeds(tmp_path):
    """A run the page names slow (or disturbed) is pooled in the headline too; the README's
    row says so instead of hiding it."""
    from pipeline.studies.loaded import Record
    from pipeline.studies.page import headline

    name = STATIC.evaluations[0].name

    def record(variant, seed, updates, own=20.0):
        part = {"what": "train", "started": "x", "wall_minutes": 10.0, "cpu_minutes": 20.0,
                "own_cpu_minutes": own}
        return Record("ours", variant, seed, tmp_path,
                      {"learner_updates": [updates], "dataset_size": [100.0]},
                      {name: {"successes": 9, "episodes": 10}}, {"cores": 2, "parts": [part]})

    recs = {("ours", v, s): record(v, s, 1000.0) for v in ("mindagger", "dagger")
            for s in range(3)}
    assert "among them" not in headline(STATIC, recs)
    recs[("ours", "dagger", 2)] = record("dagger", 2, 300.0)
    recs[("ours", "mindagger", 1)] = record("mindagger", 1, 1000.0, own=15.0)
    line = headline(STATIC, recs)
    assert "among them dagger seed 2 slow, mindagger seed 1 disturbed: see the page" in line
