"""PPO / A2C with depth auxiliaries, depth targets and the prev-action/reward transform."""
import math

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import ProbabilisticActor, set_recurrent_mode
from torchrl.objectives import ClipPPOLoss

from losses import A2CDepthLoss, DepthBinning, PPODepthLoss, depth_to_bins, make_nav_a3c_d1d2
from losses.fake_batches import fake_sequences

SMALL = dict(in_hw=(24, 24), feature_dim=32, lstm1_hidden=8, lstm2_hidden=16, depth_hidden=16)
LSTM_SIZES = {"lstm1": 8, "lstm2": 16}


def _nav():
    torch.manual_seed(0)
    return make_nav_a3c_d1d2(**SMALL)


def _rollout(batch=2, steps=4, seed=0):
    return fake_sequences(batch, steps, SMALL["in_hw"], lstm_sizes=LSTM_SIZES, seed=seed)


def _tiny_network():
    """obs one-hot -> logits = W[:, i]: the gradient of sample i is column i of W."""
    torch.manual_seed(0)
    return TensorDictSequential(
        TensorDictModule(nn.Linear(3, 4, bias=False), in_keys=["obs"], out_keys=["logits"]),
        TensorDictModule(nn.Linear(3, 1), in_keys=["obs"], out_keys=["state_value"]),
    )


def test_clipped_samples_give_zero_policy_gradient():
    net = _tiny_network()
    obs = torch.eye(3)
    action = torch.tensor([0, 1, 2])
    with torch.no_grad():
        logp = torch.log_softmax(net[0].module(obs), -1).gather(-1, action[:, None]).squeeze(-1)
    # ratios 1.5 (A > 0, above 1 + eps), 0.5 (A < 0, below 1 - eps), 1.0 (inside the range)
    old_logp = logp - torch.log(torch.tensor([1.5, 0.5, 1.0]))
    td = TensorDict({"obs": obs, "action": action, "action_log_prob": old_logp,
                     "advantage": torch.tensor([[1.0], [-1.0], [1.0]]), "value_target": torch.zeros(3, 1)}, [3])
    loss = PPODepthLoss(net, clip_epsilon=0.2, lambda_depth1=0.0, lambda_depth2=0.0, entropy_coeff=0.0)
    out = loss(td)
    assert out["clip_fraction"].item() == pytest.approx(2 / 3)
    out["loss_objective"].backward()
    grad = net[0].module.weight.grad  # (4 actions, 3 samples)
    assert torch.count_nonzero(grad[:, 0]) == 0
    assert torch.count_nonzero(grad[:, 1]) == 0
    assert grad[:, 2].abs().sum() > 0


def _grads(module):
    return {n: (p.grad.clone() if p.grad is not None else None) for n, p in module.named_parameters()}


def test_depth_losses_train_encoder_not_policy_head():
    nav = _nav()
    loss = PPODepthLoss(nav.network, lambda_depth1=1.0, lambda_depth2=1.0)
    out = loss(_rollout())
    heads = nav.network[6].module
    encoder = nav.network[0].module
    lstm2 = nav.network[5].lstm
    for name in ("loss_depth1", "loss_depth2"):
        nav.network.zero_grad(set_to_none=True)
        out[name].backward(retain_graph=True)
        assert heads.policy.weight.grad is None or torch.count_nonzero(heads.policy.weight.grad) == 0
        assert heads.value.weight.grad is None or torch.count_nonzero(heads.value.weight.grad) == 0
        assert encoder.convs[0].weight.grad.abs().sum() > 0
    assert lstm2.weight_ih_l0.grad.abs().sum() > 0  # D2 reaches through LSTM 2


def test_depth_loss_value_is_weighted_cross_entropy():
    nav = _nav()
    td = _rollout()
    loss = PPODepthLoss(nav.network, lambda_depth1=0.3, lambda_depth2=0.7)
    out = loss(td)
    with set_recurrent_mode(True):
        pred = nav.network(td.clone())
    target = depth_to_bins(td["depth"], DepthBinning())
    ce1 = F.cross_entropy(pred["depth1_logits"].reshape(-1, 8), target.reshape(-1))
    ce2 = F.cross_entropy(pred["depth2_logits"].reshape(-1, 8), target.reshape(-1))
    torch.testing.assert_close(out["loss_depth1"], 0.3 * ce1)
    torch.testing.assert_close(out["loss_depth2"], 0.7 * ce2)


def test_lambda_zero_is_exactly_torchrl_clip_ppo():
    nav = _nav()
    td = _rollout()
    ours = PPODepthLoss(nav.network, value_network=nav.core, lambda_depth1=0.0, lambda_depth2=0.0)
    ours.compute_advantage(td)
    out = ours(td)
    assert out["loss_depth1"].item() == 0.0 and out["loss_depth2"].item() == 0.0
    assert not out["loss_depth1"].requires_grad and not out["loss_depth2"].requires_grad
    total = sum(v for k, v in out.items() if k.startswith("loss_"))
    total.backward()
    ours_grads = _grads(nav.network)

    actor = ProbabilisticActor(nav.network, in_keys=["logits"], out_keys=["action"],
                               distribution_class=torch.distributions.Categorical, return_log_prob=True)
    reference = ClipPPOLoss(actor, nav.network, functional=False, entropy_coeff=0.01, critic_coeff=0.5)
    nav.network.zero_grad(set_to_none=True)
    with set_recurrent_mode(True):
        ref = reference(td)
    for key in ("loss_objective", "loss_critic", "loss_entropy"):
        torch.testing.assert_close(out[key], ref[key])
    sum(v for k, v in ref.items() if k.startswith("loss_")).backward()
    for name, grad in _grads(nav.network).items():
        if ours_grads[name] is None:
            assert grad is None or torch.count_nonzero(grad) == 0, name
        else:
            torch.testing.assert_close(ours_grads[name], grad, rtol=1e-4, atol=1e-6)


