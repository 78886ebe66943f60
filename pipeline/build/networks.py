"""The networks of the algorithms, as a table: :data:`NETWORKS` maps a kind (an algorithm
row's ``network``) to its builder; :func:`network_spec` gives the (kind, options) of a config
that :func:`build_network` rebuilds (what ``policy.pt`` stores); :func:`network_module` wraps a
network as the TensorDict module the loss trains and the nodes act with. The view a network
sees is the config's ``observed_size`` (:class:`pipeline.config.options.Config`)."""

from __future__ import annotations

import torch
from torch import nn

from envs.actions import NUM_ACTIONS
from pipeline.config.algorithms import algorithm
from pipeline.worlds import hooks


def reads_compass(cfg) -> bool:
    """Whether the imitation network reads the heading sensor (``net.compass``, seed000 only)."""
    return algorithm(cfg.algo).network == "seed000" and cfg.net.compass


def network_spec(cfg) -> tuple[str, dict]:
    """(kind, options) that rebuild the learner's network with :func:`build_network`."""
    kind = algorithm(cfg.algo).network
    in_hw = list(cfg.observed_size)
    if kind == "seed000":
        return kind, {"in_hw": in_hw, "dropout": cfg.net.dropout, "compass": reads_compass(cfg),
                      "input_norm": cfg.net.input_norm}
    if kind in ("siamese", "siamese-ac"):
        from envs.targets import load_target_suite

        return kind, {"in_hw": in_hw, "embed": cfg.net.embed,
                      "dropout": cfg.net.dropout if cfg.family == "imitation" else 0.0,
                      "num_scenes": len(load_target_suite(cfg.world.train_suite)),
                      "shared_head": cfg.net.shared_head}
    if kind == "uniform":
        return kind, {}
    if algorithm(cfg.algo).world == "buzzwire":
        actions = 27 if cfg.buzzwire.noop else 26
        return kind, ({"num_actions": actions} if kind == "wire-q-features"
                      else {"in_hw": in_hw, "num_actions": actions})
    return kind, {"in_hw": in_hw}


def observation_spec(cfg) -> tuple[str, tuple, torch.dtype]:
    """(key, shape, dtype) of the observation the network reads (what DQN's replay stores)."""
    if algorithm(cfg.algo).network == "wire-q-features":
        from envs.buzzwire.features import FEATURE_DIM

        return "features", (FEATURE_DIM,), torch.float32
    return "pixels", (*cfg.observed_size, 3), torch.uint8


def _seed000(o):
    from losses import Seed000Net

    return Seed000Net(tuple(o["in_hw"]), dropout=o.get("dropout", 0.0),
                      compass=o.get("compass", False), input_norm=o.get("input_norm", "batch"))


def _seed000_q(o):
    from losses import make_q_network

    return make_q_network(in_hw=tuple(o["in_hw"]), dropout=0.0,
                          num_actions=o.get("num_actions", NUM_ACTIONS))


def _nav_q(o):
    from losses import make_nav_q_network

    return make_nav_q_network(tuple(o["in_hw"]), o.get("num_actions", NUM_ACTIONS))


def _nav_a3c_d1d2(o):
    from losses import make_nav_a3c_d1d2

    return make_nav_a3c_d1d2(**{**o, "in_hw": tuple(o["in_hw"])}).network


def _wire_q_features(o):
    from losses import make_feature_q_network

    return make_feature_q_network(o.get("num_actions", 27))


def _wire_q_pixels(o):
    from losses import make_pixel_q_network

    return make_pixel_q_network(tuple(o["in_hw"]), o.get("num_actions", 26))


def _siamese(o):
    from losses.networks import SiameseTargetNet

    return SiameseTargetNet(**{**o, "in_hw": tuple(o["in_hw"])})


#: network kind (an algorithm row's ``network``) -> its builder from the saved options.
NETWORKS = {
    "seed000": _seed000, "seed000-q": _seed000_q, "nav-q": _nav_q,
    "nav-a3c-d1d2": _nav_a3c_d1d2, "wire-q-features": _wire_q_features,
    "wire-q-pixels": _wire_q_pixels, "siamese": _siamese,
    "siamese-ac": lambda o: actor_critic_module("siamese-ac", {**o, "in_hw": tuple(o["in_hw"])}),
    "uniform": lambda o: actor_critic_module("uniform", o),
}
#: The kinds whose output is Q-values (epsilon-greedy acting).
Q_NETWORKS = ("nav-q", "seed000-q", "wire-q-features", "wire-q-pixels")


def build_network(kind: str, options: dict) -> nn.Module:
    """The network of ``kind`` (:data:`NETWORKS`) from ``options`` (:func:`network_spec`'s, or
    a ``policy.pt``'s ``network_options``)."""
    if kind not in NETWORKS:
        raise ValueError(f"network kind {kind!r} is unknown; use one of {', '.join(NETWORKS)}")
    return NETWORKS[kind](options)


def actor_critic_module(kind: str, options: dict):
    """The target baselines' TensorDict networks: 'siamese-ac' (pixels, target, scene_id ->
    logits, state_value) and 'uniform' (the random walk's logits)."""
    from tensordict.nn import TensorDictModule

    from losses.networks import SiameseTargetNet, UniformPolicyNet

    if kind == "uniform":
        return TensorDictModule(UniformPolicyNet(), in_keys=["pixels"], out_keys=["logits"])
    return TensorDictModule(SiameseTargetNet(**options, with_value=True, batch_norm=False),
                            in_keys=list(NETWORK_IN_KEYS["siamese"]),
                            out_keys=["logits", "state_value"])


#: What the imitation networks read, by kind: the NLL loss and the nodes' mixture feed these.
NETWORK_IN_KEYS = {"seed000": ("pixels",), "siamese": ("pixels", "target", "scene_id")}


def network_module(kind: str, network: nn.Module):
    """``network`` as the TensorDict module ``NETWORK_IN_KEYS[kind] -> "logits"`` that the NLL
    loss trains and the mixture policy acts with (and ``"compass"`` for a compass network)."""
    from tensordict.nn import TensorDictModule

    if kind == "seed000":  # its own wrapper knows which inputs the network was built with
        from losses.networks import make_seed000_policy

        return make_seed000_policy(network, in_key="pixels", out_key="logits")
    return TensorDictModule(network, in_keys=list(NETWORK_IN_KEYS[kind]), out_keys=["logits"])


def init_network(cfg, network: nn.Module) -> None:
    """A learner's start, before any checkpoint is restored: its world's hook (the buzz wire's
    ``wire-dqn-pixels`` takes its trunk from the run's FENet, frozen)."""
    hooks(cfg).init_network(cfg, network)
