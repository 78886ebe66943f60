"""Batch augmentation: the mirror and its world symmetry, the random shift."""

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from envs.actions import ACTION_NAMES
from envs.experts import TURN_THRESHOLD, CellPolicy
from envs.layout import parse_layout
from envs.maze import Maze
from envs.world import Capacity
from pipeline.build.augment import MIRRORED_ACTION, mirror_half, random_shift

COURSE = parse_layout("**********\n*S..*.~..*\n*...=.~..*\n*...*.=.G*\n*...*.~..*\n**********")


def mirrored(layout):
    cols = layout.shape[1]
    return parse_layout([row[::-1] for row in layout.rows], name="mirror",
                        demo=[(r, cols - 1 - c) for r, c in layout.demo])


def test_mirror_half_flips_views_and_swaps_turns():
    gen = torch.Generator().manual_seed(0)
    pixels = torch.randint(0, 256, (256, 6, 8, 3), dtype=torch.uint8, generator=gen)
    labels = torch.randint(0, 4, (256,), generator=gen)
    batch = TensorDict({"pixels": pixels.clone(), "expert_action": labels.clone()}, [256])
    mirror_half(batch, torch.Generator().manual_seed(1))
    flipped = (batch["pixels"] != pixels).flatten(1).any(1)
    assert 80 < int(flipped.sum()) < 176  # about half
    assert torch.equal(batch["pixels"][flipped], pixels[flipped].flip(2))
    # the mirror image of each action, by name: forward and reverse stay, the turns swap
    index = ACTION_NAMES.index
    image = {index("forward"): index("forward"), index("reverse"): index("reverse"),
             index("turn left"): index("turn right"), index("turn right"): index("turn left")}
    assert set(labels[flipped].tolist()) == set(image)  # every action mirrored at least once
    expected = torch.tensor([image[a] for a in labels[flipped].tolist()])
    assert torch.equal(batch["expert_action"][flipped], expected)
    assert torch.equal(MIRRORED_ACTION, torch.tensor([image[a] for a in range(len(image))]))
    assert torch.equal(batch["pixels"][~flipped], pixels[~flipped])
    assert torch.equal(batch["expert_action"][~flipped], labels[~flipped])


def reference_shift(view, dy, dx):
    """``view`` (H, W, C) shifted by (dy, dx) with the border repeated, the slow way."""
    h, w = view.shape[:2]
    rows = [min(max(r + dy, 0), h - 1) for r in range(h)]
    cols = [min(max(c + dx, 0), w - 1) for c in range(w)]
    return view[rows][:, cols]


def random_batch(low: int, high: int, size: int = 64):
    """(pixels, labels, a batch holding copies of both): seeded uint8 views 6x8 in [low, high)."""
    gen = torch.Generator().manual_seed(0)
    pixels = torch.randint(low, high, (size, 6, 8, 3), dtype=torch.uint8, generator=gen)
    labels = torch.randint(0, 4, (size,), generator=gen)
    batch = TensorDict({"pixels": pixels.clone(), "expert_action": labels.clone()}, [size])
    return pixels, labels, batch


def test_random_shift_moves_each_view_by_its_own_offset_and_keeps_labels():
    pixels, labels, batch = random_batch(0, 256)
    random_shift(batch, 2, torch.Generator().manual_seed(1))
    offsets = []
    for view, out in zip(pixels, batch["pixels"]):
        found = [(dy, dx) for dy in range(-2, 3) for dx in range(-2, 3)
                 if torch.equal(reference_shift(view, dy, dx), out)]
        assert found, "a view is not a shift of at most 2 pixels of its input"
        offsets.append(found[0])
    assert len(set(offsets)) > 10  # offsets differ across the batch
    assert torch.equal(batch["expert_action"], labels)
    untouched = TensorDict({"pixels": pixels.clone()}, [64])
    assert torch.equal(random_shift(untouched, 0)["pixels"], pixels)


def test_mirror_half_rejects_channels_first_pixels():
    batch = TensorDict({"pixels": torch.zeros(2, 3, 6, 8, dtype=torch.uint8),
                        "expert_action": torch.zeros(2, dtype=torch.int64)}, [2])
    with pytest.raises(ValueError, match="channels-last"):
        mirror_half(batch)


def test_pi_t_turns_the_other_way_in_the_mirrored_maze():
    width = COURSE.shape[1]
    policy, mirror = CellPolicy(COURSE), CellPolicy(mirrored(COURSE))
    rng = np.random.default_rng(0)
    walk = COURSE.walkable()
    same = total = 0
    for _ in range(400):
        x, y, heading = rng.uniform(1, width - 1), rng.uniform(1, 5), rng.uniform(-math.pi, math.pi)
        r, c = COURSE.shape[0] - 1 - int(y), int(x)
        target = policy._target_xy[policy.target_cell((x, y))]
        error = math.remainder(math.atan2(target[1] - y, target[0] - x) - heading, math.tau)
        if not walk[r, c] or abs(abs(error) - TURN_THRESHOLD) < 1e-3:
            continue  # on a wall, or exactly on the turn threshold
        total += 1
        same += int(MIRRORED_ACTION[policy((x, y), heading)]) == mirror((width - x, y),
                                                                        math.pi - heading)
    assert total > 100 and same / total > 0.95


