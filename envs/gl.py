"""The one place that chooses the off-screen OpenGL backend and keeps it working after fork.

dm_control and MuJoCo read ``MUJOCO_GL`` when their rendering modules are first imported, so
:func:`select_backend` must run before that. Every module of ``envs`` that renders imports this
module first and calls :func:`select_backend` right away; worker processes inherit the choice
through the environment.

Rules: a ``MUJOCO_GL`` set by the user is honoured, in any case (``EGL`` is written back as
``egl``, the only spelling dm_control and MuJoCo accept); otherwise EGL is tried, then OSMesa.
Shadows and multisampling are turned off in the worlds themselves (they cost ~60x in software GL).
Mesa's llvmpipe rasterises in the rendering thread itself (``LP_NUM_THREADS=0``) unless the user
set ``LP_NUM_THREADS``: at our view sizes, handing each small frame to a rasteriser thread costs
more than it saves (48x64 view, one process: 270-295 env steps/s with one rasteriser thread,
400-435 with none, identical pixels), and that thread competes with the learner for a core.

Fork: the envs create no GL context before their first frame (:func:`prepare_context` runs
first), so building an env, or Gymnasium's probe env, leaves no GL state to inherit. A process
forked after its parent set up EGL gets a display of its own on its first frame: the inherited
one belongs to the parent's Mesa screen, whose helper threads (llvmpipe's rasterisers, the
shader-cache writer) do not exist in the child, and rendering on it can wait for them forever.
Where no fresh display can be made (a non-Mesa EGL, OSMesa, a fork of a fork), a child of a
parent that rendered fails at once with :data:`FORK_FIX` instead of hanging.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

_CANDIDATES = (("egl", ("EGL",)), ("osmesa", ("OSMesa",)))
#: The off-screen backends this package sets up (``MUJOCO_GL``).
BACKENDS = tuple(name for name, _ in _CANDIDATES)
FIX = ("install Mesa's EGL (apt-get install libegl1 libgl1-mesa-dri) or OSMesa (apt-get install "
       "libosmesa6) and/or set MUJOCO_GL=egl|osmesa")
FORK_FIX = ("start the workers with 'spawn' or 'forkserver' (gymnasium.make_vec(..., "
            "vector_kwargs={'context': 'spawn'}), torchrl ParallelEnv(..., "
            "mp_start_method='spawn')), or render nothing in the parent before it forks")
_EGL_MODULE = "dm_control._render.pyopengl.egl_renderer"
_EGL_PLATFORM_SURFACELESS_MESA = 0x31DD
#: ``contexts``: this process (or an ancestor it forked from) made a GL context; ``stale``:
#: forked since, the inherited GL state is not trusted; ``displays``: EGL displays set up by
#: this process's ancestors (an inherited display is never reused).
_STATE = {"contexts": False, "stale": False, "displays": set()}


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
    os.environ["MUJOCO_GL"] = chosen  # also a user's `EGL`: dm_control accepts `egl` only
    libraries = dict(_CANDIDATES).get(chosen)
    if libraries and not any(ctypes.util.find_library(lib) for lib in libraries):
        raise RuntimeError(f"MUJOCO_GL={chosen} but its library ({'/'.join(libraries)}) is not "
                           f"installed: {FIX}.")
    if libraries:
        platform = os.environ.get("PYOPENGL_PLATFORM", "").strip()
        if platform.lower() == chosen or not platform:
            os.environ["PYOPENGL_PLATFORM"] = chosen
    os.environ.setdefault("LP_NUM_THREADS", "0")  # read when Mesa loads: before any context
    return chosen


def rendering_error(exc: BaseException) -> RuntimeError:
    """A one-line error for a failed GL context creation that names the fix."""
    backend = os.environ.get("MUJOCO_GL", "?")
    return RuntimeError(f"Off-screen rendering failed with MUJOCO_GL={backend} "
                        f"({type(exc).__name__}: {exc}); {FIX}.")


# -- fork -------------------------------------------------------------------------------------
def _after_fork_in_child() -> None:
    if _STATE["contexts"] or _EGL_MODULE in sys.modules:
        _STATE["stale"] = True


os.register_at_fork(after_in_child=_after_fork_in_child)


def prepare_context() -> None:
    """Run before this process makes a GL context (``envs.render.Camera`` does, on its first
    frame). Nothing to do unless the process was forked after its parent set up GL; then it
    gives dm_control a fresh EGL display, or raises a one-line error naming :data:`FORK_FIX`."""
    if _STATE["stale"]:
        _STATE["stale"] = False
        _forget_current_contexts()
        if not _fresh_egl_display() and _STATE["contexts"]:
            _STATE["stale"] = True  # every later env of this process fails the same way
            raise RuntimeError(f"this process was forked after its parent rendered with "
                               f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '?')} and cannot get a "
                               f"GL display of its own: {FORK_FIX}.")
    _STATE["contexts"] = True


def _forget_current_contexts() -> None:
    """dm_control remembers which context is current per thread and skips ``eglMakeCurrent``
    when it thinks it is: after fork that memory describes the parent's contexts."""
    base = sys.modules.get("dm_control._render.base")
    if base is not None:
        base._CURRENT_CONTEXT_FOR_THREAD.clear()
        base._CURRENT_THREAD_FOR_CONTEXT.clear()


def _address(display) -> int:
    return ctypes.cast(display, ctypes.c_void_p).value or 0


def _fresh_egl_display() -> bool:
    """Point dm_control's EGL renderer at a new display of Mesa's surfaceless platform (a screen
    and helper threads of this process's own; llvmpipe draws the same pixels); False when the
    backend is not Mesa's EGL, the user chose a device (``MUJOCO_EGL_DEVICE_ID``) or every
    display it offers was inherited."""
    egl = sys.modules.get(_EGL_MODULE)
    if egl is None or os.environ.get("MUJOCO_EGL_DEVICE_ID"):  # a device the user chose
        return False
    api = egl.EGL
    inherited = _STATE["displays"] | {_address(egl.EGL_DISPLAY)}
    try:
        if b"Mesa" not in (api.eglQueryString(egl.EGL_DISPLAY, api.EGL_VENDOR) or b""):
            return False
        display = api.eglGetPlatformDisplayEXT(_EGL_PLATFORM_SURFACELESS_MESA,
                                               api.EGL_DEFAULT_DISPLAY, None)
        if not display or _address(display) in inherited:
            return False
        if api.eglInitialize(display, None, None) != api.EGL_TRUE:
            return False
    except Exception:  # PyOpenGL raises its GLError where a platform is missing
        return False
    egl.EGL_DISPLAY = display
    _STATE["displays"] = inherited | {_address(display)}
    return True
