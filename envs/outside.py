"""Our worlds for outside learners: the expert as a policy object (:class:`ExpertPolicy`), the
turn-reversal rule as a wrapper (:class:`NoReversal`) and one evaluation any policy can be
scored with (:func:`evaluate`, the protocol of :mod:`envs.evaluation`).

A policy :func:`evaluate` drives is any of: an object with ``act(obs, reward)`` and ``reset()``
(a run's agent, :func:`pipeline.eval.agent.load_agent`); an object with
``predict(obs, state, episode_start, deterministic)`` (a Stable-Baselines3 model or policy, an
``imitation`` policy, :class:`ExpertPolicy`); a callable ``policy(obs) -> action`` (an int) or
``-> scores`` (one float per action, the argmax is taken).
"""

from __future__ import annotations

import gymnasium
import numpy as np
import torch

from envs.actions import FORWARD, NUM_ACTIONS, REVERSAL
from envs.evaluation import Episode, episode_plan, episode_record, summarise


class ExpertPolicy:
    """The env's expert (the mazes' pi_t, the buzz wire's scripted expert) as a policy object:
    ``predict`` reads the label each env computed for the state it last returned
    (``expert_label()``, the ``info["expert_action"]`` of that reset or step), so it stays
    aligned through auto-resets. Usable as a Stable-Baselines3-style policy and as
    ``imitation``'s ``expert_policy`` (a callable ``(obs, state, episode_start) -> (actions,
    state)`` with ``observation_space`` and ``action_space``).

    Args:
        env: the env the observations come from: a Gymnasium env (wrapped or not), a Gymnasium
            vector env (sync or async: ``call``), or a Stable-Baselines3 ``VecEnv``
            (``env_method``, e.g. the venv given to ``imitation``'s DAgger).
    """

    def __init__(self, env):
        self.env = env
        if isinstance(env, gymnasium.vector.VectorEnv):
            self.num_envs, self._kind = env.num_envs, "gymnasium-vector"
            self.observation_space = env.single_observation_space
            self.action_space = env.single_action_space
        elif hasattr(env, "env_method") and hasattr(env, "num_envs"):
            self.num_envs, self._kind = env.num_envs, "sb3-vec"
            self.observation_space, self.action_space = env.observation_space, env.action_space
        elif isinstance(env, gymnasium.Env):
            self.num_envs, self._kind = None, "single"
            self.observation_space, self.action_space = env.observation_space, env.action_space
        else:
            raise TypeError(f"ExpertPolicy(env): got {type(env).__name__}; give a Gymnasium env, "
                            "a Gymnasium vector env or a Stable-Baselines3 VecEnv of a mindagger "
                            "world")

    def labels(self) -> np.ndarray:
        """The label of each env's current state: shape ``()`` for one env, ``(num_envs,)``."""
        if self._kind == "single":
            return np.asarray(self.env.get_wrapper_attr("expert_label")(), dtype=np.int64)
        if self._kind == "gymnasium-vector":
            labels = self.env.call("expert_label")
        else:
            labels = self.env.env_method("expert_label")
        return np.asarray(labels, dtype=np.int64).reshape(self.num_envs)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """``(actions, state)`` as Stable-Baselines3's ``predict``: the labels of the current
        states (the observation is checked for its batch size only)."""
        labels = self.labels()
        batch = _batch_size(observation)
        if self.num_envs is not None and batch not in (None, self.num_envs):
            raise ValueError(f"ExpertPolicy.predict got a batch of {batch} observations; its env "
                             f"has {self.num_envs}: give it the observations of the env it reads")
        return labels, state

    def __call__(self, observation, state=None, episode_start=None):
        return self.predict(observation, state, episode_start)

    def as_sb3_policy(self):
        """This expert as a Stable-Baselines3 ``BasePolicy`` (needs stable-baselines3): what
        ``imitation``'s ``SimpleDAggerTrainer(expert_policy=...).train()`` takes (it asks for
        deterministic rollouts, which imitation refuses for a plain callable)."""
        return _sb3_expert(self)


def _sb3_expert(expert: ExpertPolicy):
    """An SB3 ``BasePolicy`` whose ``predict`` is ``expert``'s (no parameters, nothing trained)."""
    from stable_baselines3.common.policies import BasePolicy

    class SB3ExpertPolicy(BasePolicy):
        def __init__(self):
            super().__init__(expert.observation_space, expert.action_space)

        def predict(self, observation, state=None, episode_start=None, deterministic=False):
            return expert.predict(observation, state, episode_start, deterministic)

        def _predict(self, observation, deterministic: bool = False):
            return torch.as_tensor(expert.labels()).reshape(-1)

    return SB3ExpertPolicy()


