"""imitation's DAgger (``SimpleDAggerTrainer`` with ``bc.BC`` and an SB3 ``ActorCriticCnnPolicy``)
on the training world of ``make train ALGO=dagger``, our expert labelling, for the same
wall-clock minutes, scored as ``pipeline eval`` scores our runs.

The world: ``gymnasium.make("mindagger/Course-v0", algo="dagger", image_size=(96, 64),
obs_keys=("pixels",))``, pixels only (48x64, a view NatureCNN takes), each env wrapped in
imitation's ``RolloutInfoWrapper``, an SB3 VecEnv of ``--n-envs`` envs with ``VecTransposeImage``
(the CNN reads channels first). The expert is ``envs.outside.ExpertPolicy(venv)``: pi_t's label
of each env's current state (``env_method("expert_label")``).

Rounds of DAgger until the deadline (``--minutes``, default 17) or ``--rounds``: each round
rolls out ``--round-steps`` steps or more (whole episodes) mixing the expert and the BC policy
by imitation's beta schedule (the expert's action with probability beta, 1 at round 0 down to
0 at round 15), every visited state labelled by the expert, then trains BC ``--bc-epochs``
epochs on every state labelled so far (imitation's ``extend_and_update``). The states reported
are the expert-labelled transitions BC trained on. At the deadline or after Ctrl-C/SIGTERM the
round in progress stops at the next env step or BC batch: a cut rollout is not trained on, a
cut BC pass keeps the batches it did (its states count); the policy is saved as ``policy.zip``
(``ActorCriticCnnPolicy.load``). imitation writes each episode as a ``datasets`` folder under
``--out``/dagger (about 9 KB a state).

imitation 1.0.1 with gymnasium 1.4 and Stable-Baselines3 2.9.2 (installed ``--no-deps``, its
pins ask for gymnasium 0.29 and SB3 2.2): the trainer, BC, the wrapper and the collector run as
they are. The expert goes in as ``ExpertPolicy(venv).as_sb3_policy()``: ``train`` asks for
deterministic rollouts, which imitation refuses for a plain callable. Each round is one call of
``SimpleDAggerTrainer.train``; the deadline is checked at every step of the VecEnv
(:class:`Deadline`, an SB3 ``VecEnvWrapper``) and between BC batches. imitation reads its saved
demos back with int64 pixels (8x the memory: the first full run was killed at 24 GB), so the
trainer here casts them back to uint8 (:func:`compact`).

Full run (17 minutes, then about 2x100 scored episodes):
    python examples/imitation_dagger.py --results docs/results/outside
Tiny run (seconds):
    python examples/imitation_dagger.py --rounds 1 --round-steps 64 --n-envs 2 \\
        --image-size 72 64 --time-limit 3 --eval-suite course-test --eval-layouts 2 \\
        --out /tmp/dagger --results /tmp/outside
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import _common as common

NAME = "imitation-dagger"
ABOUT = ("imitation 1.0.1 SimpleDAggerTrainer + bc.BC, ActorCriticCnnPolicy, pixels, "
         "our expert's labels")


def parse(argv=None):
    p = common.parser(__doc__.split("\n\n")[0], out="runs/outside/imitation-dagger")
    p.add_argument("--rounds", type=int, default=None,
                   help="stop after this many rounds (default: the deadline only)")
    p.add_argument("--round-steps", type=int, default=5000,
                   help="env steps (at least) rolled out per round; imitation's default, 500, "
                        "suits small envs: BC's epochs over all states cost more every round, "
                        "so fewer, larger rounds label more states in the minutes")
    p.add_argument("--bc-epochs", type=int, default=4,
                   help="BC epochs per round over all labelled states (imitation's default)")
    p.add_argument("--batch-size", type=int, default=32, help="BC batch (imitation's default)")
    p.add_argument("--lr", type=float, default=1e-3, help="BC's Adam learning rate")
    return p.parse_args(argv)


def build(args, venv, out: Path):
    """The BC learner and the DAgger trainer (logs as CSV under ``out/logs``)."""
    import numpy as np
    from imitation.algorithms import bc
    from imitation.algorithms.dagger import SimpleDAggerTrainer
    from imitation.util import logger as imitation_logger
    from stable_baselines3.common.policies import ActorCriticCnnPolicy

    from envs.outside import ExpertPolicy

    rng = np.random.default_rng(args.seed)
    log = imitation_logger.configure(out / "logs", ["csv"])
    policy = ActorCriticCnnPolicy(venv.observation_space, venv.action_space,
                                  lr_schedule=lambda _: args.lr)
    learner = bc.BC(observation_space=venv.observation_space, action_space=venv.action_space,
                    rng=rng, policy=policy, batch_size=args.batch_size,
                    optimizer_kwargs={"lr": args.lr}, custom_logger=log)
    shutil.rmtree(out / "dagger", ignore_errors=True)  # a fresh run: no old round's demos
    return compact(SimpleDAggerTrainer)(venv=venv, scratch_dir=out / "dagger",
                               expert_policy=ExpertPolicy(venv).as_sb3_policy(),
                               bc_trainer=learner, rng=rng,
                               custom_logger=log)


def compact(trainer_class):
    """``trainer_class`` keeping the demos it reads back with the observation space's dtype.

    imitation 1.0.1 saves each episode as a ``datasets`` folder and reads it back with int64
    pixels, 8x the uint8 the env gives: at 61,581 states of 48x64 the full run's process held
    24 GB and was killed by the kernel (2026-12-23). This is ``DAggerTrainer._load_all_demos``
    with a cast per loaded episode (its one change)."""
    import dataclasses

    import numpy as np
    from imitation.data import rollout, serialize

    class CompactDAggerTrainer(trainer_class):
        def _load_all_demos(self):
            dtype, counts = self.venv.observation_space.dtype, []
            for round_num in range(self._last_loaded_round + 1, self.round_num + 1):
                paths = self._get_demo_paths(self._demo_dir_path_for_round(round_num))
                for path in paths:
                    demo = serialize.load(path)[0]
                    self._all_demos.append(dataclasses.replace(demo, obs=np.asarray(
                        demo.obs, dtype=dtype)))
                counts.append(len(paths))
            return rollout.flatten_trajectories(self._all_demos), counts

    return CompactDAggerTrainer


def deadline_venv(venv, deadline):
    """``venv`` raising :class:`_common.Stop` at the first step past the deadline or a signal."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class Deadline(VecEnvWrapper):
        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            deadline.check()
            return self.venv.step_wait()

    return Deadline(venv)


