"""Schedules, the mixture policy and the write-path filters, on synthetic TensorDicts."""

import math

import pytest
import torch
from tensordict import TensorDict
from tests.helpers.tiny_nets import PixelMeanNet
from torch import nn

from collectors import (DaggerSchedule, DeepActiveSchedule, DisagreementFilter, EntropyFilter,
                        ExpertSchedule, KeepAll, MinDaggerSchedule, MixturePolicy,
                        make_parts, make_schedule)
from collectors.schedules import policy_entropy


def states(n, seed=0, size=8):
    g = torch.Generator().manual_seed(seed)
    return TensorDict(pixels=torch.randint(0, 256, (n, size, size, 3), generator=g,
                                           dtype=torch.uint8),
                      expert_action=torch.randint(0, 4, (n,), generator=g), batch_size=[n])


# -- schedules ----------------------------------------------------------------------------
def test_mindagger_alpha_is_0975_to_the_runs_finished_per_node():
    schedule = MinDaggerSchedule()
    alphas = [schedule.start_run(node=0) for _ in range(30)]
    assert [t for t, _ in alphas] == list(range(30))
    assert [a for _, a in alphas] == pytest.approx([0.975 ** t for t in range(30)])
    assert schedule.start_run(node=1) == (0, 1.0)  # nodes count their own runs
    assert schedule.runs_finished(0) == 30


