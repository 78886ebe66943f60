"""Wall and floor texture pools: labmaze's styles plus generated MuJoCo builtin textures.

Each pool is split once, by position, into textures for training and textures held out:
every ``HELDOUT_EVERY``-th texture of a pool (labmaze styles and generated ones alike) is
never drawn by ``textures='random'`` and is what ``textures='heldout'`` draws, so a network
can be evaluated on wall and floor textures it has never seen. A world compiles only the
textures of its own split, so the other split is not even in its model.

Every texture of a pool is compiled into the model once; choosing a texture for an episode is
then a change of a material's texture id (no recompile, no re-upload). Textures whose names
say red are left out of the pools so that the red goal block stays the only red thing.
"""

from __future__ import annotations

import colorsys
import functools
from dataclasses import dataclass

import cv2
import numpy as np
from labmaze import assets as labmaze_assets

STYLES = ("style_01", "style_02", "style_03", "style_04", "style_05")
#: Side, in pixels, labmaze's 1024x1024 textures are reduced to (the egocentric view is small).
TEXTURE_SIZE = 128
_EXCLUDED = ("red", "cerise")
#: Every this-many-th texture of a pool (1-based: the 4th, 8th, ...) is held out from training.
HELDOUT_EVERY = 4
#: Texture modes of a world: fixed textures, the training split, the held-out split.
MODES = ("static", "random", "heldout")


@dataclass(frozen=True)
class TextureSpec:
    """One 2-D texture: a labmaze file (``path``) or a MuJoCo builtin (``builtin`` + colours)."""

    name: str
    path: str = ""
    builtin: str = ""
    rgb1: tuple[float, float, float] = (0.5, 0.5, 0.5)
    rgb2: tuple[float, float, float] = (0.5, 0.5, 0.5)


@functools.lru_cache(maxsize=None)
def _reduced_png(path: str) -> bytes:
    image = cv2.imread(path, cv2.IMREAD_REDUCED_COLOR_4)  # decoded at 1/4 size: 256x256
    if image is None:
        raise FileNotFoundError(f"texture {path!r} could not be read; reinstall labmaze")
    image = cv2.resize(image, (TEXTURE_SIZE, TEXTURE_SIZE), interpolation=cv2.INTER_AREA)
    ok, encoded = cv2.imencode(".png", image)
    assert ok
    return encoded.tobytes()


def _labmaze(kind: str) -> list[TextureSpec]:
    getter = {"wall": labmaze_assets.get_wall_texture_paths,
              "floor": labmaze_assets.get_floor_texture_paths}[kind]
    specs = []
    for style in STYLES:
        for name, path in sorted(getter(style).items()):
            if not any(word in name for word in _EXCLUDED):
                specs.append(TextureSpec(f"{kind}_{style}_{name}", path=path))
    return specs


def _generated(kind: str, count: int, seed: int) -> list[TextureSpec]:
    """Checker and gradient textures in random non-red colours (fixed by ``seed``)."""
    rng = np.random.default_rng(seed)
    specs = []
    for i in range(count):
        hue = rng.uniform(0.08, 0.92)  # red sits at hue 0 / 1
        sat, val = rng.uniform(0.2, 0.7), rng.uniform(0.35, 0.9)
        rgb1 = colorsys.hsv_to_rgb(hue, sat, val)
        rgb2 = colorsys.hsv_to_rgb(hue, sat * 0.6, val * rng.uniform(0.55, 0.85))
        builtin = ("checker", "gradient")[i % 2]
        specs.append(TextureSpec(f"{kind}_gen_{i:02d}", builtin=builtin,
                                 rgb1=tuple(round(v, 3) for v in rgb1),
                                 rgb2=tuple(round(v, 3) for v in rgb2)))
    return specs


#: The fixed ("static") textures: a grey stone-like wall, a sandy floor.
STATIC_WALL = TextureSpec("wall_static", builtin="checker", rgb1=(0.55, 0.55, 0.58),
                          rgb2=(0.42, 0.42, 0.45))
STATIC_FLOOR = TextureSpec("floor_static", builtin="checker", rgb1=(0.62, 0.56, 0.42),
                           rgb2=(0.52, 0.47, 0.35))


@functools.lru_cache(maxsize=None)
def pool(kind: str) -> tuple[TextureSpec, ...]:
    """The random-texture pool for ``kind`` ('wall' or 'floor'): at least 30 textures."""
    if kind not in ("wall", "floor"):
        raise ValueError(f"texture kind {kind!r} is unknown; use 'wall' or 'floor'")
    return tuple(_labmaze(kind) + _generated(kind, 14, seed=7 if kind == "wall" else 11))


def split(kind: str, part: str) -> tuple[TextureSpec, ...]:
    """The textures of ``pool(kind)`` that ``part`` ('random': training, 'heldout') draws from;
    the two parts are disjoint and together make the pool."""
    if part not in ("random", "heldout"):
        raise ValueError(f"texture split {part!r} is unknown; use 'random' or 'heldout'")
    held = [(i + 1) % HELDOUT_EVERY == 0 for i in range(len(pool(kind)))]
    return tuple(spec for spec, out in zip(pool(kind), held) if out == (part == "heldout"))


def for_mode(mode: str) -> tuple[tuple[TextureSpec, ...], tuple[TextureSpec, ...]]:
    """(wall textures, floor textures) a world of texture mode ``mode`` draws from."""
    if mode not in MODES:
        raise ValueError(f"textures={mode!r} is unknown; use one of {', '.join(MODES)}")
    if mode == "static":
        return (STATIC_WALL,), (STATIC_FLOOR,)
    return split("wall", mode), split("floor", mode)


def add_texture(asset, spec: TextureSpec):
    """Add ``spec`` to an MJCF ``<asset>`` element and return the texture element."""
    from dm_control import mjcf  # imported late: envs.gl must choose the backend first

    if spec.path:
        return asset.add("texture", name=spec.name, type="2d",
                         file=mjcf.Asset(_reduced_png(spec.path), ".png"))
    return asset.add("texture", name=spec.name, type="2d", builtin=spec.builtin, width=64,
                     height=64, rgb1=spec.rgb1, rgb2=spec.rgb2)
