"""Agent nodes: 2 worker processes on the real maze env (32x32, 2-second runs) on 2 CPUs."""

import functools
import os

import pytest
import torch
from tests.helpers.tiny_nets import PixelMeanNet
from torchrl.envs.transforms import Transform

import envs
from collectors import (AgentNodeError, AgentNodes, MixturePolicy, make_parts,
                        make_dataset, node_seeds, write_filter_of)

SIZE = (32, 32)
ENV = functools.partial(envs.make_env, image_size=SIZE, depth=False, time_limit=2.0)


class FailAtStep(Transform):
    """Test fault: raise (or die without a traceback) at the ``step``-th env step."""

    def __init__(self, step, hard=False):
        super().__init__()
        self.step, self.hard, self.count = step, hard, 0

    def _step(self, tensordict, next_tensordict):
        self.count += 1
        if self.count >= self.step:
            if self.hard:
                os._exit(3)
            raise RuntimeError("injected failure")
        return next_tensordict


def faulty_env(seed, faulty_seed, hard):
    env = ENV(seed=seed)
    return env.append_transform(FailAtStep(60, hard)) if seed == faulty_seed else env


PARTS = {"mindagger": ("alpha-decay", "disagreement"), "dagger": ("beta-decay", "all")}


def build(tmp_path, env_factory=ENV, algorithm="mindagger", **kwargs):
    schedule, write_filter = make_parts(*PARTS[algorithm])
    dataset = make_dataset(tmp_path, SIZE, write_filter=write_filter, capacity=20_000, seed=0)
    policy = MixturePolicy(PixelMeanNet(), schedule, seed=1)
    return AgentNodes(env_factory, policy, dataset, num_nodes=2, seed=3, **kwargs), dataset


def worker_environment(pid):
    """The environment a worker process started with (Linux)."""
    with open(f"/proc/{pid}/environ") as file:
        return file.read().split("\0")


def newest_version(dataset):
    return int(dataset[: len(dataset)]["policy_version"].max()) if len(dataset) else -1


def test_two_nodes_grow_the_dataset_stamp_versions_and_shut_down(tmp_path):
    torch.manual_seed(0)
    user_set = "LP_NUM_THREADS" in os.environ
    nodes, dataset = build(tmp_path, algorithm="dagger", worker_nice=3)
    try:
        nodes.start()
        nodes.wait_until(lambda: len(dataset) >= 40, timeout=60)
        niceness = [os.getpriority(os.PRIO_PROCESS, proc.pid) for proc in nodes.collector.procs]
        for _ in range(3):
            nodes.update_policy_weights_()
        # runs begun after the pushes act with (and are stamped by) the new weights
        nodes.wait_until(lambda: newest_version(dataset) == 3, timeout=60)
        stored = dataset[: len(dataset)]
        environments = [worker_environment(proc.pid) for proc in nodes.collector.procs]
        write_filter = write_filter_of(dataset)
    finally:
        nodes.shutdown()
    assert not any(proc.is_alive() for proc in nodes.collector.procs)
    assert niceness == [os.getpriority(os.PRIO_PROCESS, 0) + 3] * 2  # they yield to the learner
    cap = os.environ.get("LP_NUM_THREADS", "0")  # a value the user set is kept; else no
    # rasteriser thread beside the worker's own (envs.gl)
    assert all(f"LP_NUM_THREADS={cap}" in environment for environment in environments)
    assert ("LP_NUM_THREADS" in os.environ) == user_set  # the parent's environment is restored
    assert set(stored["node_id"].tolist()) == {0, 1}
    assert len(dataset) == write_filter.states_kept == write_filter.states_seen  # KeepAll
    versions = stored["policy_version"]
    assert versions.min() == 0 and nodes.policy_version == 3
    assert (stored[("next", "policy_version")] >= versions).all()
    assert len(set(stored["layout_id"].tolist())) > 1  # a random layout per run
    assert min(nodes.stats()["runs"]) >= 2
    reopened = make_dataset(tmp_path, SIZE, capacity=20_000)  # shutdown saved the dataset
    assert len(reopened) == len(dataset)