def test_mindagger_alpha_can_decay_per_pass_through_the_training_mazes():
    schedule = MinDaggerSchedule(pass_runs=4)
    runs = [schedule.start_run(node=k % 2) for k in range(12)]  # two nodes take turns
    assert [t for t, _ in runs] == [0] * 4 + [1] * 4 + [2] * 4
    assert [a for _, a in runs] == pytest.approx([0.975 ** (k // 4) for k in range(12)])
    assert schedule.runs_finished(0) == schedule.runs_finished(1) == 6
    with pytest.raises(ValueError, match="pass_runs"):
        MinDaggerSchedule(pass_runs=0)


def test_dagger_beta_decays_after_each_agent_run():
    schedule = DaggerSchedule()
    betas = [schedule.start_run()[1] for _ in range(50)]
    assert betas == pytest.approx([0.9 * 0.95 ** k for k in range(50)])
    assert DaggerSchedule(beta0=0.5, gamma=0.8).value(3) == pytest.approx(0.5 * 0.8 ** 3)


def test_dagger_beta_restarts_every_T_agent_runs_of_a_node():
    """Seed 001: T agent runs ("trajectories") per iteration, beta decayed after each, beta0
    again at the next iteration; the nodes count their own runs."""
    schedule = DaggerSchedule(beta0=0.9, gamma=0.95, pass_runs=3)
    betas = [schedule.start_run(node=0)[1] for _ in range(7)]
    assert betas == pytest.approx([0.9, 0.9 * 0.95, 0.9 * 0.95 ** 2] * 2 + [0.9])
    assert schedule.start_run(node=1)[1] == pytest.approx(0.9)  # node 1's first agent run
    with pytest.raises(ValueError, match="pass_runs"):
        DaggerSchedule(pass_runs=-1)
    with pytest.warns(DeprecationWarning, match="pass_runs"):  # the old name, until 0.3.0
        assert DaggerSchedule(trajectories=3).pass_runs == 3


def test_expert_and_deep_active_gates():
    probs = torch.tensor([[1.0, 0.0, 0.0, 0.0], [0.25] * 4, [0.7, 0.1, 0.1, 0.1],
                          [0.4, 0.3, 0.2, 0.1]])
    entropy = policy_entropy(probs)
    assert entropy[0] == 0 and entropy[1] == pytest.approx(math.log(4))
    gate = DeepActiveSchedule().expert_mask(0.0, probs)
    assert gate.tolist() == (entropy > 0.9).tolist() == [False, True, True, True]
    assert DeepActiveSchedule(threshold=1.2).expert_mask(0.0, probs).tolist() == [
        False, True, False, True]
    assert ExpertSchedule().expert_mask(ExpertSchedule().value(7), probs).all()


def test_schedule_state_survives_checkpoint_restore():
    schedule = MinDaggerSchedule()
    for node in (0, 0, 0, 2):
        schedule.start_run(node)
    restored = MinDaggerSchedule()
    restored.load_state_dict(schedule.state_dict())
    assert restored.start_run(0) == (3, pytest.approx(0.975 ** 3))
    assert restored.runs_finished(2) == 1
    with pytest.raises(ValueError, match="'alpha-decay' schedule state into a 'beta-decay'"):
        DaggerSchedule().load_state_dict(schedule.state_dict())
    with pytest.raises(ValueError, match="max_nodes"):
        MinDaggerSchedule(max_nodes=2).start_run(node=5)
    with pytest.raises(ValueError, match="Unknown schedule"):
        make_schedule("dqn")


# -- mixture policy -----------------------------------------------------------------------
def test_policy_writes_its_keys_for_single_and_batched_states():
    policy = MixturePolicy(PixelMeanNet(), MinDaggerSchedule(), speed=True)
    single = policy(states(1)[0])
    assert single["action"].shape == () and single["logits"].shape == (4,)
    assert single["speed"].shape == (1,) and single["expert_used"].dtype == torch.bool
    batch = policy(states(16))
    assert batch["probs"].shape == (16, 4)
    assert torch.equal(batch["learner_action"], batch["logits"].argmax(-1))
    assert torch.equal(batch["disagree"], batch["learner_action"] != batch["expert_action"])
    executed = batch["probs"].gather(-1, batch["action"].unsqueeze(-1))
    assert torch.allclose(batch["speed"], executed)
    with pytest.raises(KeyError, match="expert_action"):
        policy(TensorDict(pixels=states(2)["pixels"], batch_size=[2]))


def test_policy_executes_expert_or_learner_by_schedule():
    data = states(64)
    expert = MixturePolicy(PixelMeanNet(), ExpertSchedule())(data.clone())
    assert torch.equal(expert["action"], expert["expert_action"]) and expert["expert_used"].all()
    learner = MixturePolicy(PixelMeanNet(), DaggerSchedule(beta0=0.0))(data.clone())
    assert torch.equal(learner["action"], learner["learner_action"])
    assert not learner["expert_used"].any()


def test_alpha_mixture_is_drawn_per_step_from_a_seeded_generator():
    data = states(4000)
    masks = [MixturePolicy(PixelMeanNet(), DaggerSchedule(beta0=0.3, gamma=1.0), seed=s)(
        data.clone())["expert_used"] for s in (7, 7, 8)]
    assert torch.equal(masks[0], masks[1]) and not torch.equal(masks[0], masks[2])
    assert abs(masks[0].float().mean().item() - 0.3) < 0.04
    used = masks[0]
    out = MixturePolicy(PixelMeanNet(), DaggerSchedule(beta0=0.3, gamma=1.0), seed=7)(data)
    assert torch.equal(out["action"][used], out["expert_action"][used])
    assert torch.equal(out["action"][~used], out["learner_action"][~used])


def test_weights_are_refreshed_only_at_the_start_of_a_run():
    learner = PixelMeanNet()
    policy = MixturePolicy(learner, MinDaggerSchedule())
    step = states(1)[0]
    step.set("is_init", torch.tensor([True]))
    step.set("policy_version", torch.tensor(3))
    first = policy(step.clone())
    assert first["episode_id"] == 0 and first["acting_version"] == 3
    with torch.no_grad():
        learner.fc.bias.add_(10.0 * torch.arange(4.0))
    step.set("is_init", torch.tensor([False]))
    mid_run = policy(step.clone())
    assert torch.equal(mid_run["logits"], first["logits"])  # same weights during the run
    step.set("is_init", torch.tensor([True]))
    step.set("policy_version", torch.tensor(4))
    next_run = policy(step.clone())
    assert not torch.allclose(next_run["logits"], first["logits"])
    assert next_run["episode_id"] == 1 and next_run["acting_version"] == 4
    assert policy.current_alpha == pytest.approx(0.975)


# -- filters ------------------------------------------------------------------------------
def known_batch():
    batch = states(8)
    batch["expert_action"] = torch.tensor([0, 1, 2, 3, 0, 1, 2, 3])
    batch["learner_action"] = torch.tensor([0, 0, 2, 2, 0, 1, 1, 3])
    batch["disagree"] = batch["learner_action"] != batch["expert_action"]
    batch["probs"] = torch.tensor([[0.97, 0.01, 0.01, 0.01], [0.25] * 4] * 4)
    batch["entropy"] = policy_entropy(batch["probs"])
    batch["node_id"] = torch.tensor([0, 0, 0, 0, 1, 1, 1, 1])
    return batch


def test_disagreement_filter_keeps_exactly_the_disagreeing_rows():
    batch, keep = known_batch(), DisagreementFilter()
    out = keep.inv(batch)
    assert out.batch_size == (3,)
    assert torch.equal(out["pixels"], batch["pixels"][[1, 3, 6]])
    assert keep.seen[:2].tolist() == [4, 4] and keep.kept[:2].tolist() == [2, 1]
    batch.del_("disagree")  # falls back to comparing the actions
    assert torch.equal(DisagreementFilter().inv(batch)["expert_action"], torch.tensor([1, 3, 2]))


def test_disagreement_filter_with_a_margin_also_keeps_narrow_agreements():
    batch = known_batch()
    # agreeing rows 0, 2, 4, 5, 7 give pi_t's label these probabilities:
    p_label = {0: 0.95, 2: 0.55, 4: 0.70, 5: 0.40, 7: 0.99}
    probs = torch.full((8, 4), 0.0)
    for row, action in enumerate(batch["learner_action"].tolist()):
        p = p_label.get(row, 0.6)
        probs[row] = (1 - p) / 3
        probs[row, action] = p
    batch["probs"] = probs
    keep = DisagreementFilter(margin=0.6)
    out = keep.inv(batch)
    assert torch.equal(out["pixels"], batch["pixels"][[1, 2, 3, 5, 6]])
    assert keep.kept[:2].tolist() == [3, 2] and keep.states_seen == 8
    plain = DisagreementFilter(margin=0.0).inv(batch)  # seed 000's rule: disagreements only
    assert torch.equal(plain["pixels"], batch["pixels"][[1, 3, 6]])
    assert DisagreementFilter(margin=1.0).inv(batch).batch_size == (8,)
    with pytest.raises(KeyError, match="needs the learner's 'probs'"):
        DisagreementFilter(margin=0.6).inv(batch.exclude("probs"))
    with pytest.raises(ValueError, match="margin=1.5"):
        DisagreementFilter(margin=1.5)
    assert make_parts("alpha-decay", "disagreement", margin=0.3)[1].margin == 0.3
    with pytest.raises(ValueError, match="'disagreement' filter only"):
        make_parts("beta-decay", "all", margin=0.3)


def test_disagreement_filter_keeps_a_seeded_share_of_the_agreeing_states():
    import pickle

    batch = known_batch().expand(500, 8).reshape(-1).clone()  # 1,500 disagree, 2,500 agree
    batch["row"] = torch.arange(4000)
    keep = DisagreementFilter(agreeing=0.2, seed=4)
    out = keep.inv(batch)
    agreeing_kept = int((out["learner_action"] == out["expert_action"]).sum())
    assert int(out["disagree"].sum()) == 1500  # every disagreement stays
    assert 400 < agreeing_kept < 600  # 20 % of 2,500, binomial spread under 5 sigma
    again = DisagreementFilter(agreeing=0.2, seed=4).inv(batch)
    assert torch.equal(again["row"], out["row"])  # the same seed draws the same states
    other = DisagreementFilter(agreeing=0.2, seed=5).inv(batch)
    assert set(other["row"].tolist()) != set(out["row"].tolist())
    copy = pickle.loads(pickle.dumps(keep))  # what a collector worker receives
    assert copy.agreeing == 0.2 and copy._generator is None
    assert DisagreementFilter(agreeing=1.0).inv(batch).shape[0] == 4000
    with pytest.raises(ValueError, match="agreeing=-0.1"):
        DisagreementFilter(agreeing=-0.1)


def test_keep_all_keeps_all_and_entropy_filter_keeps_rows_above_threshold():
    batch = known_batch()
    keep_all = KeepAll()
    assert torch.equal(keep_all.inv(batch)["pixels"], batch["pixels"])
    assert keep_all.states_seen == keep_all.states_kept == 8
    entropy = EntropyFilter(threshold=0.9)
    out = entropy.inv(batch)
    assert torch.equal(out["pixels"], batch["pixels"][1::2])
    assert (out["entropy"] > 0.9).all() and entropy.states_kept == 4
    batch.del_("entropy")
    assert EntropyFilter(threshold=0.9).inv(batch).batch_size == (4,)


def test_filters_let_a_batch_without_their_key_through_and_drop_empty_results():
    fake = states(3)  # like the collectors' start-up batch: no learner outputs
    with pytest.warns(UserWarning, match="unfiltered"):
        assert DisagreementFilter().inv(fake).batch_size == (3,)
    with pytest.raises(KeyError, match="learner_action"):
        DisagreementFilter(strict=True).inv(fake)
    agree = known_batch()[[0, 2]]
    keep = DisagreementFilter()
    assert keep.inv(agree) is None and keep.states_seen == 2 and keep.states_kept == 0
    assert keep.forward(agree) is agree  # the read path is the identity


def test_make_parts_pairs_schedules_with_filters_by_part_name():
    schedule, keep = make_parts("alpha-decay", "disagreement")
    assert isinstance(schedule, MinDaggerSchedule) and isinstance(keep, DisagreementFilter)
    assert isinstance(make_parts("expert", "all")[0], ExpertSchedule)
    assert isinstance(make_parts("beta-decay", "all")[1], KeepAll)
    schedule, entropy = make_parts("entropy-gate", "entropy", threshold=1.1)
    assert entropy.threshold == schedule.threshold == 1.1
    with pytest.raises(ValueError, match="write filter 'some' is unknown"):
        make_parts("learner", "some")


def test_every_algorithm_row_names_parts_that_exist():
    from pipeline.config.algorithms import ALGORITHMS
    from pipeline.config.resolve import make_config
    from pipeline.build.parts import schedule_and_filter

    for name, row in ALGORITHMS.items():
        if row.family == "imitation":
            schedule, write_filter = schedule_and_filter(make_config(name))
            assert schedule.name == row.schedule, name


def test_a_tensordict_module_learner_such_as_the_seed000_policy_works():
    from losses import make_seed000_policy

    learner = make_seed000_policy(in_hw=(30, 40))
    g = torch.Generator().manual_seed(0)
    data = TensorDict(pixels=torch.randint(0, 256, (5, 30, 40, 3), generator=g, dtype=torch.uint8),
                      expert_action=torch.randint(0, 4, (5,), generator=g), batch_size=[5])
    out = MixturePolicy(learner, DaggerSchedule(beta0=0.0))(data)
    learner.eval()
    with torch.no_grad():
        expected = learner(data.select("pixels").clone())["logits"]
    assert torch.allclose(out["logits"], expected, atol=1e-6)
    assert torch.equal(out["action"], expected.argmax(-1))


class AlternatingTurns(nn.Module):
    """Bright view -> prefers left, dark view -> prefers right; forward second, reverse last."""

    def forward(self, pixels):
        bright = (pixels.float().mean((1, 2, 3)) > 127).float()
        return torch.stack([torch.ones_like(bright), -torch.ones_like(bright),
                            2 * bright, 2 * (1 - bright)], -1)


def test_no_reversal_breaks_the_two_step_left_right_cycle():
    views = [torch.full((1, 4, 4, 3), 255 if k % 2 == 0 else 0, dtype=torch.uint8)
             for k in range(6)]

    def drive(no_reversal, restart_at=None):
        policy = MixturePolicy(AlternatingTurns(), DaggerSchedule(beta0=0.0),
                               no_reversal=no_reversal)
        actions = []
        for k, pixels in enumerate(views):
            step = TensorDict(pixels=pixels, expert_action=torch.zeros(1, dtype=torch.int64),
                              is_init=torch.tensor([k in (0, restart_at)]), batch_size=[1])
            actions.append(int(policy(step)["action"]))
        return actions

    assert drive(False) == [2, 3, 2, 3, 2, 3]          # left, right, left, right: stuck
    assert drive(True) == [2, 0, 2, 0, 2, 0]           # the reversal becomes forward
    assert drive(True, restart_at=3) == [2, 0, 2, 3, 0, 3]  # a new run forgets the last turn


def test_forbid_turn_reversal_masks_only_the_opposite_turn():
    from collectors.policy import forbid_turn_reversal
    masked = forbid_turn_reversal(torch.zeros(5, 4), torch.tensor([-1, 0, 1, 2, 3]))
    assert torch.isinf(masked).tolist() == [[False] * 4, [False] * 4, [False] * 4,
                                            [False, False, False, True],
                                            [False, False, True, False]]


def test_epsilon_takes_seeded_uniform_actions_on_that_share_of_the_learners_steps():
    data = states(4000)

    def act(epsilon, seed=0, **kw):
        torch.manual_seed(seed)  # an evaluation seeds torch's generator per episode
        return MixturePolicy(PixelMeanNet(), DaggerSchedule(beta0=0.0), epsilon=epsilon,
                             **kw)(data.clone())

    greedy = act(0.0)
    assert torch.equal(greedy["action"], greedy["learner_action"])
    off = act(0.2)
    assert torch.equal(off["learner_action"], greedy["learner_action"])  # still the argmax
    share = (off["action"] != off["learner_action"]).float().mean()
    assert 0.12 < share < 0.18  # 0.2 x 3/4 of the random draws differ from the argmax
    assert torch.equal(act(0.2)["action"], off["action"])  # the same seed, the same draws
    assert not torch.equal(act(0.2, seed=1)["action"], off["action"])
    every = act(1.0)["action"]
    assert torch.bincount(every, minlength=4).min() > 800  # uniform over the 4 actions
    expert = MixturePolicy(PixelMeanNet(), ExpertSchedule(), epsilon=1.0)(data.clone())
    assert torch.equal(expert["action"], expert["expert_action"])  # pi_t's steps are its own
    with pytest.raises(ValueError, match="epsilon"):
        MixturePolicy(PixelMeanNet(), epsilon=1.5)


def test_epsilon_draws_respect_the_no_reversal_rule():
    views = [torch.full((1, 4, 4, 3), 255 if k % 2 == 0 else 0, dtype=torch.uint8)
             for k in range(400)]
    torch.manual_seed(0)
    policy = MixturePolicy(AlternatingTurns(), DaggerSchedule(beta0=0.0), no_reversal=True,
                           epsilon=1.0)
    actions = [int(policy(TensorDict(pixels=p, expert_action=torch.zeros(1, dtype=torch.int64),
                                     is_init=torch.tensor([k == 0]), batch_size=[1]))["action"])
               for k, p in enumerate(views)]
    pairs = set(zip(actions, actions[1:]))
    assert (2, 3) not in pairs and (3, 2) not in pairs and len(set(actions)) == 4
