"""Checks of a whole :class:`~pipeline.config.options.Config` before any work starts.

Every leaf that applies to the run's algorithm is checked for its type's sanity (no NaN or
infinity in any float), its choices and its declared range; then the checks that involve
several leaves or the machine: a budget is set, suites exist, layout indices exist, the node
count fits the machine, replay sizes are ordered, the run stays inside ``log.runs_dir``, the
learner device exists, the logger's package is installed. Each failure is one
:class:`ConfigError` line naming key, value and what is allowed.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

from pipeline.config.errors import ConfigError

#: Agent nodes per CPU the check allows (each node renders its own world in a process).
NODES_PER_CPU = 4
#: Slots of the schedules' shared run counters (collectors.schedules.DEFAULT_MAX_NODES).
MAX_NODES = 64


def validate(config) -> None:
    """Raise :class:`ConfigError` for the first bad option of ``config``."""
    from pipeline.config.options import options

    for key, (_, f, algos) in options().items():
        if config.algo in algos:
            _check_leaf(key, config.get(key), f.metadata)
    _check_budget(config)
    _check_reproducible(config)
    _check_world(config)
    _check_nodes(config)
    _check_family(config)
    _check_paths(config.log)
    _check_device(config.device)
    _check_logger(config.log.logger)


def _fail(key: str, value, need: str):
    raise ConfigError(f"option {key}={value!r}: {need}")


def _check_leaf(key: str, value, meta: dict) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        _fail(key, value, "must be a finite number (NaN and infinity are refused)")
    if meta["choices"] and value not in meta["choices"]:
        _fail(key, value, f"use one of {', '.join(meta['choices'])}")
    lo, hi = meta["lo"], meta["hi"]
    if lo is None and hi is None or isinstance(value, (bool, str, tuple)):
        return
    low_ok = lo is None or (value > lo if meta["lo_open"] else value >= lo)
    high_ok = hi is None or (value < hi if meta["hi_open"] else value <= hi)
    if not (low_ok and high_ok):
        left, right = "(" if meta["lo_open"] else "[", ")" if meta["hi_open"] else "]"
        _fail(key, value, f"must lie in {left}{'-inf' if lo is None else lo}, "
                          f"{'inf' if hi is None else hi}{right}")


def _check_budget(config) -> None:
    b = config.budget
    if not (b.minutes or b.learner_updates or (config.family == "imitation" and b.agent_runs)
            or (config.family == "rl" and b.frames)):
        raise ConfigError("no budget: set budget.minutes, budget.learner_updates or "
                          + ("budget.agent_runs" if config.family == "imitation"
                             else "budget.frames") + " above 0")


def _check_reproducible(config) -> None:
    """The reproducible mode cannot end or evaluate by the clock: wall time differs per run."""
    if not config.deterministic:
        return
    if config.budget.minutes:
        _fail("budget.minutes", config.budget.minutes, "deterministic=true ends by count, not "
              "by the clock: set minutes=0 and learner_updates=N (or "
              + ("agent_runs" if config.family == "imitation" else "frames") + "=N)")


def suite_size(name: str, key: str, world: str = "maze") -> int:
    """How many layouts (``world='buzzwire'``: wires; 0 for the drawn training wires) suite
    ``name`` holds; a :class:`ConfigError` naming ``key`` if none."""
    if world == "buzzwire":
        return _wire_suite_size(name, key)
    if world == "target":
        return len(_target_scenes(name, key)[1])
    from envs.suites import SUITES, load_suite

    if name not in SUITES and not (name.endswith(".txt") and Path(name).is_file()):
        _fail(key, name, f"no such suite; use one of {', '.join(SUITES)} or the path of an "
                         "existing suite file ending in .txt")
    try:
        return len(load_suite(name))
    except (OSError, ValueError) as err:
        _fail(key, name, f"the suite file cannot be read ({err})")


def _target_scenes(name: str, key: str) -> tuple:
    """(scenes, (scene, target) pairs) of target suite ``name``; a ConfigError naming ``key``."""
    from envs.targets import TARGET_SUITES, load_target_suite, pairs

    if name not in TARGET_SUITES and not (name.endswith(".txt") and Path(name).is_file()):
        _fail(key, name, f"no such target suite; use one of {', '.join(TARGET_SUITES)} or the "
                         "path of an existing target suite file ending in .txt")
    try:
        scenes = load_target_suite(name)
    except (OSError, ValueError) as err:
        _fail(key, name, f"the target suite file cannot be read ({err})")
    return scenes, pairs(scenes)


def _check_target(config) -> None:
    """Seed 001's protocol: the shortest-path expert labels; a network with one head per
    training scene is evaluated only on those scenes (a scene's id picks its head)."""
    from pipeline.config.algorithms import SIAMESE

    w = config.world
    if config.family == "imitation" and w.expert != "geodesic":
        _fail("world.expert", w.expert, "the target scenes have no demonstration: use geodesic "
              "(the shortest collision-free path to the drawn target)")
    if config.family == "rl" and config.loss.depth_coef > 0 and config.algo in SIAMESE:
        _fail("loss.depth_coef", config.loss.depth_coef, "the siamese network has no depth heads: "
              "use 0")
    if config.net.shared_head or config.algo not in SIAMESE:
        return
    train, _ = _target_scenes(w.train_suite, "world.train_suite")
    test, _ = _target_scenes(w.test_suite, "world.test_suite")
    grids = [scene.rows for scene in train]
    strangers = [s.name for i, s in enumerate(test) if i >= len(grids) or s.rows != grids[i]]
    if strangers:
        _fail("world.test_suite", w.test_suite, f"its scenes {strangers[:3]} are not the "
              f"training scenes of {w.train_suite!r} in the same order, and this network has one "
              "head per training scene: set net.shared_head=true to evaluate on other scenes")


def _wire_suite_size(name: str, key: str) -> int:
    from envs.buzzwire.wires import SUITES, load_wires

    if name not in SUITES and not (name.endswith(".txt") and Path(name).is_file()):
        _fail(key, name, f"no such wire suite; use one of {', '.join(SUITES)} or the path of "
                         "an existing wire suite file ending in .txt")
    if name == "wire-train":
        return 0
    try:
        return len(load_wires(name))
    except (OSError, ValueError) as err:
        _fail(key, name, f"the wire suite file cannot be read ({err})")


def _check_world(config) -> None:
    from pipeline.config.algorithms import algorithm

    w, world = config.world, algorithm(config.algo).world
    size = w.image_size
    if len(size) != 2 or min(size) < 8 or max(size) > 1024:
        _fail("world.image_size", size, "give H,W between 8 and 1024, e.g. 48,64")
    suite_size(w.train_suite, "world.train_suite", world)
    count = suite_size(w.test_suite, "world.test_suite", world)
    if world == "buzzwire":
        _check_wire(config, count)
    if world == "target":
        _check_target(config)
    if config.eval.layouts > count:
        _fail("eval.layouts", config.eval.layouts, f"the test suite {w.test_suite!r} has "
              f"{count} layouts; use 0 (all) to {count}")


def _check_wire(config, count: int) -> None:
    from pipeline.config.algorithms import algorithm

    wire, network = config.buzzwire, algorithm(config.algo).network
    if count == 0:
        _fail("world.test_suite", config.world.test_suite, "the evaluation needs fixed wires: "
              "use wire-sine-50, wire-multisine-50 or a wire suite file")
    if network == "wire-q-features" and wire.features == "none":
        _fail("buzzwire.features", wire.features, f"{config.algo} acts on features: use truth or "
              "estimated")
    if network != "wire-q-features" and wire.features != "none":
        _fail("buzzwire.features", wire.features, f"{config.algo} acts on pixels: use none")
    size = config.noise.gaussian_blur
    if size and (size < 3 or size % 2 == 0):
        _fail("noise.gaussian_blur", size, "give an odd kernel size of at least 3 (e.g. 21, 31, "
              "41) or 0 for none")
    if config.noise.motion_blur == 1:
        _fail("noise.motion_blur", 1, "give a kernel length of at least 2 (e.g. 5, 10, 20) or "
              "0 for none")
    if wire.fenet and not Path(wire.fenet).is_file():
        _fail("buzzwire.fenet", wire.fenet, "no such file; give the fenet.pt of a run that "
              "trained one (runs/<run>/fenet.pt) or '' to train one at the start")


def available_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _check_nodes(config) -> None:
    if config.nodes.backend == "ray":
        return _check_ray(config)
    if config.nodes.restart:
        _fail("nodes.restart", "true", "it replaces dead Ray actors: add nodes.backend=ray (a "
              "local node that dies stops the run, which make train RUN=<run> resumes)")
    if config.ray.num_gpus_learner:
        _fail("ray.num_gpus_learner", config.ray.num_gpus_learner, "it reserves GPUs in a Ray "
              "cluster: add nodes.backend=ray, or use device=cuda with local nodes")
    cpus = available_cpus()
    limit = min(MAX_NODES, NODES_PER_CPU * cpus)
    if config.nodes.count > limit:
        _fail("nodes.count", config.nodes.count, f"this machine has {cpus} CPUs and each node "
              f"is a process rendering its own world; use at most {limit}")


def _check_ray(config) -> None:
    """Ray nodes: the package installed, a cluster address, no more nodes than the schedule's
    counters hold; the reproducible mode takes its turns in this process."""
    import importlib.util

    if config.deterministic:
        _fail("nodes.backend", "ray", "deterministic=true runs the nodes in this process: use "
              "nodes.backend=local")
    if importlib.util.find_spec("ray") is None:
        _fail("nodes.backend", "ray", "Ray is not installed: pip install -e '.[ray]'")
    address = config.ray.address
    if address not in ("local", "auto") and not re.fullmatch(r"(ray://)?[\w.-]+:\d+", address):
        _fail("ray.address", address, "use local, auto or host:port of the head (ray start "
              "--head prints it)")
    if config.nodes.count > MAX_NODES:
        _fail("nodes.count", config.nodes.count, f"the schedule and write-filter counters hold "
              f"at most {MAX_NODES} nodes")
    _check_learner_gpus(config)


def _check_learner_gpus(config) -> None:
    """``ray.num_gpus_learner``: the learner trains on one of the GPUs it reserves, so they
    must be visible to this process and the device not forced to the CPU."""
    count = config.ray.num_gpus_learner
    if not count:
        return
    if config.device == "cpu":
        _fail("ray.num_gpus_learner", count, "the learner would reserve GPUs it does not use "
              "with device=cpu: set device=auto (or cuda), or ray.num_gpus_learner=0")
    import torch

    visible = torch.cuda.device_count() if torch.cuda.is_available() else 0
    if visible < count:
        _fail("ray.num_gpus_learner", count, f"this process (the learner) sees {visible} CUDA "
              "device(s); run it on a machine with that many GPUs, or lower the count (0: the "
              "learner trains on the CPU)")


def _check_family(config) -> None:
    from pipeline.config.algorithms import DQN, algorithm

    if config.family == "rl" and config.algo in DQN:
        r, e = config.replay, config.explore
        if not config.optim.batch_size <= r.min_size <= r.capacity:
            _fail("replay.min_size", r.min_size, f"must lie between optim.batch_size="
                  f"{config.optim.batch_size} and replay.capacity={r.capacity}")
        if e.eps_end > e.eps_init:
            _fail("explore.eps_end", e.eps_end, f"must not exceed explore.eps_init={e.eps_init}")
    elif config.family == "rl":
        h, w = config.observed_size
        if min(h, w) < 20 and algorithm(config.algo).network == "nav-a3c-d1d2":
            _fail("world.image_size", config.world.image_size, "NavA3C+D1D2 needs frames of "
                  "at least 20x20 after the crop, e.g. 24,32")
    elif config.replay.min_size > config.replay.capacity:
        _fail("replay.min_size", config.replay.min_size,
              f"must not exceed replay.capacity={config.replay.capacity}")


def _check_paths(log) -> None:
    """A run stays inside ``log.runs_dir``: no ``..`` there, a plain folder name as run_name."""
    if ".." in Path(log.runs_dir).parts:
        _fail("log.runs_dir", log.runs_dir, "give the folder without '..' (an absolute path "
              "if it lies above this one)")
    name = log.run_name
    if name and (name in (".", "..") or "/" in name or "\\" in name or name != name.strip()):
        _fail("log.run_name", name, "give a plain folder name (no '/', no '..', no leading or "
              "trailing spaces); the run is made inside log.runs_dir")


def _check_device(device: str) -> None:
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            _fail("device", device, "no CUDA device is visible here; use device=cpu or auto")


def _check_logger(kind: str) -> None:
    from importlib.util import find_spec

    package = {"tensorboard": "tensorboard", "wandb": "wandb", "mlflow": "mlflow"}.get(kind)
    if package and find_spec(package) is None:
        _fail("log.logger", kind, f"the {package} package is not installed; "
              f".venv/bin/pip install {package} or use log.logger=csv")