def one_round(trainer, args, deadline) -> None:
    """One round of ``SimpleDAggerTrainer.train``: roll out at least ``--round-steps`` steps,
    then BC on every labelled state (:class:`_common.Stop` at the deadline, between BC
    batches; at every env step by :func:`deadline_venv`)."""
    steps = max(args.round_steps, trainer.batch_size)
    trainer.train(steps, rollout_round_min_episodes=3, rollout_round_min_timesteps=steps,
                  bc_train_kwargs={"n_epochs": args.bc_epochs, "log_rollouts_venv": None,
                                   "progress_bar": False, "on_batch_end": deadline.check})


def labelled_states(trainer) -> int:
    """Expert-labelled transitions in BC's dataset: imitation keeps the aggregated demos in
    ``DAggerTrainer._all_demos`` (1.0.1 has no public accessor)."""
    return sum(len(t) for t in trainer._all_demos)


def train(args, deadline) -> dict:
    """Rounds until the deadline or ``--rounds``; the policy is saved as ``out/policy.zip``."""
    import datasets
    from imitation.data.wrappers import RolloutInfoWrapper
    from stable_baselines3.common.vec_env import VecTransposeImage

    datasets.disable_progress_bars()  # imitation saves each episode as a datasets folder
    # imitation 1.0.1 logs BC's loss tensors with float(); newer torch warns, harmlessly
    warnings.filterwarnings("ignore", "Converting a tensor with requires_grad", UserWarning)
    out = Path(args.out)
    venv = deadline_venv(VecTransposeImage(common.make_venv(args, common.world_options(args),
                                                            RolloutInfoWrapper)), deadline)
    rounds, stopped = 0, "rounds"
    try:
        trainer = build(args, venv, out)
        print(f"training: DAgger on {venv.num_envs} envs", flush=True)
        while args.rounds is None or rounds < args.rounds:
            deadline.check()
            one_round(trainer, args, deadline)
            rounds += 1
            print(f"round {rounds}: {labelled_states(trainer):,} labelled states, "
                  f"{deadline.elapsed_minutes():.1f} min", flush=True)
    except common.Stop as stop:
        stopped = stop.reason
    finally:
        venv.close()
    trainer.policy.save(str(out / "policy.zip"))
    return {"states": labelled_states(trainer), "rounds": rounds, "stopped": stopped,
            "view": common.view_text(venv.observation_space),
            "train_options": common.world_options(args), "n_envs": args.n_envs,
            "vec": args.vec}


def load(out: Path):
    from stable_baselines3.common.policies import ActorCriticCnnPolicy

    return ActorCriticCnnPolicy.load(str(out / "policy.zip"), device="cpu")


def main(argv=None) -> int:
    args = parse(argv)
    return common.run(args, argv, NAME, train, load, ABOUT)


if __name__ == "__main__":
    from pipeline.runs import stop

    stop.exit_with(main())
