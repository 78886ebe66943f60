"""FENet (seed 002 section 3.2.1): render labelled loop-camera images, train, measure, save.

:func:`render_examples` drives the buzz-wire task (:class:`envs.buzzwire.task.BuzzTask`) with
the scripted expert, a random action with probability ``explore`` (so hits, slides and
turned-away poses are in the data, as in a learning agent's episodes), and keeps every view
with the ground-truth features the simulation computes for it. :func:`train_fenet` fits a
:class:`losses.networks.FENet` on training wires (``wire-train``'s distribution) for a number
of minutes and measures per-feature accuracy on views of the evaluation suites (seed 002's
Table 3.2). :func:`save_fenet` / :func:`load_fenet` keep it as plain tensors (``fenet.pt``,
loaded with ``weights_only=True``) plus ``fenet.json`` (the accuracy table).

Command line (the table for a fresh FENet)::

    python -m pipeline.worlds.buzzwire.fenet RUN=runs/fenet [minutes=4 images=20000 size=64]
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from envs.buzzwire.features import FEATURE_SIZES
from pipeline.config.resolve import note_renamed
from pipeline.runs import stop

FORMAT = "mindagger-fenet/1"
#: Seed 002's Table 3.2: per-feature accuracy of its FENet, percent.
SEED_ACCURACY = {"front": 80, "back": 80, "orientation": 98, "future": 70}


def render_examples(suite: str, count: int, image_size=(64, 64), *, seed: int = 0,
                    explore: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """``count`` views (uint8 ``(count, H, W, 3)``) and their features (float32 ``(count, 46)``)
    from episodes on ``suite``'s wires, driven by the expert with random actions (rate drawn
    per episode from ``[0, explore]``)."""
    from envs.buzzwire.task import BuzzConfig, BuzzTask

    task = BuzzTask(BuzzConfig(suite=suite, image_size=tuple(image_size)), seed=seed)
    rng = np.random.default_rng(seed)
    pixels = np.empty((count, *task.config.image_size, 3), np.uint8)
    features = np.empty((count, sum(FEATURE_SIZES.values())), np.float32)
    obs, n, rate = task.reset(), 0, rng.uniform(0, explore)
    while n < count:
        pixels[n], features[n] = obs["pixels"], obs["features"]
        n += 1
        random = rng.random() < rate
        action = int(rng.integers(task.num_actions)) if random else int(obs["expert_action"])
        obs, _, terminated, truncated, _ = task.step(action)
        if terminated or truncated:
            obs, rate = task.reset(), rng.uniform(0, explore)
    return torch.from_numpy(pixels), torch.from_numpy(features)


def accuracy(net, pixels: torch.Tensor, features: torch.Tensor, batch: int = 512) -> dict:
    """Per-feature accuracy (fraction) of ``net`` on labelled views."""
    net.eval()
    hits = {name: 0 for name in FEATURE_SIZES}
    with torch.no_grad():
        for i in range(0, len(pixels), batch):
            predicted = net.split(net(pixels[i:i + batch]))
            for name, p, t in zip(FEATURE_SIZES, predicted, net.split(features[i:i + batch])):
                hits[name] += int((p.argmax(-1) == t.argmax(-1)).sum())
    return {name: hits[name] / len(pixels) for name in FEATURE_SIZES}


def train_fenet(image_size=(64, 64), *, minutes: float = 4.0, images: int = 20_000,
                test_images: int | None = None, seed: int = 0, batch_size: int = 128,
                lr: float = 1e-3, log=print):
    """A FENet trained for ``minutes`` on ``images`` views of training wires; returns
    ``(net, report)`` with the per-feature accuracy on held-out views (other episodes) of
    training wires and of both evaluation suites (``report["accuracy"][suite][feature]``,
    fractions). ``test_images`` views per suite (default: a quarter of ``images``, at most
    2,000)."""
    from losses.networks import FENet

    torch.manual_seed(seed)
    test_images = min(2_000, max(64, images // 4)) if test_images is None else test_images
    started = time.monotonic()
    pixels, features = render_examples("wire-train", images, image_size, seed=seed)
    render_seconds = time.monotonic() - started
    log(f"FENet: rendered {images} training views in {render_seconds:.0f} s")
    net = FENet(image_size)
    optimiser = torch.optim.Adam(net.parameters(), lr=lr)
    generator = torch.Generator().manual_seed(seed)
    deadline, steps = time.monotonic() + 60.0 * minutes, 0
    while time.monotonic() < deadline:
        net.train()
        index = torch.randint(len(pixels), (batch_size,), generator=generator)
        loss, _ = net.loss(pixels[index], features[index])
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        steps += 1
        if steps % 500 == 0:
            log(f"FENet: step {steps}, loss {float(loss.detach()):.3f}")
    report = {"format": FORMAT, "image_size": list(image_size), "images": images,
              "steps": steps, "batch_size": batch_size, "minutes": minutes,
              "render_seconds": round(render_seconds, 1),
              "accuracy": {}}
    for suite in ("wire-train", "wire-sine-50", "wire-multisine-50"):  # views never trained on
        test = render_examples(suite, test_images, image_size, seed=seed + 1)
        report["accuracy"][suite] = accuracy(net, *test)
    return net.eval(), report


def save_fenet(net, report: dict, path) -> None:
    """``path`` (``fenet.pt``: plain tensors and numbers) and ``fenet.json`` beside it."""
    from pipeline.runs.files import write_atomic

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {"format": FORMAT, "in_hw": list(net.in_hw), "state_dict": net.state_dict()}
    import io

    buffer = io.BytesIO()
    torch.save(blob, buffer)
    write_atomic(path, buffer.getvalue())
    write_atomic(path.with_suffix(".json"), json.dumps(report, indent=2).encode())


def load_fenet(path):
    """The FENet saved at ``path``; a ValueError naming the file if it is not one."""
    from losses.networks import FENet

    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        assert isinstance(blob, dict) and blob.get("format") == FORMAT
        net = FENet(tuple(blob["in_hw"]))
        net.load_state_dict(blob["state_dict"])
    except Exception as err:  # noqa: BLE001 - any failure means: not a FENet file
        raise ValueError(f"{path} is not a FENet file ({type(err).__name__}: {err}); give the "
                         "fenet.pt of a wire-dqn-ef run or train one with python -m "
                         "pipeline.worlds.buzzwire.fenet RUN=<folder>") from None
    return net.eval()


def table(report: dict) -> str:
    """Markdown: per-feature accuracy per suite beside seed 002's Table 3.2."""
    suites = list(report["accuracy"])
    rows = ["| feature | classes | " + " | ".join(f"`{s}`" for s in suites) + " | seed 002 |",
            "|---|---|" + "---|" * (len(suites) + 1)]
    for name, size in FEATURE_SIZES.items():
        cells = " | ".join(f"{100 * report['accuracy'][s][name]:.1f} %" for s in suites)
        rows.append(f"| {name} | {size} | {cells} | {SEED_ACCURACY[name]} % |")
    return "\n".join(rows)


