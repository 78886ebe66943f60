"""The option groups of seed 002's buzz wire (``buzzwire.*``, ``noise.*``), part of the one option
tree of :mod:`pipeline.config.options` (which imports them into :data:`~pipeline.config.options.GROUPS`)."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.config.algorithms import WIRE
from pipeline.config.fields import _opt


@dataclass
class BuzzWire:
    """Seed 002's buzz wire (envs.buzzwire): what the DQN observes, rewards, image noise."""

    features: str = _opt("truth", "the 46 one-hot features the DQN sees: 'truth' (computed from "
                         "the simulation), 'estimated' (FENet's prediction from the loop camera) "
                         "or 'none' (pixels only: wire-dqn-pixels)",
                         choices=("truth", "estimated", "none"), algos=WIRE)
    fenet: str = _opt("", "a trained FENet (fenet.pt) for features=estimated (and the pixel "
                      "network's trunk); '' trains one at the start of the run into "
                      "<run>/fenet.pt", algos=WIRE)
    fenet_minutes: float = _opt(4.0, "minutes of FENet training when fenet='' (before the DQN's "
                                "budget starts)", algos=WIRE, lo=0, lo_open=True)
    fenet_images: int = _opt(20_000, "rendered training images of that FENet (ground-truth "
                             "labels, expert episodes with random actions on training "
                             "wires)", algos=WIRE, lo=64)
    fenet_trunk: bool = _opt(True, "start the pixel network's convolutions and shared layer "
                             "from a FENet (buzzwire.fenet, or one trained at the start) and keep "
                             "them frozen, as seed 002 did; false: train them from scratch",
                             algos=("wire-dqn-pixels",))
    reward: str = _opt("sparse", "'sparse' (seed 002: -100 per step from the first hit, +2000 "
                       "at the finish) or 'end_to_end' (-10000 ends at a hit, +10000 at the "
                       "finish, +1000 per metre of arc-length progress) or 'shaped' (ours: as "
                       "end_to_end with -100 at a hit and +1000 at the finish)",
                       choices=("sparse", "end_to_end", "shaped"), algos=WIRE)
    noop: bool = _opt(True, "keep the no-op among the actions (27); false: 26 (seed 002 4.4)",
                      algos=WIRE)
    max_steps: int = _opt(400, "step limit of an episode", algos=WIRE, lo=1)


@dataclass
class Noise:
    """Seed 002's robustness conditions on the buzz wire (training or ``pipeline eval``)."""

    features: str = _opt("off", "'profile': move each observed feature to a neighbouring "
                         "section or a random one (envs.buzzwire.noise.PROFILE, seed 002's "
                         "Figure 4.5 as we read it)", choices=("off", "profile"), algos=WIRE)
    gaussian_blur: int = _opt(0, "Gaussian blur kernel (pixels, odd; seed 002: 21, 31, 41) on "
                              "the camera image (sizes of a 256-pixel view, scaled to ours) before FENet; 0 = off",
                              algos=WIRE, lo=0)
    motion_blur: int = _opt(0, "motion blur kernel length (pixels; seed 002: 5, 10, 20) along "
                            "the loop's heading; 0 = off", algos=WIRE, lo=0)


def __getattr__(name):
    """``Wire`` (the ``wire.*`` group) is :class:`BuzzWire` (``buzzwire.*``) now; the old name
    still resolves, with a DeprecationWarning, until 0.3.0."""
    if name != "Wire":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import warnings

    warnings.warn("pipeline.config.options_wire.Wire is now BuzzWire; the old name goes in "
                  "0.3.0", DeprecationWarning, stacklevel=2)
    return BuzzWire
