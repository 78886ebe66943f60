"""Learner throughput of each loss + network at batch 64 on CPU, against bare PyTorch.

For every family the same network (same modules, same weights) is updated two ways in the
same run: through this package's TorchRL loss module (TensorDict in, loss_* out) and through
a hand-written PyTorch forward + loss + backward + Adam step. The two sides alternate one
update at a time, so machine load hits both alike. Prints updates/s (from median step
times), samples/s and the ratio (target: loss module >= 0.9x bare). The last case is the
training run's own step (24x64 frames): the pipeline's optimiser (``parts.make_optimiser``,
fused Adam) against PyTorch's default per-parameter Adam.

Run: ``python benchmarks/bench_losses.py [--seconds S]`` (``make bench`` runs it).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

os.environ.setdefault("RL_WARNINGS", "False")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from losses import (  # noqa: E402
    A2CDepthLoss,
    NLLLoss,
    PPODepthLoss,
    depth_to_bins,
    make_dqn_loss,
    make_nav_a3c_d1d2,
    make_q_network,
    make_seed000_policy,
    make_target_updater,
)
from losses.fake_batches import fake_sequences, fake_transitions  # noqa: E402

BATCH = 64
HW = (60, 160)


def _step(optim, loss):
    optim.zero_grad(set_to_none=True)
    loss.backward()
    optim.step()


def nll_case():
    policy = make_seed000_policy(in_hw=HW)
    loss = NLLLoss(policy)
    td = fake_transitions(BATCH, HW)
    net, px, y = policy.module, td["pixels"], td["expert_action"]
    opt_a, opt_b = torch.optim.Adam(loss.parameters(), 1e-4), torch.optim.Adam(net.parameters(), 1e-4)
    return (lambda: _step(opt_a, loss(td)["loss_nll"]),
            lambda: _step(opt_b, F.cross_entropy(net(px), y)))


def dqn_case():
    qnet = make_q_network(in_hw=HW)
    loss = make_dqn_loss(qnet, gamma=0.4, double_dqn=True)
    updater = make_target_updater(loss, mode="hard", interval=100)
    td = fake_transitions(BATCH, HW)
    net = qnet.module[0].module  # the Seed000Net inside the QValueActor
    target = make_q_network(in_hw=HW).module[0].module
    target.load_state_dict(net.state_dict())
    opt_a, opt_b = torch.optim.Adam(loss.parameters(), 1e-4), torch.optim.Adam(net.parameters(), 1e-4)
    px, nxt, a = td["pixels"], td["next", "pixels"], td["action"]
    r, term = td["next", "reward"].squeeze(-1), td["next", "terminated"].squeeze(-1).float()

    def library():
        _step(opt_a, loss(td)["loss"])
        updater.step()

    def bare():
        q = net(px).gather(-1, a[:, None]).squeeze(-1)
        with torch.no_grad():
            next_a = net(nxt).argmax(-1, keepdim=True)
            y = r + 0.4 * (1 - term) * target(nxt).gather(-1, next_a).squeeze(-1)
        _step(opt_b, F.mse_loss(q, y))

    return library, bare


def _bare_nav_forward(nav, td):
    """The NavA3C+D1D2 forward written with the raw nn modules (no TensorDict, no resets)."""
    m = nav.network
    conv, feat = m[0].module(td["pixels"])
    d1 = m[1].module(conv)
    h1, _ = m[3].lstm(m[2].module(feat, td["prev_reward"]))
    h2, _ = m[5].lstm(m[4].module(h1, feat, td["prev_action"], td["velocity"]))
    logits, value = m[6].module(h2)
    return logits, value, d1, m[7].module(h2)


def _actor_critic_case(loss_cls, ppo: bool):
    nav = make_nav_a3c_d1d2(in_hw=HW)
    loss = loss_cls(nav.network, value_network=nav.core, lambda_depth1=1.0, lambda_depth2=1.0)
    td = fake_sequences(4, BATCH // 4, HW)
    loss.compute_advantage(td)
    params = list(nav.network.parameters())
    opt_a, opt_b = torch.optim.Adam(params, 1e-4), torch.optim.Adam(params, 1e-4)
    adv, vt, act, old = td["advantage"].squeeze(-1), td["value_target"], td["action"], td["action_log_prob"]
    depth = td["depth"]

    def library():
        out = loss(td)
        _step(opt_a, sum(v for k, v in out.items() if k.startswith("loss_")))

    def bare():
        logits, value, d1, d2 = _bare_nav_forward(nav, td)
        target = depth_to_bins(depth)
        logp_all = torch.log_softmax(logits, -1)
        logp = logp_all.gather(-1, act[..., None]).squeeze(-1)
        if ppo:
            ratio = (logp - old).exp()
            objective = -torch.min(ratio * adv, ratio.clamp(0.8, 1.2) * adv).mean()
        else:
            objective = -(logp * adv).mean()
        entropy = -(logp_all.exp() * logp_all).sum(-1).mean()
        critic = 0.5 * F.smooth_l1_loss(value, vt)
        ce1 = F.cross_entropy(d1.reshape(-1, d1.shape[-1]), target.reshape(-1))
        ce2 = F.cross_entropy(d2.reshape(-1, d2.shape[-1]), target.reshape(-1))
        _step(opt_b, objective - 0.01 * entropy + critic + ce1 + ce2)

    return library, bare


def optimiser_case():
    """The run's learner step (24x64 frames, compass, NLL) with the pipeline's optimiser
    (``parts.make_optimiser``: fused Adam) against PyTorch's default per-parameter Adam loop;
    its first column is the host speed a study records (``pipeline.studies.speed``)."""
    import copy

    from pipeline.config.resolve import make_config
    from pipeline.studies.speed import reference_step

    loss_a, opt_a, td = reference_step()
    loss_b = copy.deepcopy(loss_a)
    opt_b = torch.optim.Adam(loss_b.parameters(), make_config("mindagger", {}).optim.lr)
    return (lambda: _step(opt_a, loss_a(td)["loss_nll"]),
            lambda: _step(opt_b, loss_b(td)["loss_nll"]))


CASES = {
    "seed000 CNN + NLLLoss": nll_case,
    "seed000 Q-net + DQNLoss (double)": dqn_case,
    "NavA3C+D1D2 + PPODepthLoss": lambda: _actor_critic_case(PPODepthLoss, ppo=True),
    "NavA3C+D1D2 + A2CDepthLoss": lambda: _actor_critic_case(A2CDepthLoss, ppo=False),
    "24x64 NLL step, fused vs loop Adam": optimiser_case,
}


def measure(library, bare, seconds: float) -> tuple[float, float]:
    """Alternate single updates of the two sides; return updates/s from median step times.

    Per-update interleaving and medians keep the comparison fair when other processes
    share the CPU (load hits both sides alike; spikes do not move a median).
    """
    warm = time.perf_counter()  # first calls are ~10x slower (allocator, oneDNN primitives)
    while time.perf_counter() - warm < seconds / 4:
        library()
        bare()
    times = {library: [], bare: []}
    start = time.perf_counter()
    while time.perf_counter() - start < seconds or len(times[bare]) < 5:
        for fn in (library, bare):
            t0 = time.perf_counter()
            fn()
            times[fn].append(time.perf_counter() - t0)
    return 1.0 / statistics.median(times[library]), 1.0 / statistics.median(times[bare])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="measuring time per case (both sides together)")
    args = parser.parse_args(argv)
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, batch {BATCH}, frames {HW[0]}x{HW[1]}")
    print(f"{'case':36s} {'module upd/s':>12s} {'bare upd/s':>11s} {'module smp/s':>13s} {'ratio':>6s}")
    worst = float("inf")
    for name, make in CASES.items():
        library, bare = make()
        lib_ups, bare_ups = measure(library, bare, args.seconds)
        ratio = lib_ups / bare_ups
        worst = min(worst, ratio)
        print(f"{name:36s} {lib_ups:12.2f} {bare_ups:11.2f} {lib_ups * BATCH:13.1f} {ratio:6.2f}")
    print(f"worst ratio {worst:.2f} (target >= 0.90)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
