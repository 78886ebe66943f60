"""Stable-Baselines3 PPO with its ``CnnPolicy`` on the training world of ``make train
ALGO=dagger``, for the same wall-clock minutes, scored as ``pipeline eval`` scores our runs.

The world: ``gymnasium.make("mindagger/Course-v0", algo="dagger", image_size=(96, 64),
obs_keys=("pixels",), progress_reward=1.0)``: the preset's 200 training courses, textures,
spawn rule and 30 s episodes, observed as pixels only (no compass, no privileged field), with
a view rendered at 96x64 so its bottom half (48x64) fits NatureCNN (the preset's 24x64 does
not). ``progress_reward=1.0`` adds one reward point per metre the geodesic distance to the goal
shrinks (and takes one per metre it grows): the goal's +10 alone is too sparse for PPO, which
starts from a random policy that seldom reaches a goal in 30 s. The shaping is a difference of
potentials (the negative distance; Ng et al. 1999, up to the discount), so it leaves the best
policy of the goal reward nearly unchanged. The scoring does not use the reward.

An SB3 VecEnv of ``--n-envs`` envs (8; a DummyVecEnv on 2 cores, ``--vec subproc`` for a
SubprocVecEnv: see ``_common.make_venv``), PPO with the Atari hyper-parameters of
rl-baselines3-zoo (clip 0.1, entropy 0.01, 4 epochs, lr 2.5e-4), stopped by a callback at the
deadline (``--minutes``, default 17, ``make train``'s budget) or at
``--timesteps``. Ctrl-C or SIGTERM stops the training at the next step: the model is saved and
the command that scores it (``--score-only``) is printed; the exit status is 130/143.

Full run (17 minutes, then about 2x100 scored episodes):
    python examples/sb3_ppo.py --results docs/results/outside
Tiny run (seconds):
    python examples/sb3_ppo.py --timesteps 64 --n-envs 2 --n-steps 32 \\
        --image-size 72 64 --time-limit 3 --eval-suite course-test --eval-layouts 2 \\
        --out /tmp/ppo --results /tmp/outside
"""

from __future__ import annotations

from pathlib import Path

import _common as common

NAME = "sb3-ppo"
ABOUT = "Stable-Baselines3 PPO, CnnPolicy, pixels only, progress_reward=1.0"


def parse(argv=None):
    p = common.parser(__doc__.split("\n\n")[0], out="runs/outside/sb3-ppo")
    p.add_argument("--timesteps", type=int, default=None,
                   help="stop after this many env steps (default: the deadline only)")
    p.add_argument("--progress-reward", type=float, default=1.0,
                   help="reward per metre of progress along the shortest path")
    p.add_argument("--n-steps", type=int, default=128, help="PPO rollout length per env")
    p.add_argument("--lr", type=float, default=2.5e-4)
    return p.parse_args(argv)


def make_callback(deadline):
    """An SB3 callback that ends ``learn`` at the deadline or after a stop signal."""
    from stable_baselines3.common.callbacks import BaseCallback

    class StopAtDeadline(BaseCallback):
        reason = None

        def _on_training_start(self) -> None:
            print(f"training: PPO on {self.training_env.num_envs} envs", flush=True)

        def _on_step(self) -> bool:
            self.reason = deadline.reason()
            return self.reason is None

    return StopAtDeadline()


def train(args, deadline) -> dict:
    """PPO until the deadline or ``--timesteps``; the model is saved as ``out/model.zip``."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.monitor import Monitor

    options = common.world_options(args, progress_reward=args.progress_reward)
    venv = common.make_venv(args, options, Monitor)
    try:
        batch = min(256, args.n_steps * args.n_envs)
        model = PPO("CnnPolicy", venv, n_steps=args.n_steps, batch_size=batch, n_epochs=4,
                    learning_rate=args.lr, clip_range=0.1, ent_coef=0.01, vf_coef=0.5,
                    seed=args.seed, device="cpu", verbose=0)
        model.set_logger(configure(str(Path(args.out) / "logs"), ["csv"]))
        callback = make_callback(deadline)
        model.learn(total_timesteps=args.timesteps or 10**12, callback=callback)
    finally:
        venv.close()
    model.save(Path(args.out) / "model.zip")
    return {"frames": int(model.num_timesteps), "stopped": callback.reason or "timesteps",
            "view": common.view_text(model.observation_space), "train_options": options,
            "n_envs": args.n_envs, "vec": args.vec}


def load(out: Path):
    from stable_baselines3 import PPO

    return PPO.load(out / "model.zip", device="cpu")


def main(argv=None) -> int:
    args = parse(argv)
    return common.run(args, argv, NAME, train, load, ABOUT)


if __name__ == "__main__":
    from pipeline.runs import stop

    stop.exit_with(main())