def test_a2c_objective_is_minus_logp_times_advantage():
    nav = _nav()
    td = _rollout(seed=4)
    loss = A2CDepthLoss(nav.network, lambda_depth1=0.5, lambda_depth2=0.0)
    loss.compute_advantage(td)
    out = loss(td)
    with set_recurrent_mode(True):
        pred = nav.network(td.clone())
    logp = torch.log_softmax(pred["logits"], -1).gather(-1, td["action"][..., None])
    torch.testing.assert_close(out["loss_objective"], -(logp * td["advantage"]).mean())
    assert out["loss_depth1"] > 0 and out["loss_depth2"].item() == 0.0
    assert set(loss.out_keys) <= set(out.keys())


def test_contract_batch_gae_inside_forward_and_keys():
    nav = _nav()
    td = _rollout(batch=3, steps=5, seed=2)
    loss = PPODepthLoss(nav.network, value_network=nav.core)
    assert set(loss.in_keys) >= {"pixels", "depth", "velocity", "prev_action", "prev_reward", "is_init", "action"}
    out = loss(td)  # no advantage in the batch: GAE runs inside forward
    assert "advantage" not in td.keys()
    for key in ("loss_objective", "loss_critic", "loss_entropy", "loss_depth1", "loss_depth2"):
        assert out[key].ndim == 0 and torch.isfinite(out[key])
    with_adv = loss.compute_advantage(td.clone())
    assert with_adv["advantage"].shape == (3, 5, 1)
    torch.testing.assert_close(loss(with_adv)["loss_objective"], out["loss_objective"])


def test_set_keys_renames_are_honoured():
    nav = _nav()
    td = _rollout(seed=5)
    loss = PPODepthLoss(nav.network, lambda_depth1=1.0, lambda_depth2=1.0)
    loss.compute_advantage(td)
    expected = loss(td)
    renamed = td.clone()
    for old, new in [("action", "move"), ("action_log_prob", "old_lp"), ("advantage", "adv"), ("depth", "depth_m")]:
        renamed.rename_key_(old, new)
    loss.set_keys(action="move", sample_log_prob="old_lp", advantage="adv", depth="depth_m")
    got = loss(renamed)
    for key in ("loss_objective", "loss_entropy", "loss_depth1", "loss_depth2"):
        torch.testing.assert_close(got[key], expected[key])
    with pytest.raises(KeyError):
        loss(td)  # the old names are no longer read


def test_missing_depth_is_a_clear_error_unless_lambdas_are_zero():
    nav = _nav()
    td = _rollout().exclude("depth")
    with pytest.raises(KeyError, match="lambdas to 0"):
        PPODepthLoss(nav.network)(td)
    out = PPODepthLoss(nav.network, lambda_depth1=0.0, lambda_depth2=0.0)(td)
    assert out["loss_depth1"].item() == 0.0


def test_depth_to_bins_hand_example():
    binning = DepthBinning(out_hw=(1, 4), num_bins=4, max_depth=8.0, power=1.0)  # edges 2, 4, 6
    # coarse pixels average pairs of columns: 1, 3, (4 + 6) / 2 = 5, and inf/nan -> max_depth = 8
    depth = torch.tensor([[1.0, 1.0, 3.0, 3.0, 4.0, 6.0, float("inf"), float("nan")]]).repeat(2, 1)
    assert torch.equal(depth_to_bins(depth, binning), torch.tensor([[0, 1, 2, 3]]))
    assert depth_to_bins(torch.full((2, 8), 4.0), binning)[0, 0].item() == 1  # an edge value goes to the lower bin
    assert torch.equal(DepthBinning(power=2.0).edges()[:2], 10.0 * torch.tensor([1 / 64, 4 / 64]))
    with pytest.raises(ValueError, match="smaller than the coarse map"):
        depth_to_bins(torch.zeros(2, 2), DepthBinning())


def test_prev_action_reward_transform_on_a_rollout():
    from torchrl.envs import Compose, GymEnv, InitTracker, TransformedEnv
    from torchrl.envs.utils import check_env_specs

    from losses import PrevActionReward

    env = TransformedEnv(GymEnv("CartPole-v1", categorical_action_encoding=True), Compose(InitTracker(), PrevActionReward(2)))
    check_env_specs(env)
    env.set_seed(0)
    r = env.rollout(8)
    assert r["prev_action"][0].item() == -1 and r["prev_reward"][0].item() == 0.0
    assert torch.equal(r["prev_action"][1:], r["action"][:-1])
    assert torch.equal(r["prev_reward"][1:], r["next", "reward"][:-1])
    assert math.isclose(float(r["next", "prev_reward"][0]), float(r["next", "reward"][0]))
