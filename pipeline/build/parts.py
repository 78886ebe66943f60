"""The parts an algorithm row names, built from a config: worlds, networks, acting policies.

One place builds each part, so the agent nodes, the evaluation process and
:func:`pipeline.eval.agent.load_agent` all drive the same env (with the same transforms) and the
same TensorDict policy module:

* :class:`WorldFactory` — picklable ``envs.make_env`` factory (+ the family's transforms);
* :func:`build_network` / :func:`network_spec` — the network from what ``policy.pt`` stores;
* :class:`PolicyFactory` — the acting policy of the nodes (``role="nodes"``) or of the
  evaluation (``role="eval"``: the learner alone drives, greedily where the family is).
"""

from __future__ import annotations

import torch
from torch import nn
from torchrl.envs import Compose

import envs
from envs.actions import NUM_ACTIONS
from envs.core import TIME_LIMITS
from pipeline.config.algorithms import algorithm
from pipeline.build.networks import (NETWORK_IN_KEYS, Q_NETWORKS, build_network, network_module,
                                     network_spec, reads_compass)
from pipeline.worlds import hooks

#: Network kinds acting through an epsilon-greedy Q policy (the DQN family).


def env_options(cfg, evaluation: bool = False) -> dict:
    """``envs.NavConfig`` options of the training (or the ``evaluation``) world, suite apart.

    The target scenes (seed 001) train with ``world.collisions`` and ``world.time_limit``; their
    evaluation always ends an episode at a wall contact (a failure) and after 500 steps (the
    world's 50 s; ``world.time_limit`` where it is shorter), seed 001's test protocol.
    """
    w = cfg.world
    options = {"image_size": tuple(w.image_size), "crop_bottom": w.crop_bottom,
               "time_limit": w.time_limit, "depth": uses_depth(cfg)}
    if stores_target(cfg):  # the shortest-path expert labels (and scores the RL baselines)
        options.update(world="target", collision_ends_episode=evaluation or w.collisions == "end",
                       expert="geodesic")
        if evaluation:
            options["time_limit"] = min(w.time_limit, TIME_LIMITS["target"])
    if cfg.family == "imitation":
        if not evaluation and not stores_target(cfg):
            options["spawn_anywhere"] = w.spawn_anywhere
        return {**options, "speed_action": w.speed_action, "expert": w.expert}
    return {**options, "random_spawn": w.random_spawn, "goal_reward": w.goal_reward,
            "death_reward": w.death_reward, "apple_reward": w.apple_reward,
            "progress_reward": w.progress_scale if w.reward == "progress" else 0.0}


def stores_target(cfg) -> bool:
    """Whether the run drives seed 001's target scenes (observations ``target``, ``scene_id``)."""
    return algorithm(cfg.algo).world == "target"


def dataset_columns(cfg) -> dict[str, bool]:
    """The optional columns of the run's imitation dataset, as the flags of
    :func:`collectors.make_dataset` and :func:`collectors.dataset.example_record`."""
    return {"target": stores_target(cfg), "compass": reads_compass(cfg)}


def uses_depth(cfg) -> bool:
    """Only the depth auxiliaries of PPO / A3C need rendered depth."""
    return algorithm(cfg.algo).network == "nav-a3c-d1d2" and cfg.loss.depth_coef > 0


class NavTransforms:
    """Picklable: the env transforms NavA3C+D1D2 needs (previous action/reward, LSTM primers)."""

    def __init__(self, net_options: dict):
        self.net_options = dict(net_options)

    def __call__(self) -> Compose:
        from losses import PrevActionReward, make_nav_a3c_d1d2

        nav = make_nav_a3c_d1d2(**self.net_options)
        return Compose(PrevActionReward(nav.config.num_actions), nav.make_primers())


class WorldFactory:
    """Picklable env factory: ``envs.make_env(suite, textures, **options)`` + transforms.

    Called as ``factory(seed=...)`` in each node and in the evaluation process.
    """

    def __init__(self, suite: str, textures: str, options: dict, transforms=None):
        self.suite, self.textures = suite, textures
        self.options, self.transforms = dict(options), transforms

    def __call__(self, seed: int | None = None):
        env = envs.make_env(seed=seed, suite=self.suite, textures=self.textures, **self.options)
        return env if self.transforms is None else env.append_transform(self.transforms())


