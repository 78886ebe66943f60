"""The buzz wire's answers to the generic stages (:class:`pipeline.worlds.hooks.WorldHooks`):
a run that observes FENet's estimated features (``wire-dqn-ef``), or whose pixel network starts
from FENet's trunk (``wire-dqn-pixels``), has a FENet — its own ``<run>/fenet.pt``, trained
before the budget, or the one ``buzzwire.fenet`` names — loaded into its envs, its learner and
``load_agent``'s policy, and checked before an evaluation."""

from __future__ import annotations

from pathlib import Path

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from pipeline.config.algorithms import WIRE, algorithm
from pipeline.config.errors import ConfigError
from pipeline.worlds.buzzwire.fenet import load_fenet, save_fenet, table, train_fenet
from pipeline.worlds.buzzwire.parts import WireFactory, wire_options, wire_transforms
from pipeline.worlds.hooks import WorldHooks


def observes_fenet(config) -> bool:
    """The run's DQN observes FENet's estimated features (its envs run a FENet)."""
    return config.algo in WIRE and config.buzzwire.features == "estimated"


def needs_fenet(config) -> bool:
    """The run needs a FENet to train: it observes FENet's features, or its pixel network
    starts from FENet's trunk."""
    return observes_fenet(config) or (config.algo == "wire-dqn-pixels" and
                                      config.buzzwire.fenet_trunk)


def resolve_fenet(config, run_path) -> None:
    """A run observing estimated features with ``buzzwire.fenet=''`` uses ``<run>/fenet.pt`` (set
    in ``config`` in memory; ``config.json`` keeps '')."""
    if needs_fenet(config) and not config.buzzwire.fenet:
        config.buzzwire.fenet = str(Path(run_path) / "fenet.pt")


def require_fenet(config) -> None:
    """Before evaluating ``config`` (resolved): a ConfigError naming the fix where it observes
    estimated features and its FENet file is missing."""
    if not observes_fenet(config) or Path(config.buzzwire.fenet).is_file():
        return
    why = ("its run stopped before its FENet was trained; resume it" if config.algo ==
           "wire-dqn-ef" else "the run trained without one")
    raise ConfigError(f"option buzzwire.features='estimated': no FENet at {config.buzzwire.fenet} "
                      f"({why}); give buzzwire.fenet=runs/<a wire-dqn-ef run>/fenet.pt or a FENet "
                      "made by python -m pipeline.worlds.buzzwire.fenet")


def prepare_fenet(run, log=print) -> None:
    """Before a run's budget starts: train its own FENet (``buzzwire.fenet_minutes``) unless its
    ``fenet.pt`` exists already (a resumed run, or one given with ``buzzwire.fenet``)."""
    config = run.config
    if not needs_fenet(config) or Path(config.buzzwire.fenet).is_file():
        return
    net, report = train_fenet(tuple(config.world.image_size), minutes=config.buzzwire.fenet_minutes,
                              images=config.buzzwire.fenet_images, seed=config.seed, log=log)
    save_fenet(net, report, config.buzzwire.fenet)
    log(f"FENet saved to {config.buzzwire.fenet}:\n{table(report)}")


def init_network(cfg, network) -> None:
    """``wire-dqn-pixels`` with ``buzzwire.fenet_trunk`` takes its trunk from the run's FENet and
    freezes it."""
    from losses.networks import PixelQNet

    if algorithm(cfg.algo).network != "wire-q-pixels" or not cfg.buzzwire.fenet_trunk:
        return
    fenet = load_fenet(cfg.buzzwire.fenet)
    for module in network.modules():
        if isinstance(module, PixelQNet):
            module.load_trunk(fenet, freeze=True)


def env_factory(cfg, suite: str | None, evaluation: bool) -> WireFactory:
    return WireFactory(suite or cfg.world.train_suite, wire_options(cfg, evaluation),
                       wire_transforms(cfg))


def agent_policy(config, policy):
    """A ``wire-dqn-ef`` run acts on FENet's features of the image."""
    if not observes_fenet(config):
        return policy
    require_fenet(config)
    return EstimatedFeatures(load_fenet(config.buzzwire.fenet), policy)


class EstimatedFeatures(TensorDictModuleBase):
    """``policy`` on FENet's ``features`` of the observation's ``pixels``, where the
    observation holds no ``features`` (a Gymnasium ``mindagger/BuzzWire-v0`` observation); an
    observation that has them (the run's TorchRL env, with its transforms) is used as it is."""

    def __init__(self, fenet, policy):
        super().__init__()
        self.fenet, self.policy = fenet.eval(), policy
        self.in_keys = ["pixels", *[k for k in policy.in_keys if k != "pixels"]]
        self.out_keys = [*policy.out_keys, "features"]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if "features" not in tensordict.keys():
            tensordict.set("features", self.fenet.predict(tensordict.get("pixels")))
        return self.policy(tensordict)


HOOKS = WorldHooks(env_factory=env_factory, resolve_paths=resolve_fenet,
                   before_budget=prepare_fenet, init_network=init_network,
                   check_trained=require_fenet, agent_policy=agent_policy)
