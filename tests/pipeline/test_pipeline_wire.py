"""Seed 002's parts on the harness: blur kernels, feature noise, FENet, the observation
transform, the buzz-wire options, the robustness conditions and a wire-dqn-ef run's FENet."""

import math

import numpy as np
import pytest
import torch

import envs
from envs.buzzwire.features import FEATURE_SIZES
from envs.buzzwire.noise import (PROFILE, blur, gaussian_kernel, motion_kernel,
                                 perturb_features, scaled_size)
from losses import WireObservation
from losses.networks import FENet
from pipeline.config.resolve import make_config
from pipeline.config.errors import ConfigError
from pipeline.worlds.buzzwire.fenet import accuracy, render_examples


def test_gaussian_kernels_are_odd_square_centred_and_normalised():
    for size in (21, 31, 41):
        k = gaussian_kernel(size)
        assert k.shape == (size, size) and math.isclose(k.sum(), 1.0, rel_tol=1e-6)
        centre = size // 2
        assert k.argmax() == centre * size + centre
        np.testing.assert_allclose(k, k.T) and np.testing.assert_allclose(k, k[::-1, ::-1])
    assert gaussian_kernel(41)[20, 20] < gaussian_kernel(21)[10, 10]  # wider: more blur
    with pytest.raises(ValueError, match="odd"):
        gaussian_kernel(20)


@pytest.mark.parametrize("angle,step", [(0.0, (0, -1)), (math.pi / 2, (1, 0)),
                                        (math.pi, (0, 1)), (math.pi / 4, (1, -1))])
def test_motion_kernels_smear_backwards_along_the_heading(angle, step):
    """Angle 0 is image right: the kernel averages the pixels to the left (where the image
    content came from); 90 degrees is image up: the pixels below."""
    length = 5
    k = motion_kernel(length, angle)
    assert k.shape == (2 * length - 1, 2 * length - 1) and math.isclose(k.sum(), 1.0, rel_tol=1e-6)
    c = length - 1
    on = {(int(r), int(col)) for r, col in zip(*np.nonzero(k))}
    assert on == {(c + i * step[0], c + i * step[1]) for i in range(length)}


def test_blur_scales_seed_kernels_to_the_view_and_keeps_the_image_type():
    assert scaled_size(41, 64) == 10 and scaled_size(21, 256) == 21
    image = np.zeros((64, 64, 3), np.uint8)
    image[32, 32] = 255
    g = blur(image, gaussian=21)
    assert g.dtype == np.uint8 and g.shape == image.shape and g[32, 32, 0] < 255
    assert (g[:, :, 0] > 0).sum() > 9  # spread over the (scaled 5x5) kernel
    m = blur(image, motion=20, angle=0.0)  # 5 pixels along the row, towards the right
    assert m[32, 32:37, 0].min() > 0 and m[32, 28:32, 0].max() == 0 and m[31, 33, 0] == 0
    np.testing.assert_array_equal(blur(image), image)