def world_factory(cfg, suite: str | None = None, textures: str | None = None):
    """The training world (default) or the world of ``suite`` with ``textures``, with the
    network's transforms (the buzz wire's: with ``suite`` the evaluation's world)."""
    world = hooks(cfg)
    if world.env_factory is not None:  # a world with a factory of its own (the buzz wire)
        return world.env_factory(cfg, suite, suite is not None)
    kind, options = network_spec(cfg)
    transforms = NavTransforms(options) if kind == "nav-a3c-d1d2" else None
    if options.get("compass"):
        from losses import Compass

        transforms = Compass
    return WorldFactory(suite or cfg.world.train_suite, textures or cfg.world.textures,
                        env_options(cfg, evaluation=suite is not None), transforms)


def test_textures(cfg) -> str:
    """The textures the held-out evaluation drives: ``world.test_textures``, where 'auto' is
    'heldout' for a run trained on random textures (textures its nodes never drew), else the
    training textures."""
    chosen = cfg.world.test_textures
    if chosen != "auto":
        return chosen
    return "heldout" if cfg.world.textures == "random" else cfg.world.textures


# -- agent nodes ------------------------------------------------------------------------------
def agent_nodes(cfg, policy, dataset, seed: int):
    """The imitation nodes writing into ``dataset``: worker processes, Ray actors
    (``nodes.backend=ray``), or taking turns in this process (``deterministic=true``)."""
    from collectors import AgentNodes
    from collectors.sync_nodes import SyncAgentNodes

    common = (world_factory(cfg), policy, dataset)
    if cfg.nodes.backend == "ray":
        from collectors.ray_nodes import RayAgentNodes

        return RayAgentNodes(*common, seed=seed, **ray_options(cfg))
    if cfg.deterministic:
        return SyncAgentNodes(*common, num_nodes=cfg.nodes.count, seed=seed,
                              updates_per_turn=cfg.nodes.updates_per_turn)
    return AgentNodes(*common, num_nodes=cfg.nodes.count, seed=seed, worker_nice=cfg.nodes.nice,
                      stall_seconds=cfg.nodes.stall_seconds)


def ray_options(cfg) -> dict:
    """The Ray nodes' keyword arguments that ``ray.*`` and ``nodes.*`` set."""
    return {"address": cfg.ray.address, "num_cpus_per_node": cfg.ray.num_cpus_per_node,
            "restart": cfg.nodes.restart, "stall_seconds": cfg.nodes.stall_seconds,
            "num_nodes": cfg.nodes.count, "worker_nice": cfg.nodes.nice}


def rl_nodes(cfg, policy, seed: int, run_dir):
    """The RL nodes (batches back to the learner), of the same three kinds as agent_nodes."""
    from collectors.rl_nodes import RLNodes
    from collectors.sync_nodes import SyncRLNodes

    batch = {"seed": seed, "frames_per_batch": cfg.nodes.frames_per_batch}
    if cfg.nodes.backend == "ray":
        from collectors.ray_rl_nodes import RayRLNodes

        return RayRLNodes(world_factory(cfg), policy, **batch, **ray_options(cfg))
    options = {"num_nodes": cfg.nodes.count, "run_dir": run_dir, **batch}
    if cfg.deterministic:
        return SyncRLNodes(world_factory(cfg), policy, **options)
    return RLNodes(world_factory(cfg), policy, worker_nice=cfg.nodes.nice,
                   stall_seconds=cfg.nodes.stall_seconds, **options)


# -- acting policies ----------------------------------------------------------------------------
def schedule_and_filter(cfg):
    """The imitation row's node schedule and dataset write filter, with the run's options."""
    from collectors import make_parts

    row, s = algorithm(cfg.algo), cfg.schedule
    kwargs = {"alpha-decay": {"decay": s.alpha_decay, "pass_runs": s.alpha_pass_runs or None},
              "beta-decay": {"beta0": s.beta0, "gamma": s.beta_decay,
                             "pass_runs": s.beta_pass_runs},
              "entropy-gate": {"threshold": s.entropy_threshold}}.get(row.schedule, {})
    if row.write_filter == "disagreement":
        kwargs.update(margin=cfg.replay.keep_margin, agreeing=cfg.replay.keep_agreeing,
                      seed=cfg.seed)
    return make_parts(row.schedule, row.write_filter, **kwargs)


