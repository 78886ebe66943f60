"""The buzz-wire world's parts (seed 002), built from a config: its env factory, its options
and the transforms of the DQN's observation conditions. :func:`pipeline.build.parts.world_factory`
picks them for a buzz-wire run."""

from __future__ import annotations

import torch

import envs


class WireTransforms:
    """Picklable: the buzz-wire DQN's observation conditions (:class:`losses.WireObservation`),
    the FENet loaded from ``fenet`` (a ``fenet.pt``) in the process that builds the env."""

    def __init__(self, fenet: str = "", noise: bool = False, gaussian_blur: int = 0,
                 motion_blur: int = 0):
        self.fenet, self.noise = fenet, noise
        self.gaussian_blur, self.motion_blur = gaussian_blur, motion_blur

    def __call__(self):
        from losses import WireObservation
        from pipeline.worlds.buzzwire.fenet import load_fenet

        torch.set_num_threads(1)  # one env per process: FENet needs no thread pool
        fenet = load_fenet(self.fenet) if self.fenet else None
        return WireObservation(fenet, noise=self.noise, gaussian_blur=self.gaussian_blur,
                               motion_blur=self.motion_blur)


def wire_options(cfg, evaluation: bool) -> dict:
    """``envs.buzzwire.BuzzConfig`` options of a buzz-wire run's training or evaluation world."""
    w, n = cfg.buzzwire, cfg.noise
    sees_pixels = w.features != "truth" or n.gaussian_blur or n.motion_blur
    video = evaluation and cfg.eval.video  # the evaluation's MP4 shows the camera
    return {"world": "buzzwire", "image_size": tuple(cfg.world.image_size),
            "pixels": bool(sees_pixels or video), "noop": w.noop, "reward": w.reward,
            "max_steps": w.max_steps}


def wire_transforms(cfg) -> WireTransforms | None:
    w, n = cfg.buzzwire, cfg.noise
    if w.features != "estimated" and n.features == "off" and not (n.gaussian_blur or
                                                                   n.motion_blur):
        return None
    return WireTransforms(w.fenet if w.features == "estimated" else "",
                          n.features == "profile", n.gaussian_blur, n.motion_blur)


class WireFactory:
    """Picklable env factory of the buzz wire: ``envs.make_env(world="buzzwire", ...)``."""

    def __init__(self, suite: str, options: dict, transforms=None):
        self.suite, self.options, self.transforms = suite, dict(options), transforms

    def __call__(self, seed: int | None = None):
        env = envs.make_env(seed=seed, suite=self.suite, **self.options)
        return env if self.transforms is None else env.append_transform(self.transforms())
