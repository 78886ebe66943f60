"""Off-screen rendering: RGB and depth from one ``mjr_render`` + one ``mjr_readPixels``.

dm_control's ``Physics.render`` renders the scene twice to get RGB and depth; this camera
renders once and reads both buffers. It uses the physics' own GL and MuJoCo contexts
(``physics.contexts``), so the backend chosen in :mod:`envs.gl` applies. The contexts are made
on the first frame, not before: an env that was built but never reset holds no GL state, so a
process may build one (Gymnasium's vector envs do, to read the spaces) and then fork.
"""

from __future__ import annotations

import mujoco
import numpy as np

from envs import gl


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
        """The physics' GL and MuJoCo contexts, made on first use (see :mod:`envs.gl`)."""
        if self._made is None:
            gl.prepare_context()  # raises its own one-line error: not a missing library
            try:
                self._made = self._physics.contexts
            except Exception as exc:  # GL/EGL failures surface as many exception types
                raise gl.rendering_error(exc) from exc
        return self._made

    def _draw(self, depth: bool) -> None:
        mujoco.mjr_render(self._rect, self._scene, self._contexts.mujoco.ptr)
        mujoco.mjr_readPixels(self._rgb, self._depth if depth else None, self._rect,
                              self._contexts.mujoco.ptr)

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