@pytest.mark.parametrize("hard", [False, True], ids=["raises", "dies"])
@pytest.mark.serial
def test_a_failing_node_is_reported_and_written_states_are_kept(tmp_path, hard):
    env_factory = functools.partial(faulty_env, faulty_seed=node_seeds(3, 2)[1], hard=hard)
    nodes, dataset = build(tmp_path, env_factory, algorithm="dagger")
    try:
        nodes.start()
        with pytest.raises(AgentNodeError) as failure:
            nodes.wait_until(lambda: False, timeout=10)  # the reporting deadline
    finally:
        nodes.shutdown()
    # read once the healthy node has stopped too: while it writes, its filter counts a batch
    # a moment before the storage commits it (`make test` once saw 100 counted, 80 stored)
    kept = write_filter_of(dataset).states_kept
    assert len(dataset) == kept > 0  # every state written before the failure is there
    error = failure.value
    assert error.node == 1 and error.status["seed"] == nodes.seeds[1]
    assert isinstance(error.status["layout_id"], int)
    assert f"layout {error.status['layout_id']}" in str(error)
    if hard:
        assert "exit code 3" in str(error)
    else:
        assert "injected failure" in str(error)
        assert "test_collectors_nodes.py" in error.worker_traceback  # the worker's own frames
    with pytest.raises(AgentNodeError):
        nodes.check()  # the failure stays reported
    assert len(make_dataset(tmp_path, SIZE, capacity=20_000)) >= kept


def _parent_and_modules(queue):
    import sys

    queue.put((os.getppid(), "torchrl" in sys.modules))


def test_workers_start_from_the_fork_server_and_the_programs_start_method_stays():
    import multiprocessing

    from collectors import start

    before = multiprocessing.get_start_method()  # 'spawn': import torchrl sets it
    with start.global_start_method() as ctx:
        assert multiprocessing.get_start_method() == "forkserver"
        queue = ctx.Queue()
        child = ctx.Process(target=_parent_and_modules, args=(queue,))
        child.start()
        parent, preloaded = queue.get(timeout=60)
        child.join(timeout=60)
    assert multiprocessing.get_start_method() == before
    assert parent != os.getpid() and preloaded  # forked by the server, torchrl already there
    with pytest.raises(ValueError, match="MINDAGGER_START_METHOD='fork'"):
        start.mp_context("fork")


_PRESTART = """
import multiprocessing, sys
from multiprocessing import forkserver
from pipeline.__main__ import _prestart, build_parser
def server():
    return forkserver._forkserver._forkserver_pid is not None
bad = build_parser("mindagger").parse_args(["train", "--algo", "mindagger", "optim.lr=abc"])
_prestart(bad, {"optim.lr": "abc"})  # a bad option: its error line, no server
started_on_bad = server()
good = build_parser("mindagger").parse_args(["train", "--algo", "mindagger"])
_prestart(good, {})
torch_before = "torch" in sys.modules
unset = multiprocessing.get_start_method(allow_none=True)
import torchrl  # sets 'spawn' where the program set nothing
print(started_on_bad, server(), torch_before, unset, multiprocessing.get_start_method())
"""


def test_the_command_line_starts_the_fork_server_first_and_leaves_the_start_method_unset():
    """``python -m pipeline train`` with good options starts the fork server before it imports
    torch (the server imports on the other core meanwhile), one with a bad option does not;
    starting it must not fix the program's start method, or ``import torchrl`` cannot set
    'spawn' and a lock it makes fails to reach a node."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _PRESTART], capture_output=True, text=True,
                         timeout=120, env={**os.environ, "MUJOCO_GL": "egl"})
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["False", "True", "False", "None", "spawn"], out.stdout


def _modules_a_first_module_output_imports(queue):
    import sys

    from tensordict import TensorDict
    from tensordict.nn import TensorDictModule

    before = set(sys.modules)
    module = TensorDictModule(torch.nn.Linear(2, 2), in_keys=["x"], out_keys=["y"])
    module(TensorDict({"x": torch.zeros(3, 2)}, [3]))
    queue.put(sorted(set(sys.modules) - before))


def test_a_node_imports_nothing_on_its_first_module_output():
    """A forked node's first TensorDictModule output imports no module (tensordict imports
    pandas there where it is installed): the fork server preloaded it, once for every node."""
    from collectors.start import mp_context

    ctx = mp_context()
    queue = ctx.Queue()
    child = ctx.Process(target=_modules_a_first_module_output_imports, args=(queue,))
    child.start()
    try:
        imported = queue.get(timeout=120)
    finally:
        child.join(timeout=30)
    assert imported == [], (f"each node imports {len(imported)} modules again "
                            f"({', '.join(imported[:6])}, ...): add them to PRELOAD")