def test_a_mirrored_view_shows_the_mirrored_maze():
    maze = Maze(Capacity.for_layouts([COURSE]), "static", (24, 32))
    width = COURSE.shape[1]
    views = []
    for layout, x, heading in ((COURSE, 1.5, 0.3), (mirrored(COURSE), width - 1.5, math.pi - 0.3)):
        maze.load(layout)
        maze.place_agent((x, 3.5), heading)
        views.append(maze.render(depth=True)[1])
    depth, mirror_depth = views
    assert np.abs(depth[:, ::-1] - mirror_depth).mean() < 0.05 * depth.mean()
    assert np.abs(depth - mirror_depth).mean() > 0.1 * depth.mean()


def test_colour_jitter_changes_each_view_by_its_own_bounded_factors():
    from pipeline.build.augment import colour_jitter

    pixels, labels, batch = random_batch(40, 200)
    colour_jitter(batch, 0.3, torch.Generator().manual_seed(1))
    out = batch["pixels"]
    assert out.dtype == torch.uint8 and torch.equal(batch["expert_action"], labels)
    ratio = out.float().mean(dim=(1, 2, 3)) / pixels.float().mean(dim=(1, 2, 3))
    # brightness x mean channel gain: within (0.7 * 0.85, 1.3 * 1.15) and different per view
    assert ((ratio > 0.59) & (ratio < 1.5)).all() and ratio.std() > 0.05
    untouched = TensorDict({"pixels": pixels.clone()}, [64])
    assert torch.equal(colour_jitter(untouched, 0.0)["pixels"], pixels)
    red = torch.zeros(1, 4, 4, 3, dtype=torch.uint8)
    red[..., 0] = 200
    jittered = colour_jitter(TensorDict({"pixels": red}, [1]), 0.4,
                             torch.Generator().manual_seed(2))["pixels"].float()
    assert (jittered[..., 0] > 2 * jittered[..., 1:].max()).all()  # red stays red


def flipped_rows(layout):
    rows = layout.shape[0]
    return parse_layout(list(reversed(layout.rows)), name="upside-down",
                        demo=[(rows - 1 - r, c) for r, c in layout.demo])


def test_mirror_half_mirrors_the_compass_with_the_view():
    gen = torch.Generator().manual_seed(0)
    heading = torch.rand(256, 1, generator=gen) * 2 * math.pi - math.pi
    compass = torch.cat([heading.cos(), heading.sin()], -1)
    pixels = torch.randint(0, 256, (256, 6, 8, 3), dtype=torch.uint8, generator=gen)
    batch = TensorDict({"pixels": pixels.clone(), "compass": compass.clone(),
                        "expert_action": torch.zeros(256, dtype=torch.int64)}, [256])
    mirror_half(batch, torch.Generator().manual_seed(1))
    flipped = (batch["pixels"] != pixels).flatten(1).any(1)
    assert 80 < int(flipped.sum()) < 176
    mirrored_heading = -heading[flipped]  # the world reflected about the east-west axis
    assert torch.allclose(batch["compass"][flipped],
                          torch.cat([mirrored_heading.cos(), mirrored_heading.sin()], -1))
    assert torch.equal(batch["compass"][~flipped], compass[~flipped])


def test_the_compass_mirror_is_the_maze_reflected_north_south():
    """A left-right flipped view with the heading negated is the view and pi_t's mirrored label
    in the course turned upside down: the goal still lies east, so the compass stays true."""
    upside = flipped_rows(COURSE)
    height = COURSE.shape[0]
    policy, mirror = CellPolicy(COURSE), CellPolicy(upside)
    rng = np.random.default_rng(0)
    same = total = 0
    for _ in range(400):
        x, y, heading = rng.uniform(1, COURSE.shape[1] - 1), rng.uniform(1, 5), rng.uniform(-3, 3)
        target = policy._target_xy[policy.target_cell((x, y))]
        error = math.remainder(math.atan2(target[1] - y, target[0] - x) - heading, math.tau)
        if not COURSE.walkable()[height - 1 - int(y), int(x)] or abs(abs(error) - TURN_THRESHOLD) < 1e-3:
            continue
        total += 1
        same += int(MIRRORED_ACTION[policy((x, y), heading)]) == mirror((x, height - y), -heading)
    assert total > 100 and same / total > 0.95
    maze = Maze(Capacity.for_layouts([COURSE]), "static", (24, 32))
    views = []
    for layout, y, heading in ((COURSE, 3.5, 0.3), (upside, height - 3.5, -0.3)):
        maze.load(layout)
        maze.place_agent((1.5, y), heading)
        views.append(maze.render(depth=True)[1])
    assert np.abs(views[0][:, ::-1] - views[1]).mean() < 0.05 * views[0].mean()
