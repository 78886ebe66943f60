"""The one option tree: grammar, per-algorithm defaults and checks, errors before any work."""

import math

import pytest

from pipeline.__main__ import main
from pipeline.config.algorithms import ALGORITHMS, ALL, markdown_table
from pipeline.config.errors import ConfigError
from pipeline.config.resolve import help_text, make_config, preset
from pipeline.config.options import GROUPS, options
from pipeline.config.reopening import EVAL_OVERRIDES, RESUMABLE
from pipeline.config.renamed import RENAMED, RENAMED_UNTIL
from pipeline.runs.rundir import RunDir


@pytest.mark.parametrize("algo", ALL)
def test_one_grammar_works_for_every_algorithm(algo):
    config = make_config(algo, {"minutes": "3", "lr": "1e-3", "eval.every_minutes": "1",
                                "log.logger": "csv", "nodes": "2", "seed": "4"})
    assert config.budget.minutes == 3.0 and config.optim.lr == 1e-3
    assert config.eval.every_minutes == 1.0 and config.nodes.count == 2 and config.seed == 4
    assert make_config(algo, {"every_minutes": "2"}).eval.every_minutes == 2.0


@pytest.mark.parametrize("algo, args, fragment", [
    ("mindagger", ["minutes=nan"], "budget.minutes=nan: must be a finite number"),
    ("ppo", ["lr=inf"], "optim.lr=inf: must be a finite number"),
    ("dqn", ["gamma=-inf"], "loss.gamma=-inf: must be a finite number"),
    ("mindagger", ["alpha_decay=3"], "schedule.alpha_decay=3.0: must lie in [0, 1]"),
    ("dagger", ["beta0=1.5"], "schedule.beta0=1.5: must lie in [0, 1]"),
    ("ppo", ["clip_epsilon=1"], "loss.clip_epsilon=1.0: must lie in (0, 1)"),
    ("mindagger", ["batch_size=0"], "optim.batch_size=0: must lie in [1, inf]"),
    ("dqn", ["eps_frames=0"], "explore.eps_frames=0: must lie in [1, inf]"),
    ("mindagger", ["test_suite=course-tst"], "world.test_suite='course-tst': no such suite"),
    ("ppo", ["train_suite=nowhere.txt"], "world.train_suite='nowhere.txt': no such suite"),
    ("mindagger", ["eval.layouts=99"], "eval.layouts=99: the test suite 'course-test' has 10"),
    ("mindagger", ["nodes=65"], "nodes.count=65: this machine has"),
    ("mindagger", ["beta0=0.5"], "'schedule.beta0' applies to algo dagger, target-dagger only, not mindagger"),
    ("ppo", ["replay.capacity=5"], "'replay.capacity' applies to algo"),
    ("dqn", ["loss.depth_coef=0"], "applies to algo ppo, a3c, target-a3c only, not dqn"),
    ("mindagger", ["eval_every_minutes=1"], "did you mean 'eval.every_minutes'"),
    ("ppo", ["loss.depth_cof=0"], "did you mean 'loss.depth_coef'"),
    ("mindagger", ["batch_size=many"], "optim.batch_size='many': expected int"),
    ("mindagger", ["textures=shiny"], "world.textures='shiny': use one of static, random"),
    ("mindagger", ["minutes"], "not key=value"),
    ("ppo", ["minutes=0"], "no budget"),
    ("dqn", ["replay.min_size=10", "batch_size=64"], "replay.min_size=10"),
    ("ppo", ["image_size=16,16"], "at least 20x20"),
    ("mindagger", ["log.logger=nosuch"], "log.logger='nosuch': use one of csv"),
])
def test_bad_values_exit_2_with_one_line_and_no_run_directory(tmp_path, capsys, algo, args,
                                                              fragment):
    assert main(["train", "--algo", algo, f"runs_dir={tmp_path}", *args]) == 2
    err = capsys.readouterr().err
    assert fragment in err, err
    assert err.count("\n") == 1 and err.startswith("error: ")
    assert not any(tmp_path.iterdir())


def test_every_float_leaf_refuses_nan(capsys):
    for algo in ALL:
        config = preset(algo)
        for key, (_, f, algos) in options().items():
            if algo in algos and isinstance(config.get(key), float):
                with pytest.raises(ConfigError, match="finite"):
                    make_config(algo, {key: "nan"})


