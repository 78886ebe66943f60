"""The one place that chooses the off-screen OpenGL backend.

dm_control and MuJoCo read ``MUJOCO_GL`` when their rendering modules are first imported, so
:func:`select_backend` must run before that. Every module of ``envs`` that renders imports this
module first and calls :func:`select_backend` right away; worker processes inherit the choice
through the environment.

Rules: a ``MUJOCO_GL`` set by the user is honoured as it is; otherwise EGL is tried, then OSMesa.
Shadows and multisampling are turned off in the worlds themselves (they cost ~60x in software GL).
Mesa's llvmpipe rasterises in the rendering thread itself (``LP_NUM_THREADS=0``) unless the user
set ``LP_NUM_THREADS``: at our view sizes, handing each small frame to a rasteriser thread costs
more than it saves (48x64 view, one process: 270-295 env steps/s with one rasteriser thread,
400-435 with none, identical pixels), and that thread competes with the learner for a core.
"""

from __future__ import annotations

import ctypes.util
import os

_CANDIDATES = (("egl", ("EGL",)), ("osmesa", ("OSMesa",)))
FIX = ("install Mesa's EGL (apt-get install libegl1 libgl1-mesa-dri) or OSMesa (apt-get install "
       "libosmesa6) and/or set MUJOCO_GL=egl|osmesa")


def select_backend() -> str:
    """Return the backend in use, setting ``MUJOCO_GL``/``PYOPENGL_PLATFORM`` when unset."""
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if not chosen:
        for name, libraries in _CANDIDATES:
            if any(ctypes.util.find_library(lib) for lib in libraries):
                chosen = name
                break
        else:
            raise RuntimeError(f"No off-screen OpenGL library (EGL or OSMesa) was found: {FIX}.")
        os.environ["MUJOCO_GL"] = chosen
    libraries = dict(_CANDIDATES).get(chosen)
    if libraries and not any(ctypes.util.find_library(lib) for lib in libraries):
        raise RuntimeError(f"MUJOCO_GL={chosen} but its library ({'/'.join(libraries)}) is not "
                           f"installed: {FIX}.")
    if libraries:
        os.environ.setdefault("PYOPENGL_PLATFORM", chosen)
    os.environ.setdefault("LP_NUM_THREADS", "0")  # read when Mesa loads: before any context
    return chosen


def rendering_error(exc: BaseException) -> RuntimeError:
    """A one-line error for a failed GL context creation that names the fix."""
    backend = os.environ.get("MUJOCO_GL", "?")
    return RuntimeError(f"Off-screen rendering failed with MUJOCO_GL={backend} "
                        f"({type(exc).__name__}: {exc}); {FIX}.")
