"""The host's speed, as a study records it with each run and checks before a minute budget.

A minute budget is one budget only on hosts of one speed: on 2026-12-25 a 17-minute `ours`
DAgger run made 11,343 learner updates against 41,720 the day before (same commit, neither
disturbed). The figure is the learner's step of `ours` on one thread (24x64 frames with the
compass, NLL, batch 64, the pipeline's fused Adam), in updates/s: the last row of
``benchmarks/bench_losses.py``, 11.7-13.5 on that host against 21.5 on 2026-12-21's. It tracks a
run's speed only roughly (that run's updates fell 3.7x, this step 1.8x: the world slows too), so
the check is loose (:data:`TOLERANCE`) and names its override. The figure is the host's fastest
step, not its median: that host ran the step in spells of about 7 and 11.5 updates/s lasting
seconds, so the median of 1 s read 6.1-10.5 there within minutes, the fastest step of 5 s 11-12.
"""

from __future__ import annotations

import statistics
import time

from pipeline.config.errors import ConfigError

#: A host whose step is more than this share slower or faster than the median of the records a
#: protocol already has is refused for a minute-budgeted run (``host_check=false`` overrides).
TOLERANCE = 0.35
#: The key of the figure in each part of ``host.json``.
KEY = "learner_steps_per_s"
BATCH = 64


def reference_step():
    """``(loss, optimiser, batch)``: the learner's step of `ours` on a random batch."""
    import torch

    from losses import NLLLoss, make_seed000_policy
    from losses.fake_batches import fake_transitions
    from pipeline.build import parts
    from pipeline.config.resolve import make_config

    torch.manual_seed(0)
    policy = make_seed000_policy(in_hw=(24, 64), compass=True)
    batch = fake_transitions(BATCH, (24, 64))
    batch["compass"] = torch.nn.functional.normalize(torch.randn(BATCH, 2), dim=-1)
    loss = NLLLoss(policy)
    return loss, parts.make_optimiser(make_config("mindagger", {}), loss.parameters()), batch


def host_speed(seconds: float = 5.0) -> float:
    """Updates/s of :func:`reference_step` on one thread, from its fastest step in ``seconds``
    (at least 5 steps), after a warm-up (first calls are ~10x slower)."""
    import torch

    loss, optimiser, batch = reference_step()

    def step():
        optimiser.zero_grad(set_to_none=True)
        loss(batch)["loss_nll"].backward()
        optimiser.step()

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for _ in range(3):
            step()
        times, end = [], time.perf_counter() + seconds
        while time.perf_counter() < end or len(times) < 5:
            t0 = time.perf_counter()
            step()
            times.append(time.perf_counter() - t0)
    finally:
        torch.set_num_threads(threads)
    return round(1.0 / min(times), 2)


def recorded_speeds(host_files) -> list[float]:
    """The speeds of the training parts of the given ``host.json`` contents."""
    return [float(p[KEY]) for host in host_files for p in host.get("parts", ())
            if p.get("what") == "train" and p.get(KEY)]


def unrecorded(host_files) -> int:
    """How many training parts of the given ``host.json`` contents hold no speed (made before
    speeds were recorded)."""
    return sum(1 for host in host_files for p in host.get("parts", ())
               if p.get("what") == "train" and not p.get(KEY))


_FIXES = ("Run it on a host like theirs, give a budget in updates (budget.learner_updates=N "
          "budget.minutes=0, a different option set), or pass host_check=false to train anyway "
          "(the page names a run that made few updates slow)")


def check_speed(speed: float, recorded: list[float], where: str, floor: float = 0.0) -> None:
    """Refuse a host whose speed is outside :data:`TOLERANCE` of the median of ``recorded``;
    with nothing recorded, one more than :data:`TOLERANCE` below ``floor`` (the least speed of
    the hosts that made speed-less records; 0: any host is the first)."""
    if recorded:
        median = statistics.median(recorded)
        if abs(speed / median - 1.0) <= TOLERANCE:
            return
        raise ConfigError(
            f"this host runs the learner's step at {speed:.1f} updates/s on one thread, the "
            f"{len(recorded)} recorded run(s) of {where} at {median:.1f} (median): a minute "
            f"budget here buys a different run ({speed / median:.0%} of theirs). " + _FIXES)
    if speed < floor * (1.0 - TOLERANCE):
        raise ConfigError(
            f"this host runs the learner's step at {speed:.1f} updates/s on one thread; the "
            f"runs of {where} were made before speeds were recorded, on hosts of at least "
            f"{floor:.1f}: a minute budget here buys a smaller run. " + _FIXES)
