"""The texture pools and their split: textures held out for evaluation are never drawn in
training (by the world itself, and by a pipeline run on random textures)."""

import pytest

from envs import textures
from envs.core import NavConfig, NavTask
from envs.maze import _RGB_ROLE

CORRIDOR = "*******\n*S...G*\n*.....*\n*******"


def drawn_textures(mode: str, episodes: int) -> tuple[set, set, set]:
    """(wall names drawn, floor names drawn, every texture name compiled into the model)."""
    world = NavTask(NavConfig(layouts=(CORRIDOR,), textures=mode, depth=False,
                              image_size=(8, 8)), seed=3)
    model = world.maze.physics.model
    name = lambda tex_id: model.id2name(int(tex_id), "texture")
    walls, floors = set(), set()
    for _ in range(episodes):
        world.reset()
        walls.add(name(model.mat_texid[world.maze._mat["wall"], _RGB_ROLE]))
        floors.add(name(model.mat_texid[world.maze._mat["floor"], _RGB_ROLE]))
    compiled = {name(i) for i in range(model.ntex)}
    return walls, floors, compiled


@pytest.mark.parametrize("kind", ["wall", "floor"])
def test_split_is_a_partition_of_the_pool_with_both_sources_in_each_part(kind):
    train, held = textures.split(kind, "random"), textures.split(kind, "heldout")
    names = lambda specs: {s.name for s in specs}
    assert names(train).isdisjoint(names(held))
    assert names(train) | names(held) == names(textures.pool(kind))
    assert len(held) >= 8 and len(train) >= 24
    for part in (train, held):  # labmaze images and generated builtins on both sides
        assert any(s.path for s in part) and any(s.builtin for s in part)


def test_no_floor_of_either_split_has_the_colour_of_lava_or_water():
    """The hazards are floor tiles told apart by colour: a floor of their colour would hide
    them. The rule leaves out labmaze's blue and orange floors, and only floors."""
    import numpy as np

    from envs.world import _TILE_COLOURS

    for name, rgb in textures.HAZARD_RGB.items():  # the rule measures the colours drawn
        assert _TILE_COLOURS[name][:3] == rgb
    floors = textures.split("floor", "random") + textures.split("floor", "heldout")
    for spec in floors:
        for rgb in textures.HAZARD_RGB.values():
            assert np.linalg.norm(textures.mean_rgb(spec) - rgb) >= textures.HAZARD_DISTANCE
    left_out = {s.name for s in textures._candidates("floor")} - {s.name for s in floors}
    assert {"floor_style_05_blue", "floor_style_03_orange"} <= left_out
    assert all(textures.hides_hazard(s) for s in textures._candidates("floor")
               if s.name in left_out)
    walls = {s.name for s in textures.pool("wall")}
    assert {s.name for s in textures._candidates("wall")} <= walls  # no wall left out


def test_leaving_hazard_floors_out_keeps_every_other_texture_on_its_side_of_the_split():
    candidates = textures._candidates("floor")
    held = {s.name for s in textures.split("floor", "heldout")}
    for i, spec in enumerate(candidates):
        if not textures.hides_hazard(spec):
            assert (spec.name in held) == ((i + 1) % textures.HELDOUT_EVERY == 0)


def test_training_also_draws_strong_colours_that_the_heldout_split_never_holds():
    """The generated textures of both splits are pastel (saturation <= 0.7); training also
    draws WIDE_COLOURS strong ones per kind, and the held-out split stays as it was."""
    import colorsys

    for kind in ("wall", "floor"):
        train, held = textures.split(kind, "random"), textures.split(kind, "heldout")
        wide = [s for s in train if "_wide_" in s.name]
        assert len(wide) >= textures.WIDE_COLOURS - 2 and not any("_wide_" in s.name for s in held)
        assert max(colorsys.rgb_to_hsv(*s.rgb1)[1] for s in wide) > 0.9
        assert max(colorsys.rgb_to_hsv(*s.rgb1)[1] for s in train
                   if s.builtin and s not in wide) <= 0.7
        assert len({s.name for s in train}) == len(train)


def test_heldout_textures_are_never_drawn_in_training():
    held = {s.name for kind in ("wall", "floor") for s in textures.split(kind, "heldout")}
    walls, floors, compiled = drawn_textures("random", episodes=300)
    assert not (walls | floors) & held
    assert not compiled & held  # not even compiled into a training world
    # ... and the training draws do cover their split: 300 episodes hit nearly all of it
    assert len(walls) >= 0.9 * len(textures.split("wall", "random"))
    assert len(floors) >= 0.9 * len(textures.split("floor", "random"))


def test_heldout_worlds_draw_only_heldout_textures():
    walls, floors, _ = drawn_textures("heldout", episodes=120)
    assert walls <= {s.name for s in textures.split("wall", "heldout")} and len(walls) > 3
    assert floors <= {s.name for s in textures.split("floor", "heldout")} and len(floors) > 3


def test_unknown_texture_mode_names_the_choices():
    with pytest.raises(ValueError, match="static, random, heldout"):
        textures.for_mode("mixed")
    with pytest.raises(ValueError, match="textures='mixed'"):
        NavConfig(textures="mixed")


def test_a_random_texture_run_trains_on_one_split_and_is_evaluated_on_the_other():
    from pipeline.build import parts
    from pipeline.config.resolve import make_config
    from pipeline.eval.spec import evaluation_spec

    cfg = make_config("mindagger", {"textures": "random"})
    assert parts.world_factory(cfg).textures == "random"
    assert evaluation_spec(cfg).env_factory.textures == "heldout"
    seen = make_config("mindagger", {"textures": "random", "world.test_textures": "random"})
    assert evaluation_spec(seen).env_factory.textures == "random"
    static = make_config("mindagger", {})
    assert evaluation_spec(static).env_factory.textures == "static"
