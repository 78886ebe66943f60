"""NLLLoss: equals cross-entropy, accuracy, class weights, key renames, contract batches."""
import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from losses import NLLLoss, make_seed000_policy
from losses.fake_batches import fake_transitions


def _linear_actor(in_key="obs", out_key="logits"):
    torch.manual_seed(0)
    return TensorDictModule(nn.Linear(6, 4), in_keys=[in_key], out_keys=[out_key])


def _batch(n=32, label_key="expert_action"):
    g = torch.Generator().manual_seed(1)
    return TensorDict({"obs": torch.randn(n, 6, generator=g), label_key: torch.randint(0, 4, (n,), generator=g)}, [n])


@pytest.mark.parametrize("reduction", ["mean", "sum"])
def test_nll_equals_cross_entropy(reduction):
    actor, td = _linear_actor(), _batch()
    out = NLLLoss(actor, reduction=reduction)(td)
    expected = F.cross_entropy(actor.module(td["obs"]), td["expert_action"], reduction=reduction)
    torch.testing.assert_close(out["loss_nll"], expected)
    if reduction == "sum":  # the paper's -sum_i ln p(y_i | x_i)
        logp = torch.log_softmax(actor.module(td["obs"]), -1).gather(-1, td["expert_action"][:, None])
        torch.testing.assert_close(out["loss_nll"], -logp.sum())


def test_nll_class_weights_match_cross_entropy_weights():
    actor, td = _linear_actor(), _batch()
    w = torch.tensor([1.0, 2.0, 0.5, 3.0])
    out = NLLLoss(actor, class_weights=w)(td)
    torch.testing.assert_close(out["loss_nll"], F.cross_entropy(actor.module(td["obs"]), td["expert_action"], weight=w))


def test_accuracy_on_hand_made_batch():
    logits = torch.tensor([[5.0, 0, 0, 0], [0, 5.0, 0, 0], [0, 0, 5.0, 0], [0, 0, 0, 5.0]])
    actor = TensorDictModule(nn.Identity(), in_keys=["obs"], out_keys=["logits"])
    td = TensorDict({"obs": logits, "expert_action": torch.tensor([0, 1, 3, 3])}, [4])
    out = NLLLoss(actor)(td)
    assert out["accuracy"].item() == pytest.approx(0.75)
    assert not out["accuracy"].requires_grad


def test_set_keys_renames_are_honoured():
    actor = _linear_actor(out_key="pi_logits")
    td = _batch(label_key="teacher")
    loss = NLLLoss(actor)
    with pytest.raises(KeyError, match="set_keys"):
        loss(td)
    loss.set_keys(label="teacher", logits="pi_logits")
    out = loss(td)
    torch.testing.assert_close(out["loss_nll"], F.cross_entropy(actor.module(td["obs"]), td["teacher"]))
    assert "teacher" in loss.in_keys


def test_nll_on_collector_batch_trains_seed000():
    td = fake_transitions(16, (30, 40))
    policy = make_seed000_policy(in_hw=(30, 40))
    loss = NLLLoss(policy)
    out = loss(td)
    out["loss_nll"].backward()
    grads = [p.grad for p in loss.parameters()]
    assert all(g is not None for g in grads) and sum(g.abs().sum() for g in grads) > 0
    assert "logits" in td.keys()  # the input batch is not overwritten by the actor's output
    torch.testing.assert_close(td["logits"], fake_transitions(16, (30, 40))["logits"])


def test_bad_options_and_labels():
    with pytest.raises(ValueError, match="reduction"):
        NLLLoss(_linear_actor(), reduction="avg")
    td = _batch()
    td["expert_action"] = td["expert_action"].float()
    with pytest.raises(TypeError, match="integer"):
        NLLLoss(_linear_actor())(td)
