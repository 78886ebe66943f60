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
    assert len(held) >= 9 and len(train) >= 29
    for part in (train, held):  # labmaze images and generated builtins on both sides
        assert any(s.path for s in part) and any(s.builtin for s in part)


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
    from pipeline import parts
    from pipeline.config import make_config
    from pipeline.harness import evaluation_spec

    cfg = make_config("mindagger", {"textures": "random"})
    assert parts.world_factory(cfg).textures == "random"
    assert evaluation_spec(cfg).env_factory.textures == "heldout"
    seen = make_config("mindagger", {"textures": "random", "world.test_textures": "random"})
    assert evaluation_spec(seen).env_factory.textures == "random"
    static = make_config("mindagger", {})
    assert evaluation_spec(static).env_factory.textures == "static"