def test_help_lists_each_algorithms_own_options_and_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--algo", "ppo", "--help"])
    listing = capsys.readouterr().out
    assert "loss.depth_coef=1.0" in listing and "replay.capacity" not in listing
    assert "budget.minutes=15.0" in listing
    assert "replay.capacity=100000" in help_text("dqn")
    assert "replay.capacity=200000" in help_text("mindagger")
    assert "schedule.beta0" in help_text("dagger") and "schedule.beta0" not in help_text("bc")


def test_one_table_of_algorithms_with_one_spelling():
    assert tuple(ALGORITHMS) == ALL
    table = markdown_table()
    for name, row in ALGORITHMS.items():
        assert f"| `{name}` | {row.family} |" in table
    assert make_config("active-dagger").algo == "active-dagger"
    with pytest.raises(ConfigError, match="unknown; use one of mindagger"):
        make_config("deep_active_dagger")


def test_resume_may_change_only_the_resumable_options(tmp_path):
    config = make_config("ppo", {"runs_dir": str(tmp_path), "run_name": "r"})
    run = RunDir.create(config)
    with pytest.raises(ConfigError, match="cannot change here"):
        RunDir.resume(run.path, {"loss.gamma": "0.5"})
    with pytest.raises(ConfigError, match="cannot change here"):
        RunDir.resume(run.path, {"image_size": "32,32"})
    assert RunDir.resume(run.path, {"minutes": "3"}).config.budget.minutes == 3.0
    assert "budget.minutes" in RESUMABLE and "world.image_size" not in RESUMABLE
    with pytest.raises(ConfigError, match="no config.json"):
        RunDir.resume(tmp_path / "nowhere")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "config.json").write_text("")
    with pytest.raises(ConfigError, match="not valid JSON"):
        RunDir.resume(tmp_path / "broken")


def test_config_round_trips_through_its_json(tmp_path):
    for algo in ALL:
        config = make_config(algo, {"runs_dir": str(tmp_path), "run_name": algo, "lr": "0.002"})
        run = RunDir.create(config)
        again = RunDir.read(run.path).config
        assert again == config and math.isclose(again.optim.lr, 0.002)


def test_an_option_a_saved_run_predates_keeps_the_behaviour_the_run_had(monkeypatch):
    """A config.json written before ``net.compass`` (or ``world.spawn_anywhere``) existed reopens
    with the behaviour it had, even where the default has changed since (its checkpoint and
    dataset have no compass; its nodes spawned at the layout's spawn)."""
    from pipeline.config import resolve as config_module
    from pipeline.config.reopening import ABSENT_MEANS

    assert set(ABSENT_MEANS) <= set(options())
    saved = make_config("mindagger", {"net.compass": "true"}).to_dict()
    assert config_module.reopen_config(saved).net.compass is True
    del saved["net"]["compass"]
    monkeypatch.setitem(ABSENT_MEANS, "net.compass", False)
    assert config_module.reopen_config(saved).net.compass is False
    del saved["world"]["spawn_anywhere"]  # made before spawning anywhere: every episode at the spawn
    assert config_module.reopen_config(saved).world.spawn_anywhere == 0.0
    assert make_config("mindagger").world.spawn_anywhere == 0.5
    dqn = make_config("dqn", {}).to_dict()  # a leaf another family does not have: untouched
    assert "compass" not in dqn.get("net", {}) and config_module.reopen_config(dqn).algo == "dqn"


def test_spawn_anywhere_reaches_the_nodes_worlds_only():
    """The nodes' worlds spawn anywhere on the share asked for; the evaluation's never does
    (it starts every course at its spawn), and the other families refuse the option."""
    from pipeline.build import parts

    cfg = make_config("mindagger", {"world.spawn_anywhere": 0.25})
    assert parts.env_options(cfg)["spawn_anywhere"] == 0.25
    assert "spawn_anywhere" not in parts.env_options(cfg, evaluation=True)
    assert parts.env_options(make_config("dagger"))["spawn_anywhere"] == 0.5  # the default
    assert parts.env_options(make_config("dagger", {"world.spawn_anywhere": 0}))["spawn_anywhere"] == 0
    tiny = {"world.spawn_anywhere": 0.5, "world.image_size": (16, 16)}
    nodes = parts.world_factory(make_config("mindagger", tiny))(seed=0)
    held_out = parts.world_factory(make_config("mindagger", tiny), suite="course-test")(seed=0)
    assert nodes.base_env.task.config.spawn_anywhere == 0.5
    assert held_out.base_env.task.config.spawn_anywhere == 0.0
    with pytest.raises(ConfigError, match="spawn_anywhere"):
        make_config("mindagger", {"world.spawn_anywhere": 1.5})
    with pytest.raises(ConfigError, match="applies to"):
        make_config("ppo", {"world.spawn_anywhere": 0.5})


