"""Networks of losses/: seed-000 CNN, Q-network, NavA3C+D1D2 (shapes, counts, recurrence)."""
import pytest
import torch
from tensordict import TensorDict

from losses.fake_batches import fake_sequences
from losses.networks import (NavQNet, Seed000Net, Seed000Trunk, last_kernel, make_nav_a3c_d1d2,
                             make_nav_q_network, make_q_network)
from losses.networks import reactive
from torchrl.modules import set_recurrent_mode


def _pixels(*shape):
    return torch.randint(0, 256, (*shape, 3), dtype=torch.uint8)


def test_seed000_60x160_reduces_to_128x1x1_and_4_logits():
    net = Seed000Net((60, 160)).eval()
    frames = torch.rand(2, 3, 60, 160)
    before_last = net.trunk.convs[:-4](frames)  # everything up to the last conv block
    assert before_last.shape == (2, 64, 2, 5)
    assert net.trunk.convs(frames).shape == (2, 128, 1, 1)
    assert net(_pixels(2, 60, 160)).shape == (2, 4)
    assert net.trunk.convs[-4].kernel_size == (2, 5)


def test_seed000_parameter_count_matches_docstring():
    count = sum(p.numel() for p in Seed000Net((60, 160)).parameters())
    convs = (3 * 16 + 16 * 32 + 32 * 32 + 32 * 64 + 64 * 64) * 25 + 64 * 128 * 10 + (16 + 32 + 32 + 64 + 64 + 128)
    bn = 2 * (3 + 16 + 32 + 32 + 64 + 64 + 128)
    fc = 128 * 64 + 64 + 64 * 4 + 4
    assert count == convs + bn + fc == 284_650
    assert "284,650" in reactive.__doc__


@pytest.mark.parametrize("hw, kernel", [((60, 160), (2, 5)), ((120, 160), (4, 5)), ((32, 32), (1, 1)), ((30, 40), (1, 2))])
def test_last_kernel_rule_reduces_any_size_to_1x1(hw, kernel):
    assert last_kernel(hw) == kernel
    trunk = Seed000Trunk(hw).eval()
    assert trunk.convs(torch.rand(1, 3, *hw)).shape == (1, 128, 1, 1)


def test_seed000_any_batch_dims_and_uint8_equals_scaled_float():
    net = Seed000Net((30, 40)).eval()
    px = _pixels(2, 3, 30, 40)
    out = net(px)
    assert out.shape == (2, 3, 4)
    torch.testing.assert_close(out, net(px.float() / 255))
    first = Seed000Net((30, 40), pixels_layout="channels_first").eval()
    first.load_state_dict(net.state_dict())
    torch.testing.assert_close(first(px.permute(0, 1, 4, 2, 3)), out)


def test_seed000_bad_input_errors_name_the_fix():
    net = Seed000Net((30, 40))
    with pytest.raises(ValueError, match=r"in_hw=\(60, 160\)"):
        net(_pixels(2, 60, 160))
    with pytest.raises(ValueError, match="channels_first"):
        net(torch.zeros(2, 3, 30, 40, dtype=torch.uint8))
    with pytest.raises(ValueError, match="pixels_layout"):
        Seed000Trunk((30, 40), pixels_layout="nhwc")


def test_seed000_with_a_compass_reads_it_beside_the_pixels():
    net = Seed000Net((30, 40), compass=True).eval()
    plain = Seed000Net((30, 40))
    assert sum(p.numel() for p in net.parameters()) == sum(p.numel() for p in plain.parameters()) + 128
    px, angle = _pixels(5, 30, 40), torch.linspace(-3, 3, 5).unsqueeze(-1)
    east, turned = torch.cat([angle.cos(), angle.sin()], -1), torch.tensor([[0.0, 1.0]]).expand(5, 2)
    assert net(px, east).shape == (5, 4)
    assert not torch.allclose(net(px, east), net(px, turned))  # the heading changes the logits
    policy = reactive.make_seed000_policy(net)
    assert policy.in_keys == ["pixels", "compass"]
    with pytest.raises(ValueError, match="pass the 'compass' entry"):
        net(px)
    with pytest.raises(ValueError, match="pixels only"):
        plain(px, east)
    with pytest.raises(ValueError, match=r"\(cos, sin\)"):
        net(px, angle)


def test_frame_standardisation_makes_the_network_blind_to_a_floor_of_another_colour():
    """input_norm='image': a colour shift of one channel over the whole frame (a floor or wall
    of another tint) leaves the logits unchanged; seed 000's batch norm alone does not."""
    torch.manual_seed(0)
    frames = torch.randint(40, 160, (6, 30, 40, 3), dtype=torch.uint8)
    tinted = frames.clone()
    tinted[..., 0] += 60  # no overflow: at most 219
    per_frame = Seed000Net((30, 40), input_norm="image").eval()
    batch = Seed000Net((30, 40)).eval()
    batch.load_state_dict(per_frame.state_dict())  # the same weights: no parameters are added
    torch.testing.assert_close(per_frame(tinted), per_frame(frames), atol=1e-5, rtol=1e-5)
    assert (batch(tinted) - batch(frames)).abs().max() > 1e-5  # measured 3e-4 (logits ~0.07)
    with pytest.raises(ValueError, match="input_norm='pixel' is unknown"):
        Seed000Trunk((30, 40), input_norm="pixel")


