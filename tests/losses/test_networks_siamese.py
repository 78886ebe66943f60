"""Seed 001's siamese target network: shared branches, scene heads, the NLL loss."""

import pytest
import torch

from losses.networks import SiameseTargetNet

HW = (16, 32)


def views(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (n, *HW, 3), generator=g, dtype=torch.uint8)


def test_the_two_branches_are_one_set_of_weights():
    net = SiameseTargetNet(HW, num_scenes=2, embed=32, dropout=0.0).eval()
    calls = []
    net.siamese.register_forward_hook(lambda module, inputs, out: calls.append(out))
    pixels, target = views(3, 0), views(3, 1)
    net(pixels, target, torch.zeros(3, dtype=torch.long))
    assert len(calls) == 2  # the one siamese module embedded both views
    assert torch.allclose(calls[0], net.embed(pixels)) and torch.allclose(calls[1], net.embed(target))
    trunks = [m for m in net.modules() if type(m).__name__ == "Seed000Trunk"]
    assert len(trunks) == 1
    net.train()
    loss = net(pixels, target, torch.zeros(3, dtype=torch.long)).sum()
    loss.backward()
    assert net.trunk.convs[1].weight.grad.abs().sum() > 0


def test_scene_heads_answer_only_for_their_scene_and_a_shared_head_for_all():
    net = SiameseTargetNet(HW, num_scenes=3, embed=32, dropout=0.0).eval()
    pixels, target = views(4, 2), views(4, 3)
    scenes = torch.tensor([0, 1, 2, 1])
    before = net(pixels, target, scenes)
    with torch.no_grad():
        net.heads[1][-1].bias.add_(1.0)
    after = net(pixels, target, scenes)
    changed = (after - before).abs().sum(-1) > 0
    assert changed.tolist() == [False, True, False, True]
    assert net(pixels[:1], target[:1], torch.tensor(2)).shape == (1, 4)  # one id for the batch
    with pytest.raises(ValueError, match="scene_id 5 has no head"):
        net(pixels, target, torch.tensor([0, 1, 5, 1]))
    with pytest.raises(ValueError, match="pass scene_id"):
        net(pixels, target)
    shared = SiameseTargetNet(HW, num_scenes=3, shared_head=True, embed=32).eval()
    assert len(shared.heads) == 1
    assert torch.equal(shared(pixels, target, scenes), shared(pixels, target, torch.tensor([9] * 4)))


def test_it_learns_a_target_dependent_label_with_the_nll_loss():
    """The action depends only on which target is shown: the network must use that branch."""
    torch.manual_seed(0)
    net = SiameseTargetNet(HW, shared_head=True, embed=32, dropout=0.0)
    targets = torch.stack([torch.full((*HW, 3), 30, dtype=torch.uint8),
                           torch.full((*HW, 3), 220, dtype=torch.uint8)])
    optimiser = torch.optim.Adam(net.parameters(), lr=3e-3)
    for _ in range(25):
        which = torch.randint(0, 2, (16,))
        logits = net(views(16, int(torch.randint(0, 1000, ()))), targets[which])
        loss = torch.nn.functional.cross_entropy(logits, which * 2)  # target 0: forward, 1: left
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    net.eval()
    which = torch.tensor([0, 1] * 8)
    accuracy = (net(views(16, 7), targets[which]).argmax(-1) == which * 2).float().mean()
    assert accuracy == 1.0


def test_with_value_returns_logits_and_a_value():
    net = SiameseTargetNet(HW, num_scenes=2, embed=16, with_value=True).eval()
    logits, value = net(views(5), views(5, 1), torch.tensor([0, 1, 0, 1, 1]))
    assert logits.shape == (5, 4) and value.shape == (5, 1)


def test_repeated_target_views_are_embedded_once_with_the_same_result():
    torch.manual_seed(0)
    net = SiameseTargetNet((16, 24), num_scenes=2).eval()
    views = torch.randint(0, 256, (3, 16, 24, 3), dtype=torch.uint8)
    target = views[torch.tensor([0, 1, 0, 2, 1, 0])]
    calls = []
    hook = net.trunk.register_forward_hook(lambda m, i, o: calls.append(o.shape[0]))
    with torch.no_grad():
        once = net.embed_targets(target)
    hook.remove()
    assert calls == [3]  # three distinct views, one trunk pass
    with torch.no_grad():
        assert torch.allclose(once, net.embed(target), atol=1e-6)