def test_world_expert_chooses_who_labels_the_imitation_states():
    from pipeline.build import parts

    assert parts.env_options(make_config("mindagger"))["expert"] == "demo"  # pi_t, seed 000
    assert parts.env_options(make_config("dagger", {"expert": "geodesic"}))["expert"] == "geodesic"
    with pytest.raises(ConfigError, match="expert"):
        make_config("mindagger", {"expert": "oracle"})
    with pytest.raises(ConfigError, match="applies to"):
        make_config("ppo", {"world.expert": "geodesic"})


def test_replay_keep_options_reach_the_disagreement_filter_of_the_minimal_algorithms():
    from pipeline.build import parts

    schedule, keep = parts.schedule_and_filter(make_config("mindagger"))  # the measured preset
    assert keep.margin == 0.6 and keep.agreeing == 0.0 and schedule.decay == 0.95
    seed000 = make_config("mindagger", {"alpha_decay": "0.975", "keep_margin": "0"})
    schedule, keep = parts.schedule_and_filter(seed000)
    assert keep.margin == 0.0 and schedule.decay == 0.975
    assert parts.schedule_and_filter(make_config("expert-mindagger"))[1].margin == 0.0
    keep = parts.schedule_and_filter(make_config("expert-mindagger", {"keep_margin": "0.7"}))[1]
    assert keep.margin == 0.7
    keep = parts.schedule_and_filter(make_config("mindagger", {"keep_agreeing": "0.1",
                                                                "seed": "3"}))[1]
    assert keep.agreeing == 0.1 and keep.seed == 3 and keep.margin == 0.6
    with pytest.raises(ConfigError, match="applies to"):
        make_config("dagger", {"replay.keep_margin": "0.7"})  # DAgger keeps every state
    with pytest.raises(ConfigError, match="applies to"):
        make_config("bc", {"replay.keep_agreeing": "0.1"})
    with pytest.raises(ConfigError, match="keep_margin"):
        make_config("mindagger", {"replay.keep_margin": "1.5"})


def test_eval_epsilon_reaches_only_the_imitation_evaluation_policy():
    from pipeline.build import networks, parts

    cfg = make_config("mindagger", {"eval.epsilon": "0.1", "image_size": "16,32"})
    net = networks.build_network(*networks.network_spec(cfg))
    assert parts.PolicyFactory(cfg, "eval").wrap(net).epsilon == 0.1
    assert parts.PolicyFactory(cfg, "nodes").wrap(net).epsilon == 0.0  # the nodes act greedily
    assert parts.PolicyFactory(make_config("mindagger"), "eval").wrap(net).epsilon == 0.0


@pytest.mark.parametrize("algo", ["mindagger", "dagger", "bc"])
def test_random_textures_take_their_own_defaults_unless_set(algo):
    """A textures=random (or heldout) run of the maze imitation presets takes RANDOM_TEXTURES
    where its options name nothing; a value the user gives wins; static runs, other families
    and a resumed run's saved config are untouched."""
    from pipeline.config.algorithms import RANDOM_TEXTURES
    from pipeline.config.resolve import reopen_config

    assert RANDOM_TEXTURES["net.jitter"] > 0
    assert make_config(algo).net.jitter == 0.0
    for textures in ("random", "heldout"):
        cfg = make_config(algo, {"textures": textures})
        assert all(cfg.get(key) == value for key, value in RANDOM_TEXTURES.items())
    assert make_config(algo, {"textures": "random", "jitter": "0"}).net.jitter == 0.0
    assert make_config(algo, {"world.textures": "random", "net.jitter": "0.1"}).net.jitter == 0.1
    saved = make_config(algo, {"textures": "random", "jitter": "0"}).to_dict()
    assert reopen_config(saved).net.jitter == 0.0  # the saved value, not the textures' default
    assert "with world.textures=random or heldout, unless set: net.jitter=0.3" in help_text(algo)
    assert "unless set" not in help_text("target-dagger")
    assert make_config("target-dagger", {"textures": "random"}).net.jitter == 0.0