def test_the_input_norm_option_reaches_the_network_and_old_runs_keep_the_batch_norm():
    from pipeline.build import networks
    from pipeline.config.resolve import make_config

    kind, spec = networks.network_spec(make_config("mindagger", {"net.input_norm": "image"}))
    assert isinstance(networks.build_network(kind, spec).trunk.standardise, reactive.FrameStandardise)
    old = {k: v for k, v in spec.items() if k != "input_norm"}  # a policy.pt written before it
    assert isinstance(networks.build_network(kind, old).trunk.standardise, torch.nn.Identity)


def test_q_network_shares_trunk_and_writes_torchrl_keys():
    trunk = Seed000Trunk((30, 40))
    policy_net = Seed000Net(trunk=trunk)
    qnet = make_q_network(trunk).eval()
    td = qnet(TensorDict({"pixels": _pixels(5, 30, 40)}, [5]))
    assert td["action_value"].shape == (5, 4)
    assert td["action"].dtype == torch.int64 and td["action"].shape == (5,)
    assert torch.equal(td["action"], td["action_value"].argmax(-1))
    q_params = {id(p) for p in qnet.parameters()}
    assert all(id(p) in q_params for p in policy_net.trunk.parameters())


def test_nav_q_network_is_mnih_2013s_dqn_on_navs_encoder():
    net = NavQNet((48, 64), num_actions=4)
    convs = [m for m in net.encoder.convs if isinstance(m, torch.nn.Conv2d)]
    assert [(c.out_channels, c.kernel_size, c.stride) for c in convs] == [
        (16, (8, 8), (4, 4)), (32, (4, 4), (2, 2))]
    assert net.encoder.conv_dim == 32 * 4 * 6  # 48x64 -> 11x15 -> 4x6
    qnet = make_nav_q_network((48, 64))
    td = qnet(TensorDict({"pixels": _pixels(3, 48, 64)}, [3]))
    assert td["action_value"].shape == (3, 4) and td["action"].shape == (3,)
    assert torch.equal(td["action"], td["action_value"].argmax(-1))
    assert net(_pixels(2, 5, 48, 64)).shape == (2, 5, 4)  # any batch dims
    with pytest.raises(ValueError, match="at least 20x20"):
        NavQNet((16, 32))


def test_nav_network_shapes():
    nav = make_nav_a3c_d1d2(in_hw=(32, 32))
    td = fake_sequences(2, 3, (32, 32))[:, 0]
    out = nav.network(td)
    assert out["logits"].shape == (2, 4)
    assert out["state_value"].shape == (2, 1)
    assert out["depth1_logits"].shape == (2, 4, 16, 8)
    assert out["depth2_logits"].shape == (2, 4, 16, 8)
    assert out["next", "lstm2_h"].shape == (2, 1, 256)
    with pytest.raises(ValueError, match="at least 20x20"):
        make_nav_a3c_d1d2(in_hw=(16, 16))


def test_nav_prev_action_minus_one_is_zero_one_hot():
    from losses.networks.navigation import Lstm2Input

    mod = Lstm2Input(4)
    x = mod(torch.zeros(3, 2), torch.zeros(3, 5), torch.tensor([-1, 0, 3]), torch.zeros(3, 3))
    one_hot = x[:, 7:11]
    assert torch.equal(one_hot, torch.tensor([[0.0, 0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1]]))


def test_lstm_step_by_step_equals_sequence_mode():
    torch.manual_seed(0)
    nav = make_nav_a3c_d1d2(in_hw=(24, 24), lstm1_hidden=8, lstm2_hidden=16, feature_dim=32)
    steps = 6
    seq = fake_sequences(1, steps, (24, 24), lstm_sizes={"lstm1": 8, "lstm2": 16}, seed=3)[0]
    seq["is_init"][3] = True  # a second episode starts mid-sequence
    hidden_keys = ["lstm1_h", "lstm1_c", "lstm2_h", "lstm2_c"]
    step_logits, step_values = [], []
    carried = {k: torch.zeros_like(seq[0][k]) for k in hidden_keys}
    for t in range(steps):
        td = seq[t].clone()
        for k in hidden_keys:  # what the collector stores: primer zeros on reset, else carried state
            td[k] = torch.zeros_like(carried[k]) if td["is_init"].item() else carried[k]
            seq[k][t] = td[k]
        out = nav.core(td)
        step_logits.append(out["logits"])
        step_values.append(out["state_value"])
        carried = {k: out["next", k] for k in hidden_keys}
    with set_recurrent_mode(True):
        seq_out = nav.core(seq.clone())
    torch.testing.assert_close(seq_out["logits"], torch.stack(step_logits), rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(seq_out["state_value"], torch.stack(step_values), rtol=1e-4, atol=1e-5)
    # and the reset matters: without it the outputs after t=3 differ
    seq["is_init"][3] = False
    with set_recurrent_mode(True):
        leaky = nav.core(seq.clone())
    assert not torch.allclose(leaky["logits"][3:], torch.stack(step_logits)[3:], atol=1e-5)