def _batch_size(observation) -> int | None:
    first = next(iter(observation.values())) if isinstance(observation, dict) else observation
    shape = np.shape(first)
    return shape[0] if len(shape) > 3 or (isinstance(observation, dict) and len(shape) > 1) \
        else None


class NoReversal(gymnasium.Wrapper):
    """The turn-reversal rule of our agents (``nodes.no_reversal``): the turn opposite to the
    action executed on the previous step is ruled out. ``action_masks()`` gives the allowed
    actions (the interface of sb3-contrib's ``MaskablePPO``); a ruled-out action passed to
    ``step`` is replaced by ``fallback`` (forward by default) and ``info["reversal_blocked"]``
    is True. A maze env only (its 4 actions)."""

    def __init__(self, env: gymnasium.Env, fallback: int = FORWARD):
        super().__init__(env)
        space = env.action_space
        if not isinstance(space, gymnasium.spaces.Discrete) or space.n != NUM_ACTIONS:
            raise TypeError(f"NoReversal needs a maze env's Discrete({NUM_ACTIONS}) actions, got "
                            f"{space}; the rule is defined for turn left/right only")
        if fallback in REVERSAL or not 0 <= int(fallback) < NUM_ACTIONS:
            raise ValueError(f"fallback={fallback}: give forward (0) or reverse (1), not a turn")
        self.fallback, self.last_action = int(fallback), -1

    def action_masks(self) -> np.ndarray:
        """Boolean ``(4,)``: True where the action is allowed after the last one executed."""
        mask = np.ones(NUM_ACTIONS, dtype=bool)
        if self.last_action in REVERSAL:
            mask[REVERSAL[self.last_action]] = False
        return mask

    def reset(self, **kwargs):
        self.last_action = -1
        return self.env.reset(**kwargs)

    def step(self, action):
        action = int(action)
        blocked = not self.action_masks()[action]
        if blocked:
            action = self.fallback
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.last_action = action
        return obs, reward, terminated, truncated, {**info, "reversal_blocked": blocked}


# -- evaluation --------------------------------------------------------------------------------
def make_world(world: str = "course", **options) -> gymnasium.Env:
    """The Gymnasium env of ``world`` ('course', 'labmaze', 'target' or 'buzzwire')."""
    if world == "buzzwire":
        from envs.buzzwire.interfaces import BuzzWireEnv
        return BuzzWireEnv(**options)
    from envs.gym_env import NavEnv
    return NavEnv(world=world, **options)


def evaluate(policy, env: gymnasium.Env | None = None, *, suite: str | None = None,
             layouts=None, episodes: int = 1, textures: str | None = None, seed: int = 0,
             no_reversal: bool = False, max_steps: int = 100_000, records: list | None = None,
             **env_options) -> dict:
    """Score ``policy`` (see the module's docstring) under our evaluation protocol: every
    layout of ``suite`` (or ``layouts``, indices), ``episodes`` each, episode ``k`` of layout
    ``i`` reset with seed ``seed + i + k * len(suite)`` (torch seeded alike, for sampled
    policies); returns :func:`envs.evaluation.summarise`'s metrics (success with its Wilson
    95 % interval, ``episodes``, SPL, ...), the figures ``pipeline eval`` reports for a run.

    ``env``: a Gymnasium env of ours to drive (wrappers allowed); or None, and ``suite``,
    ``textures`` and ``env_options`` (e.g. ``world``, ``image_size``, ``obs_keys``) make one.
    ``no_reversal``: apply our agents' turn-reversal rule to the policy (the argmax of its
    allowed scores where it gives scores, else :class:`NoReversal`'s fallback); our runs'
    agents apply it themselves (``nodes.no_reversal``). ``records`` receives one
    :func:`envs.evaluation.episode_record` per episode.
    """
    if env is None:
        given = {"suite": suite, "textures": textures}
        env = make_world(**{k: v for k, v in given.items() if v is not None}, **env_options)
    elif suite is not None or textures is not None or env_options:
        raise ValueError("evaluate(policy, env, ...): the env is given, so suite=, textures= and "
                         "env options would be ignored; make the env with them instead")
    if no_reversal:
        env = NoReversal(env)
    driver = _Driver(policy, env.action_space)
    base = env.unwrapped
    names = [getattr(layout, "name", "") for layout in base.task.layouts]
    done = []
    for index, k, episode_seed in episode_plan(len(names), layouts, episodes, seed):
        episode = _episode(driver, env, index, episode_seed, max_steps)
        done.append(episode)
        if records is not None:
            drawn = getattr(getattr(base.task, "maze", None), "texture_names", ("", ""))
            records.append(episode_record(episode, index, names[index], k, episode_seed, drawn))
    return summarise(done)


