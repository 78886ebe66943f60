"""Off-screen rendering: RGB and depth from one ``mjr_render`` + one ``mjr_readPixels``.

dm_control's ``Physics.render`` renders the scene twice to get RGB and depth; this camera
renders once and reads both buffers, with the backend chosen in :mod:`envs.gl`. The contexts
are made on the first frame, not before: an env that was built but never reset holds no GL
state, so a process may build one (Gymnasium's vector envs do, to read the spaces) and then
fork.

Each physics has a MuJoCo context of its own, made in a GL context that the thread shares with
its other physics (:func:`physics_contexts`): the first MuJoCo context of a GL context costs
llvmpipe about 0.22 s on 2 slow cores, each later one about 5 ms, and a process that builds an
env per evaluation, or a test per case, made hundreds of them.
"""

from __future__ import annotations

import os
import threading

import mujoco
import numpy as np

from envs import gl

#: The GL contexts shared by a thread's physics, per (process, offscreen width, height); a
#: process forked from a parent that rendered keeps its parent's entries, never used nor freed
#: (they belong to the parent's display: see :mod:`envs.gl`).
_SHARED = threading.local()


def _shared_gl_context(width: int, height: int):
    from dm_control import _render

    made = getattr(_SHARED, "contexts", None)
    if made is None:
        made = _SHARED.contexts = {}
    key = (os.getpid(), width, height)
    if key not in made:
        made[key] = _render.Renderer(max_width=width, max_height=height)
        made[key].increment_refcount()  # held here: freeing a physics' contexts keeps it
    return made[key]


def physics_contexts(physics):
    """``physics.contexts`` (dm_control's ``Contexts(gl, mujoco)``), with the MuJoCo context
    made in this thread's shared GL context of the model's offscreen size instead of a GL
    context of its own. dm_control frees it with the physics, as its own; the shared GL
    context outlives it (one reference is held here), until the process exits."""
    from dm_control.mujoco import engine, wrapper

    with physics._contexts_lock:  # dm_control's own lock and slot (pinned dm-control)
        if not physics._contexts:
            size = physics.model.vis.global_
            shared = _shared_gl_context(int(size.offwidth), int(size.offheight))
            physics._contexts = engine.Contexts(
                gl=shared, mujoco=wrapper.MjrContext(physics.model, shared))
    return physics._contexts


class Camera:
    """A fixed MuJoCo camera rendered to numpy arrays.

    Args:
        physics: a dm_control ``Physics``.
        camera: camera name in the model.
        height, width: image size in pixels.
        hidden_groups: geom groups not drawn by this camera.
    """

    def __init__(self, physics, camera: str, height: int, width: int, hidden_groups=()):
        self._physics = physics
        model = physics.model
        self._scene = mujoco.MjvScene(model.ptr, maxgeom=model.ngeom + 16)
        self._option = mujoco.MjvOption()
        for group in hidden_groups:
            self._option.geomgroup[group] = 0
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = model.name2id(camera, "camera")
        self._perturb = mujoco.MjvPerturb()
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), dtype=np.uint8)
        self._depth = np.empty((height, width), dtype=np.float32)
        extent = model.stat.extent
        self._near = model.vis.map.znear * extent
        self._far = model.vis.map.zfar * extent
        self._made = None

    @property
    def _contexts(self):
        """The physics' GL and MuJoCo contexts, made on first use (see :mod:`envs.gl` and
        :func:`physics_contexts`)."""
        if self._made is None:
            gl.prepare_context()  # raises its own one-line error: not a missing library
            try:
                self._made = physics_contexts(self._physics)
            except Exception as exc:  # GL/EGL failures surface as many exception types
                raise gl.rendering_error(exc) from exc
        return self._made

    def _draw(self, depth: bool) -> None:
        context = self._contexts.mujoco.ptr
        # the framebuffer binding belongs to the shared GL context: bind this physics' own
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, context)
        mujoco.mjr_render(self._rect, self._scene, context)
        mujoco.mjr_readPixels(self._rgb, self._depth if depth else None, self._rect, context)

    def render(self, depth: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """Return ``(rgb uint8 (H, W, 3), depth float32 (H, W) metres or None)``, top row first."""
        physics = self._physics
        mujoco.mjv_updateScene(physics.model.ptr, physics.data.ptr, self._option, self._perturb,
                               self._camera, mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        with self._contexts.gl.make_current() as ctx:
            ctx.call(self._draw, depth)
        rgb = self._rgb[::-1].copy()
        if not depth:
            return rgb, None
        # Non-linear [0, 1] depth buffer to metres along the view axis.
        metres = self._near / (1.0 - self._depth[::-1] * (1.0 - self._near / self._far))
        return rgb, metres.astype(np.float32, copy=False)


class TopDown:
    """A world's top-down picture (its ``top_down`` camera), at a size chosen per call; the
    camera is made again only when the size changes.

    Args:
        physics: the world's physics.
        largest: the largest size (the model's off-screen buffer).
        hidden_groups: geom groups not drawn.
    """

    def __init__(self, physics, largest: int, hidden_groups=()):
        self.physics, self.largest, self.hidden_groups = physics, int(largest), hidden_groups
        self._camera: Camera | None = None
        self._size = 0

    def render(self, size: int = 320) -> np.ndarray:
        """RGB ``(size, size, 3)``."""
        if not 8 <= size <= self.largest:
            raise ValueError(f"top-down size {size} must be within 8..{self.largest} pixels")
        if self._camera is None or self._size != size:
            self._size = size
            self._camera = Camera(self.physics, "top_down", size, size,
                                  hidden_groups=self.hidden_groups)
        return self._camera.render(False)[0]
