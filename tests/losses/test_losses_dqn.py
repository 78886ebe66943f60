"""DQN: hand-computed TD targets (plain and double), target-network freezing, epsilon decay."""
import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import Categorical
from torchrl.modules import QValueActor

from losses import make_dqn_loss, make_egreedy_policy, make_q_network, make_target_updater
from losses.fake_batches import fake_transitions

GAMMA = 0.4
ONLINE_Q = torch.tensor([[0.0, 1.0, 0.0, 0.0],   # state 0
                         [2.0, 5.0, 1.0, 0.0],   # state 1: online argmax = 1
                         [0.0, 0.0, 0.0, 3.0]])  # state 2
TARGET_Q = torch.tensor([[0.0, 0.0, 0.0, 0.0],
                         [4.0, 1.0, 2.0, 0.0],   # state 1: target max = 4 (action 0), target[1] = 1
                         [9.0, 9.0, 9.0, 9.0]])  # never used: the 2nd transition terminates


def _tabular_loss(double_dqn):
    table = nn.Linear(3, 4, bias=False)
    with torch.no_grad():
        table.weight.copy_(ONLINE_Q.T)
    qnet = QValueActor(table, in_keys=["obs"], spec=Categorical(4), action_space="categorical")
    loss = make_dqn_loss(qnet, gamma=GAMMA, double_dqn=double_dqn)
    with torch.no_grad():
        loss.target_value_network_params["module", "0", "module", "weight"].copy_(TARGET_Q.T)
    return loss


def _two_transitions():
    eye = torch.eye(3)
    return TensorDict({
        "obs": eye[[0, 1]], "action": torch.tensor([1, 2]),
        ("next", "obs"): eye[[1, 2]], ("next", "reward"): torch.tensor([[1.0], [-1.0]]),
        ("next", "done"): torch.tensor([[False], [True]]), ("next", "terminated"): torch.tensor([[False], [True]]),
    }, [2])


@pytest.mark.parametrize("double_dqn, y0", [(False, 1.0 + GAMMA * 4.0), (True, 1.0 + GAMMA * 1.0)])
def test_td_target_on_two_transitions(double_dqn, y0):
    td = _two_transitions()
    out = _tabular_loss(double_dqn)(td)
    q = torch.tensor([ONLINE_Q[0, 1], ONLINE_Q[1, 2]])  # Q(s, a) of the two transitions
    y = torch.tensor([y0, -1.0])  # the terminal transition's target is its reward
    torch.testing.assert_close(td["td_error"].squeeze(-1), (q - y) ** 2)
    torch.testing.assert_close(out["loss"], ((q - y) ** 2).mean())


def _fingerprint(params):
    return {k: v.detach().clone() for k, v in params.items(True, True)}


def _same(a, b):
    return all(torch.equal(a[k], b[k]) for k in a)


def test_target_network_frozen_until_hard_update():
    qnet = make_q_network(in_hw=(30, 40))
    loss = make_dqn_loss(qnet, double_dqn=True)
    updater = make_target_updater(loss, mode="hard", interval=3)
    optim = torch.optim.SGD(loss.parameters(), lr=0.1)
    frozen = _fingerprint(loss.target_value_network_params)
    for step in range(1, 4):
        out = loss(fake_transitions(8, (30, 40), seed=step))
        out["loss"].backward()
        optim.step()
        optim.zero_grad()
        online = _fingerprint(loss.value_network_params)
        if step < 3:  # params AND batch-norm buffers of the target are untouched
            assert _same(_fingerprint(loss.target_value_network_params), frozen)
            assert not _same(online, frozen)
        updater.step()
    assert _same(_fingerprint(loss.target_value_network_params), online)


def test_soft_update_moves_target_by_tau():
    qnet = make_q_network(in_hw=(30, 40))
    loss = make_dqn_loss(qnet)
    updater = make_target_updater(loss, mode="soft", tau=0.25)
    key = ("module", "0", "module", "head", "mlp", "2", "bias")
    with torch.no_grad():
        loss.value_network_params.get(key).add_(4.0)
    before = loss.target_value_network_params.get(key).clone()
    updater.step()
    torch.testing.assert_close(loss.target_value_network_params.get(key), before + 1.0)


def test_egreedy_linear_decay_and_greedy_at_the_end():
    qnet = make_q_network(in_hw=(30, 40)).eval()
    policy = make_egreedy_policy(qnet, annealing_num_steps=10)
    egreedy = policy[-1]
    assert egreedy.eps.item() == pytest.approx(1.0)
    egreedy.step(5)
    assert egreedy.eps.item() == pytest.approx(1.0 - 0.5 * (1.0 - 1e-4))
    egreedy.step(100)
    assert egreedy.eps.item() == pytest.approx(1e-4)
    td = fake_transitions(64, (30, 40)).exclude("action")
    out = policy(td)
    assert out["action"].dtype == torch.int64
    assert (out["action"] == out["action_value"].argmax(-1)).float().mean() > 0.95


def test_evaluation_epsilon_replaces_the_loaded_schedule_value():
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from collectors.rl_nodes import EvalModePolicy

    td = fake_transitions(256, (30, 40)).exclude("action")
    for eps, random_share in ((0.0, 0.0), (1.0, 0.75)):  # 1.0: uniform over 4 actions
        policy = EvalModePolicy(make_egreedy_policy(make_q_network(in_hw=(30, 40)).eval()),
                                epsilon=eps)
        policy.load_state_dict({**policy.state_dict(), "module.module.1.eps": torch.tensor(0.5)})
        torch.manual_seed(0)
        with set_exploration_type(ExplorationType.RANDOM):
            out = policy(td.clone())
        off_greedy = (out["action"] != out["action_value"].argmax(-1)).float().mean().item()
        assert off_greedy == pytest.approx(random_share, abs=0.08)
        with set_exploration_type(ExplorationType.DETERMINISTIC):  # greedy whatever epsilon
            out = policy(td.clone())
        assert torch.equal(out["action"], out["action_value"].argmax(-1))


def test_dqn_on_collector_batch_and_options():
    loss = make_dqn_loss(make_q_network(in_hw=(30, 40)), gamma=0.4)
    out = loss(fake_transitions(8, (30, 40)))
    assert out["loss"].ndim == 0 and out["loss"].requires_grad
    with pytest.raises(ValueError, match="gamma"):
        make_dqn_loss(make_q_network(in_hw=(30, 40)), gamma=1.5)
    with pytest.raises(ValueError, match="mode"):
        make_target_updater(loss, mode="polyak")