#: A value other than the default for each renamed option's new key (its old spelling must give
#: the same config).
RENAMED_VALUES = {"target_net.mode": "soft", "target_net.interval": "7", "target_net.tau": "0.25",
                  "optim.optimiser": "sgd", "schedule.beta_pass_runs": "7",
                  "buzzwire.features": "estimated", "buzzwire.fenet": __file__,  # a file that is
                  "buzzwire.fenet_minutes": "2", "buzzwire.fenet_images": "1000",  # there
                  "buzzwire.fenet_trunk": "false", "buzzwire.reward": "sparse",
                  "buzzwire.noop": "false", "buzzwire.max_steps": "100"}


def _algo_of(key: str) -> str:
    return options()[key][2][0]


@pytest.fixture
def fresh_notes(monkeypatch):
    """Forget the notices this process printed (each old name is noted once per process)."""
    from pipeline.config import resolve as resolve_module

    monkeypatch.setattr(resolve_module, "_NOTED", set())


@pytest.mark.parametrize("old", sorted(RENAMED))
def test_an_old_option_name_still_works_with_one_notice(old, capsys, fresh_notes):
    new = RENAMED[old]
    assert new in options() and old not in options()
    assert set(RENAMED_VALUES) == set(RENAMED.values())
    algo, value = _algo_of(new), RENAMED_VALUES[new]
    assert make_config(algo, {old: value}) == make_config(algo, {new: value}) != make_config(algo)
    make_config(algo, {old: value})
    err = capsys.readouterr().err
    assert err == f"note: option {old} is now {new}; the old name goes in {RENAMED_UNTIL}\n"
    leaf = old.split(".")[-1]  # a bare old leaf too, where no option has that leaf now
    if all(k.split(".")[-1] != leaf for k in options()):
        assert make_config(algo, {leaf: value}) == make_config(algo, {new: value})
        assert capsys.readouterr().err == (f"note: option {leaf} is now {new}; the old name "
                                           f"goes in {RENAMED_UNTIL}\n")


def test_help_shows_only_the_new_option_names():
    for algo in ALL:
        text = help_text(algo)
        assert not [old for old in RENAMED if f"  {old}=" in text], algo


def _spelled_the_old_way(saved: dict) -> dict:
    """``saved`` (a config.json's tree) with every renamed key under its old name."""
    old_of = {new: old for old, new in RENAMED.items()}
    flat = {}
    for name, value in saved.items():
        flat.update({f"{name}.{leaf}": v for leaf, v in value.items()} if isinstance(value, dict)
                    else {name: value})
    out: dict = {}
    for key, value in flat.items():
        key = old_of.get(key, key)
        group, _, leaf = key.rpartition(".")
        (out.setdefault(group, {}) if group else out)[leaf] = value
    return out


@pytest.mark.parametrize("new", sorted(RENAMED_VALUES))
def test_a_config_json_with_old_option_names_reopens_to_the_same_values(new, capsys):
    from pipeline.config.resolve import reopen_config

    config = make_config(_algo_of(new), {new: RENAMED_VALUES[new]})
    old = _spelled_the_old_way(config.to_dict())
    assert old != config.to_dict()
    assert reopen_config(old) == config
    assert capsys.readouterr().err == ""  # an old run opens silently


def test_the_wire_group_is_the_buzzwire_group(capsys, fresh_notes):
    """``wire.*``, 0.1.0's group of the buzz wire's options, is ``buzzwire.*``: an override
    with the one-line note, a saved ``config.json``'s ``wire`` group silently; bare leaves
    resolve as before."""
    from pipeline.config.resolve import reopen_config

    config = make_config("wire-dqn-gt", {"wire.features": "estimated", "wire.max_steps": "50"})
    assert config.buzzwire.features == "estimated" and config.buzzwire.max_steps == 50
    assert capsys.readouterr().err == "".join(
        f"note: option wire.{leaf} is now buzzwire.{leaf}; the old name goes in "
        f"{RENAMED_UNTIL}\n" for leaf in ("features", "max_steps"))
    saved = config.to_dict()
    saved["wire"] = saved.pop("buzzwire")
    assert reopen_config(saved) == config
    assert reopen_config(saved, {"wire.fenet": __file__}, allowed=EVAL_OVERRIDES).buzzwire.fenet \
        == __file__  # python -m pipeline eval RUN=<dir> wire.fenet=...
    assert make_config("wire-dqn-gt", {"fenet": __file__, "noop": "false"}).buzzwire.noop is False
    assert "wire" not in config.to_dict() and "wire" not in GROUPS
    from pipeline.config import options_wire

    with pytest.warns(DeprecationWarning, match="options_wire.Wire is now BuzzWire"):
        assert options_wire.Wire is options_wire.BuzzWire

