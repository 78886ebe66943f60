"""The training (or evaluation) world of an algorithm preset, for outside code:
``gymnasium.make("mindagger/Course-v0", algo="dagger")`` and, for TorchRL, :func:`make_env`.

The world is read off the very factory the agent nodes build (:func:`pipeline.build.parts.
world_factory`): suite, textures, view size and crop, spawn rule, time limit, rewards, depth;
the heading sensor becomes the env's ``compass=True`` where the network reads it (our nodes add
it with the :class:`losses.Compass` transform). An explicit env option overrides the preset's
value; ``config=`` takes pipeline options as ``make train ARGS=`` does (``{"textures":
"random"}``). The Gymnasium ids' entry points are the ``*_env`` functions below, so a plain
``gymnasium.make("mindagger/Course-v0")`` (no ``algo``) is the env of :mod:`envs.gym_env` as
it always was.
"""

from __future__ import annotations

#: Which id an algorithm's world is driven through (the algorithm table's ``world`` column).
ALGO_WORLD_IDS = {"maze": "mindagger/Course-v0", "target": "mindagger/TargetNav-v0",
                  "buzzwire": "mindagger/BuzzWire-v0"}


def preset_world(algo: str, evaluation: bool = False, config: dict | None = None) -> dict:
    """The env options (:class:`envs.core.NavConfig` or :class:`envs.buzzwire.task.BuzzConfig`
    fields, with ``world``) of ``algo``'s training world, or of its held-out evaluation's with
    ``evaluation=True``; ``config``: pipeline options of the run (``make train ARGS=``)."""
    return world_options(preset_config(algo, config), evaluation)


def preset_config(algo: str, config: dict | None = None):
    """The run config of ``algo`` with the pipeline options ``config`` (checked)."""
    from pipeline.config.resolve import make_config

    return make_config(algo, {k: str(v) for k, v in (config or {}).items()})


def world_options(cfg, evaluation: bool = False) -> dict:
    """:func:`preset_world` of a run config ``cfg``."""
    from pipeline.build import parts

    factory = _factory(cfg, evaluation)
    options = {"world": "course", "suite": factory.suite, **factory.options}
    if hasattr(factory, "textures"):
        options["textures"] = factory.textures
    if parts.reads_compass(cfg):  # our nodes add it with the losses.Compass transform
        options["compass"] = True
    if options["world"] == "buzzwire" and parts.algorithm(cfg.algo).network == "wire-q-features":
        options["features_obs"] = True  # the Gymnasium env observes features only when asked
    return options


def _factory(cfg, evaluation: bool):
    """The nodes' world factory of ``cfg``, or its held-out evaluation's."""
    from pipeline.build import parts

    if evaluation:
        return parts.world_factory(cfg, cfg.world.test_suite, parts.test_textures(cfg))
    return parts.world_factory(cfg)


def gym_options(algo: str, evaluation: bool = False, config: dict | None = None,
                **overrides) -> dict:
    """:func:`preset_world` with ``overrides`` (env options) on top: the keyword arguments of
    the Gymnasium env of ``algo``."""
    return {**preset_world(algo, evaluation, config), **overrides}


def make_env(algo: str, seed: int | None = None, evaluation: bool = False,
             config: dict | None = None, **overrides):
    """The TorchRL env of ``algo``'s training world, with the transforms its nodes append (the
    heading sensor, a recurrent network's previous action and reward, the buzz wire's FENet):
    what one agent node drives. ``overrides``: env options on top of the preset's."""
    factory = _factory(preset_config(algo, config), evaluation)
    factory.options.update({k: v for k, v in overrides.items()
                            if k not in ("suite", "textures")})
    factory.suite = overrides.get("suite", factory.suite)
    if "textures" in overrides:
        factory.textures = overrides["textures"]
    return factory(seed=seed)


def _gym_env(id_world: str, options: dict):
    """The Gymnasium env of an id: ``algo=`` gives that preset's world (``evaluation=True``:
    its held-out world); without it, the id's own world with ``options``."""
    from envs.outside import make_world

    algo = options.pop("algo", None)
    evaluation, config = options.pop("evaluation", False), options.pop("config", None)
    if algo is None:
        if evaluation or config:
            raise ValueError("evaluation= and config= choose a preset's world; give algo= too")
        if "family" in options:  # the old keyword of world= (envs.core.renamed_world)
            return make_world(**options)
        return make_world(options.pop("world", id_world), **options)
    merged = gym_options(algo, evaluation, config, **options)
    if not {_world_of(merged), id_world} <= MAZES and _world_of(merged) != id_world:
        from pipeline.config.algorithms import algorithm

        right = ALGO_WORLD_IDS[algorithm(algo).world]
        raise ValueError(f"algo={algo!r} trains in the {_world_of(merged)!r} world; make it with "
                         f"gymnasium.make({right!r}, algo={algo!r})")
    return make_world(**merged)


#: Worlds that differ only in their defaults (suite, spawn): either id drives a maze preset.
MAZES = {"course", "labmaze"}


def _world_of(options: dict) -> str:
    return options.get("world", "course")


def course_env(**options):
    """Entry point of ``mindagger/Course-v0``."""
    return _gym_env("course", options)


def labmaze_env(**options):
    """Entry point of ``mindagger/LabMaze-v0``."""
    return _gym_env("labmaze", options)


def target_env(**options):
    """Entry point of ``mindagger/TargetNav-v0``."""
    return _gym_env("target", options)


def buzzwire_env(**options):
    """Entry point of ``mindagger/BuzzWire-v0``."""
    return _gym_env("buzzwire", options)


def preset_table() -> str:
    """The Markdown table of docs/outside.md: per preset, the Gymnasium id and the env options
    ``algo=`` gives (training world; the held-out world differs in suite and spawn)."""
    from pipeline.config.algorithms import ALGORITHMS, algorithm

    rows = ["| `algo=` | id | options of the training world |", "|---|---|---|"]
    for algo in ALGORITHMS:
        options = preset_world(algo)
        shown = ", ".join(f"{k}={v!r}" for k, v in options.items() if k != "world")
        rows.append(f"| `{algo}` | `{ALGO_WORLD_IDS[algorithm(algo).world]}` | `{shown}` |")
    return "\n".join(rows)


TABLE_MARKS = ("<!-- begin preset table -->", "<!-- end preset table -->")


def write_preset_table(path="docs/outside.md") -> None:
    """Put :func:`preset_table` between the :data:`TABLE_MARKS` of ``path``."""
    from pathlib import Path

    page = Path(path)
    text = page.read_text()
    head, rest = text.split(TABLE_MARKS[0], 1)
    tail = rest.split(TABLE_MARKS[1], 1)[1]
    page.write_text(f"{head}{TABLE_MARKS[0]}\n{preset_table()}\n{TABLE_MARKS[1]}{tail}")