def test_feature_noise_profile_keeps_one_hot_and_moves_at_its_rates():
    clean = np.zeros((20_000, 46), np.float32)
    starts = np.cumsum([0, *FEATURE_SIZES.values()])[:-1]
    middle = [s + n // 2 for s, n in zip(starts, FEATURE_SIZES.values())]
    clean[:, middle] = 1.0
    noisy = perturb_features(clean, np.random.default_rng(0))
    assert noisy.shape == clean.shape and (noisy.sum(-1) == 4).all()
    for (name, size), s, m in zip(FEATURE_SIZES.items(), starts, middle):
        moved = noisy[:, s:s + size].argmax(-1) - (m - s)
        near, far = PROFILE[name]
        neighbour = np.isin(moved, (-1, 1)).mean()
        expected = near + far * 2 / size
        assert abs(neighbour - expected) < 0.02, name
        assert abs((moved != 0).mean() - near - far * (size - 1) / size) < 0.02, name


def test_fenet_heads_are_one_hot_and_it_learns_labelled_views():
    torch.manual_seed(0)
    pixels, features = render_examples("wire-train", 128, (24, 24), seed=0)
    assert pixels.dtype == torch.uint8 and features.shape == (128, 46)
    assert (features.sum(-1) == 4).all()
    net = FENet((24, 24))
    predicted = net.predict(pixels[:8])
    assert predicted.shape == (8, 46) and (predicted.sum(-1) == 4).all()
    before = accuracy(net, pixels, features)
    optimiser = torch.optim.Adam(net.parameters(), lr=1e-3)
    for _ in range(40):
        loss, _ = net.loss(pixels, features)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    after = accuracy(net, pixels, features)
    assert sum(after.values()) > sum(before.values()) + 0.3, (before, after)


def test_wire_observation_estimates_blurs_and_repeats_its_noise_under_a_seed():
    env = envs.make_env(world="buzzwire", suite="wire-sine-50", image_size=(32, 32), seed=0)
    net = FENet((32, 32))
    estimated = env.append_transform(WireObservation(net, noise=False))
    td = estimated.reset()
    np.testing.assert_array_equal(td["features"], net.predict(td["pixels"]))
    noisy = envs.make_env(world="buzzwire", suite="wire-sine-50", image_size=(32, 32), seed=0,
                          wire=0).append_transform(WireObservation(noise=True, gaussian_blur=41))
    runs = []
    for _ in range(2):
        torch.manual_seed(5)
        runs.append(noisy.rollout(30, break_when_any_done=False, auto_reset=True))
    assert torch.equal(runs[0]["features"], runs[1]["features"])
    assert (runs[0]["features"].sum(-1) == 4).all()
    clean = envs.make_env(world="buzzwire", suite="wire-sine-50", image_size=(32, 32),
                          seed=0, wire=0).reset()
    assert not torch.equal(runs[0]["pixels"][0], clean["pixels"])  # blurred
    blind = envs.make_env(world="buzzwire", suite="wire-sine-50", pixels=False, seed=0)
    with pytest.raises(ValueError, match="pixels=True"):
        blind.append_transform(WireObservation(net)).reset()


def test_wire_options_are_checked_and_the_maze_options_refused():
    for overrides, words in [({"textures": "random"}, "applies to algo"),
                             ({"noise.gaussian_blur": "20"}, "odd kernel"),
                             ({"noise.motion_blur": "1"}, "at least 2"),
                             ({"buzzwire.features": "none"}, "acts on features"),
                             ({"world.test_suite": "wire-train"}, "fixed wires"),
                             ({"world.test_suite": "course-test"}, "no such wire suite"),
                             ({"buzzwire.fenet": "/no/such/fenet.pt"}, "no such file")]:
        with pytest.raises(ConfigError, match=words):
            make_config("wire-dqn-gt", overrides)
    with pytest.raises(ConfigError, match="acts on pixels"):
        make_config("wire-dqn-pixels", {"buzzwire.features": "truth"})
    # a bare leaf that two groups have goes to the one this algorithm has
    assert make_config("wire-dqn-gt", {"reward": "end_to_end"}).buzzwire.reward == "end_to_end"
    assert make_config("dqn", {"reward": "progress"}).world.reward == "progress"
    c = make_config("wire-dqn-ef")
    assert (c.loss.gamma, c.optim.batch_size, c.target_net.interval) == (0.4, 256, 100)
    assert (c.explore.eps_init, c.explore.eps_end) == (1.0, 1e-4)
    assert make_config("wire-dqn-pixels").optim.batch_size == 64


def test_robustness_conditions_per_preset_and_a_missing_fenet_named(tmp_path, capsys):
    from pipeline.studies.robustness import CONDITIONS, SUITES, evaluations
    from pipeline.runs.rundir import RunDir

    runs = {a: RunDir.create(make_config(a, {"runs_dir": str(tmp_path), "run_name": a})).path
            for a in ("wire-dqn-gt", "wire-dqn-ef", "wire-dqn-pixels")}
    ef = evaluations(runs["wire-dqn-ef"], layouts=3)
    assert [(s, c) for s, c, _ in ef] == [(s, c) for s in SUITES for c in CONDITIONS]
    assert all(o["buzzwire.features"] == "estimated" and o["eval.layouts"] == "3" for *_, o in ef)
    assert dict((c, o.get("noise.gaussian_blur")) for s, c, o in ef)["gauss 31"] == "31"
    pixels = evaluations(runs["wire-dqn-pixels"])
    assert {c for _, c, _ in pixels} == {"clean", *[c for c in CONDITIONS if " " in c]}
    assert all("buzzwire.features" not in o for *_, o in pixels)
    gt = evaluations(runs["wire-dqn-gt"], fenet=str(tmp_path / "f.pt"))
    assert all(o["buzzwire.fenet"] == str(tmp_path / "f.pt") for *_, o in gt)
    from pipeline.__main__ import main

    # a pi_GT run has no FENet of its own: the command says which file to give, before work
    assert main(["robustness", f"RUN={runs['wire-dqn-gt']}"]) == 2
    assert "trained without one); give buzzwire.fenet=" in capsys.readouterr().err
    assert main(["robustness", f"RUN={runs['wire-dqn-ef']}"]) == 2  # stopped before its FENet
    assert "resume it" in capsys.readouterr().err
    assert not (runs["wire-dqn-ef"] / "robustness.json").exists()


def test_pixel_dqn_starts_from_a_fenet_trunk_and_keeps_it_frozen(tmp_path):
    from pipeline.build import networks
    from pipeline.worlds.buzzwire.fenet import load_fenet, save_fenet

    fenet = FENet((32, 32))
    save_fenet(fenet, {"accuracy": {}}, tmp_path / "fenet.pt")
    config = make_config("wire-dqn-pixels", {"image_size": "32,32",
                                             "buzzwire.fenet": str(tmp_path / "fenet.pt")})
    network = networks.build_network(*networks.network_spec(config))
    networks.init_network(config, network)
    pixel_net = next(m for m in network.modules() if type(m).__name__ == "PixelQNet")
    for name, value in load_fenet(tmp_path / "fenet.pt").state_dict().items():
        if not name.startswith("heads."):
            assert torch.equal(pixel_net.fenet.state_dict()[name], value), name
    assert not any(p.requires_grad for p in pixel_net.fenet.parameters())
    assert all(p.requires_grad for p in pixel_net.head.parameters())
    td = envs.make_env(world="buzzwire", suite="wire-sine-50", image_size=(32, 32),
                       noop=False, seed=0).reset()
    assert network(td)["action_value"].shape == (26,)
    scratch = make_config("wire-dqn-pixels", {"image_size": "32,32", "buzzwire.fenet_trunk": "false"})
    free = networks.build_network(*networks.network_spec(scratch))
    networks.init_network(scratch, free)  # no FENet needed, nothing frozen
    assert all(p.requires_grad for p in free.parameters())


def test_fenet_cli_writes_into_the_run_folder_and_takes_its_old_spelling(tmp_path, capsys):
    from pipeline.worlds.buzzwire.fenet import load_fenet, main

    args = ["minutes=0.005", "images=16", "size=16"]
    assert main([f"RUN={tmp_path / 'a'}", *args]) == 0
    assert load_fenet(tmp_path / "a" / "fenet.pt").in_hw == (16, 16)
    assert (tmp_path / "a" / "fenet.json").is_file()
    assert main([f"OUT={tmp_path / 'b'}", *args]) == 0  # 0.1.0's spelling, with a note
    assert "note: argument OUT=<folder> is now RUN=<folder>" in capsys.readouterr().err
    assert (tmp_path / "b" / "fenet.pt").is_file()
    assert main(["minutes=1"]) == 2 and "RUN=<folder>" in capsys.readouterr().err
