"""Wall and floor texture pools: labmaze's styles plus generated MuJoCo builtin textures.

Each pool is split once, by position, into textures for training and textures held out:
every ``HELDOUT_EVERY``-th texture of a pool (labmaze styles and generated ones alike) is
never drawn by ``textures='random'`` and is what ``textures='heldout'`` draws, so a network
can be evaluated on wall and floor textures it has never seen. A world compiles only the
textures of its own split, so the other split is not even in its model.

Lava and water are floor tiles, told apart from the floor by their colour alone. A floor
texture whose mean colour lies within ``HAZARD_DISTANCE`` of a hazard's colour would hide the
hazard (the view is 24x64 pixels), so the floor pool leaves those out, on both sides of the
split; the split is made before they are left out, so the other textures keep their side.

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
#: RGB (in [0, 1]) of the floor tiles that kill: envs.world draws them in these colours.
HAZARD_RGB = {"lava": (1.0, 0.35, 0.05), "water": (0.1, 0.3, 0.85)}
#: A floor texture whose mean RGB lies closer than this (Euclidean, channels in [0, 1]) to a
#: hazard's colour is not in the floor pool.
HAZARD_DISTANCE = 0.35
#: Generated textures in strong colours (saturation 0.4-1) that only training draws, per kind.
#: Labmaze's own textures hold saturated colours the generated ones (0.2-0.7) never reach.
WIDE_COLOURS = 24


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


def _generated(kind: str, count: int, seed: int, saturation=(0.2, 0.7),
               prefix: str = "gen") -> list[TextureSpec]:
    """Checker and gradient textures in random non-red colours (fixed by ``seed``)."""
    rng = np.random.default_rng(seed)
    specs = []
    for i in range(count):
        hue = rng.uniform(0.08, 0.92)  # red sits at hue 0 / 1
        sat, val = rng.uniform(*saturation), rng.uniform(0.35, 0.9)
        rgb1 = colorsys.hsv_to_rgb(hue, sat, val)
        rgb2 = colorsys.hsv_to_rgb(hue, sat * 0.6, val * rng.uniform(0.55, 0.85))
        builtin = ("checker", "gradient")[i % 2]
        specs.append(TextureSpec(f"{kind}_{prefix}_{i:02d}", builtin=builtin,
                                 rgb1=tuple(round(v, 3) for v in rgb1),
                                 rgb2=tuple(round(v, 3) for v in rgb2)))
    return specs


#: The fixed ("static") textures: a grey stone-like wall, a sandy floor.
STATIC_WALL = TextureSpec("wall_static", builtin="checker", rgb1=(0.55, 0.55, 0.58),
                          rgb2=(0.42, 0.42, 0.45))
STATIC_FLOOR = TextureSpec("floor_static", builtin="checker", rgb1=(0.62, 0.56, 0.42),
                           rgb2=(0.52, 0.47, 0.35))


def mean_rgb(spec: TextureSpec) -> np.ndarray:
    """Mean colour of ``spec`` as RGB in [0, 1]: of its image, or of a builtin's two colours."""
    if spec.path:
        image = cv2.imdecode(np.frombuffer(_reduced_png(spec.path), np.uint8), cv2.IMREAD_COLOR)
        return image[..., ::-1].reshape(-1, 3).mean(0) / 255.0
    return (np.asarray(spec.rgb1) + np.asarray(spec.rgb2)) / 2


def hides_hazard(spec: TextureSpec) -> str:
    """The hazard (``'lava'``, ``'water'``) a floor of ``spec`` would look like, or ``''``."""
    rgb = mean_rgb(spec)
    for name, colour in HAZARD_RGB.items():
        if np.linalg.norm(rgb - np.asarray(colour)) < HAZARD_DISTANCE:
            return name
    return ""


@functools.lru_cache(maxsize=None)
def _candidates(kind: str) -> tuple[TextureSpec, ...]:
    if kind not in ("wall", "floor"):
        raise ValueError(f"texture kind {kind!r} is unknown; use 'wall' or 'floor'")
    return tuple(_labmaze(kind) + _generated(kind, 14, seed=7 if kind == "wall" else 11))


@functools.lru_cache(maxsize=None)
def _training_only(kind: str) -> tuple[TextureSpec, ...]:
    """The strong-colour textures (``WIDE_COLOURS`` per kind) only the training split holds."""
    wide = _generated(kind, WIDE_COLOURS, seed=23 if kind == "wall" else 29,
                      saturation=(0.4, 1.0), prefix="wide")
    return tuple(spec for spec in wide if _drawable(kind, spec))


def _drawable(kind: str, spec: TextureSpec) -> bool:
    return kind == "wall" or not hides_hazard(spec)


def pool(kind: str) -> tuple[TextureSpec, ...]:
    """The random-texture pool for ``kind`` ('wall' or 'floor'): every texture of both splits
    (the floors the colour of lava or water left out)."""
    return split(kind, "random") + split(kind, "heldout")


@functools.lru_cache(maxsize=None)
def split(kind: str, part: str) -> tuple[TextureSpec, ...]:
    """The textures of ``pool(kind)`` that ``part`` ('random': training, 'heldout') draws from;
    the two parts are disjoint and together make the pool. The split is by position among
    labmaze's and the generated textures, made before the hazard-coloured floors are left out;
    the strong-colour textures (``WIDE_COLOURS``) are then added to the training part only."""
    if part not in ("random", "heldout"):
        raise ValueError(f"texture split {part!r} is unknown; use 'random' or 'heldout'")
    candidates = _candidates(kind)
    held = [(i + 1) % HELDOUT_EVERY == 0 for i in range(len(candidates))]
    chosen = tuple(spec for spec, out in zip(candidates, held)
                   if out == (part == "heldout") and _drawable(kind, spec))
    return chosen + (_training_only(kind) if part == "random" else ())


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