def main(argv=None) -> int:
    args = dict(a.split("=", 1) for a in (sys.argv[1:] if argv is None else argv))
    if "OUT" in args:  # 0.1.0's spelling, until 0.3.0
        note_renamed("OUT=<folder>", "RUN=<folder>", kind="argument")
        args.setdefault("RUN", args.pop("OUT"))
    unknown = sorted(set(args) - {"RUN", "minutes", "images", "size", "seed"})
    if "RUN" not in args or unknown:
        print("usage: python -m pipeline.worlds.buzzwire.fenet RUN=<folder> [minutes=4 "
              f"images=20000 size=64 seed=0]{'; unknown: ' + ', '.join(unknown) if unknown else ''}",
              file=sys.stderr)
        return 2
    size = int(args.get("size", 64))
    with stop.handling():  # a signal ends the training at once: nothing is saved
        try:
            net, report = train_fenet((size, size), minutes=float(args.get("minutes", 4)),
                                      images=int(args.get("images", 20_000)),
                                      seed=int(args.get("seed", 0)))
        except KeyboardInterrupt:
            print(f"stopped by {stop.signal_name() or 'SIGINT'}: no FENet saved; give the same "
                  "command again", file=sys.stderr)
            return stop.exit_code() if stop.asked() else 130
    save_fenet(net, report, Path(args["RUN"]) / "fenet.pt")
    print(table(report))
    return 0


if __name__ == "__main__":
    stop.exit_with(main())