def _episode(driver: "_Driver", env, index: int, seed: int, max_steps: int) -> Episode:
    """One episode on layout ``index``, env and torch seeded with ``seed``."""
    with torch.random.fork_rng(devices=[]):  # the caller's RNG state is left as it was
        torch.manual_seed(seed)
        obs, info = env.reset(seed=seed, options={"layout": index})
        driver.reset()
        episode = Episode(start_distance=float(np.float32(info["geodesic_distance"][0])))
        position, reward, hit = np.asarray(info["position"], np.float64), 0.0, False
        mask = getattr(env, "action_masks", None)
        for _ in range(max_steps):
            action = driver.act(obs, reward, mask() if mask is not None else None)
            label = int(info["expert_action"])
            obs, reward, terminated, truncated, info = env.step(action)
            executed = env.get_wrapper_attr("fallback") if info.get("reversal_blocked") else action
            episode.steps += 1
            episode.agreements += int(executed == label)
            episode.reward_sum += float(np.float32(reward))
            after = np.asarray(info["position"], np.float64)
            episode.path_length += float(np.linalg.norm(after[:2] - position[:2]))
            position = after
            episode.collision |= bool(info.get("collision", False))
            hit |= bool(info.get("hit", False))
            if terminated or truncated:
                break
    episode.success = bool(info.get("success", False))
    episode.death = bool(info["death"]) if "death" in info else hit
    episode.final_distance = float(np.float32(info["geodesic_distance"][0]))
    return episode


class _Driver:
    """One interface over the kinds of policy :func:`evaluate` takes."""

    def __init__(self, policy, action_space):
        self.policy, self.n = policy, int(getattr(action_space, "n", 0))
        if hasattr(policy, "act") and hasattr(policy, "reset"):
            self.kind = "agent"
        elif hasattr(policy, "predict"):
            self.kind = "predict"
        elif callable(policy):
            self.kind = "callable"
        else:
            raise TypeError(f"evaluate(policy): {type(policy).__name__} is not a policy; give a "
                            "callable obs -> action, an object with predict() (a "
                            "Stable-Baselines3 model, an imitation policy) or a loaded run's agent")
        self.state, self.start = None, True

    def reset(self) -> None:
        self.state, self.start = None, True
        if self.kind == "agent":
            self.policy.reset()

    def act(self, obs, reward: float, mask) -> int:
        if self.kind == "agent":
            out = self.policy.act(obs, reward)
        elif self.kind == "predict":
            scores = _sb3_scores(self.policy, obs) if mask is not None else None
            if scores is not None:
                out = scores
            else:
                out, self.state = self.policy.predict(obs, state=self.state, deterministic=True,
                                                      episode_start=np.array([self.start]))
        else:
            out = self.policy(obs)
        self.start = False
        return self._action(out, mask)

    def _action(self, out, mask) -> int:
        out = np.asarray(out)
        if out.size > 1 and out.size == self.n:  # scores: the best allowed action
            scores = out.reshape(-1).astype(np.float64)
            if mask is not None:
                scores = np.where(mask, scores, -np.inf)
            return int(np.argmax(scores))
        if out.size != 1:
            raise ValueError(f"the policy returned {out.shape} values for one observation; "
                             f"return one action or {self.n} scores")
        return int(out.reshape(-1)[0])


def _sb3_scores(policy, obs):
    """A Stable-Baselines3 actor-critic's action probabilities for ``obs`` (None for a policy
    without ``get_distribution``, e.g. a DQN: its ``predict`` action is used)."""
    inner = getattr(policy, "policy", policy)
    if not hasattr(inner, "get_distribution") or not hasattr(inner, "obs_to_tensor"):
        return None
    with torch.no_grad():
        tensor, _ = inner.obs_to_tensor(obs)
        probs = inner.get_distribution(tensor).distribution.probs
    return probs.reshape(-1).cpu().numpy()