class PolicyFactory:
    """Picklable: builds the acting TensorDict policy of a run around a network.

    ``PolicyFactory(cfg_dict, role)()`` builds a fresh network and its policy (what the
    evaluation process loads weights into); :meth:`wrap` puts a given network in the policy.
    Roles: ``"nodes"`` (the agent nodes' policy: the schedule's mixture, epsilon-greedy, or the
    sampled recurrent actor) and ``"eval"`` (the learner alone: alpha = 0, epsilon = 0).
    """

    def __init__(self, cfg, role: str = "eval", schedule=None):
        if role not in ("nodes", "eval"):
            raise ValueError(f"role={role!r}: use 'nodes' or 'eval'")
        self.cfg, self.role, self.schedule = cfg, role, schedule

    def __call__(self):
        return self.wrap(build_network(*network_spec(self.cfg)))

    def wrap(self, network: nn.Module):
        cfg, kind = self.cfg, algorithm(self.cfg.algo).network
        if kind in NETWORK_IN_KEYS:
            from collectors import LearnerSchedule, MixturePolicy

            schedule = self.schedule if self.role == "nodes" else LearnerSchedule()
            plain = kind == "seed000" and not getattr(network, "compass", False)
            learner = network if plain else network_module(kind, network)
            return MixturePolicy(learner, schedule, seed=cfg.seed,
                                 speed=cfg.world.speed_action, no_reversal=cfg.nodes.no_reversal,
                                 epsilon=cfg.eval.epsilon if self.role == "eval" else 0.0)
        if kind in Q_NETWORKS:
            from collectors.rl_nodes import EvalModePolicy
            from losses import make_egreedy_policy

            e = cfg.explore
            policy = make_egreedy_policy(network, eps_init=e.eps_init, eps_end=e.eps_end,
                                         annealing_num_steps=e.eps_frames)
            return EvalModePolicy(policy, epsilon=cfg.eval.epsilon if self.role == "eval"
                                  else None)
        return nav_policy(network)

    def exploration(self) -> str:
        """How the evaluation samples: 'deterministic' (argmax) or 'random' (seeded draws)."""
        kind = algorithm(self.cfg.algo).network
        if kind == "uniform" or (kind in ("nav-a3c-d1d2", "siamese-ac")
                                 and not self.cfg.eval.greedy):
            return "random"
        if kind in Q_NETWORKS and self.role == "eval" and self.cfg.eval.epsilon > 0:
            return "random"  # epsilon-greedy: TorchRL's EGreedyModule acts only when random
        # (the imitation policy draws its epsilon steps whatever the exploration type)
        return "deterministic"


def nav_policy(network):
    """The sampled actor sharing ``network``'s modules: NavA3C+D1D2's without the depth heads,
    or a target baseline's TensorDict network (:func:`actor_critic_module`) as it is."""
    from tensordict.nn import TensorDictSequential
    from torchrl.data import Categorical
    from torchrl.modules import ProbabilisticActor

    core = TensorDictSequential(*[m for m in network.module if not _is_depth_head(m)]) \
        if isinstance(network, TensorDictSequential) else network
    return ProbabilisticActor(core, in_keys=["logits"], out_keys=["action"],
                              distribution_class=torch.distributions.Categorical,
                              spec=Categorical(NUM_ACTIONS), return_log_prob=True)


def _is_depth_head(module) -> bool:
    return any(str(k).startswith("depth") for k in getattr(module, "out_keys", []))


def make_optimiser(cfg, parameters) -> torch.optim.Optimizer:
    """``optim.optimiser`` at ``optim.lr`` with ``optim.weight_decay`` (every family). Adam and
    SGD use PyTorch's fused kernels (one pass over all the parameters: Adam's step on the
    seed-000 network takes a fifth of the per-parameter loop's time on one CPU thread), RMSprop
    the multi-tensor one; the update rule is the same."""
    o = cfg.optim
    kind = {"adam": torch.optim.Adam, "sgd": torch.optim.SGD,
            "rmsprop": torch.optim.RMSprop}[o.optimiser]
    fast = {"foreach": True} if kind is torch.optim.RMSprop else {"fused": True}
    return kind(parameters, lr=o.lr, weight_decay=o.weight_decay, **fast)
