"""MuJoCo renderers that share one OpenGL context per thread.

``mujoco.Renderer`` makes a GL context of its own, and on a CPU (Mesa's llvmpipe behind EGL) the first
``MjrContext`` made in a fresh context, and the first frame drawn with it, pay a warm-up the later ones in
the same context do not: a 640x480 Bridge twin's renderer took 188-254 ms to make and 86-113 ms to draw its
first frame, against 53-89 ms and 18-34 ms when made in a context that had already made one (ad hoc, the
frames identical). Synthesis makes a scene, and so a renderer, for every variant and every per-episode
stage, so the renderers of a thread share that thread's context (:func:`make_renderer`); each keeps its own
``MjrContext`` (the model's meshes and textures, the offscreen buffers), freed by
:meth:`SharedContextRenderer.close`.

A context is current in one thread at a time, so the context is per thread (and per process: a forked
worker makes its own). A renderer must be drawn with on the thread that made it, as a scene is used, and
code that calls ``mjr_render`` itself prepares it with :func:`make_current` (the offscreen buffer bound is
the context's state, so it is bound again before every draw). Only with ``MUJOCO_GL=egl``, the backend this
project runs headless with; other backends give ``mujoco.Renderer`` as it is.
"""

from __future__ import annotations

import os
import threading

import mujoco
import numpy as np

_FONT_SCALE = mujoco.mjtFontScale.mjFONTSCALE_150
_MAX_GEOM = 10000  # mujoco.Renderer's default
_local = threading.local()


class SharedContextRenderer(mujoco.Renderer):
    """A ``mujoco.Renderer`` drawing in a GL context it does not own (its thread's, :func:`thread_context`).

    Everything but the context is ``mujoco.Renderer``'s (mujoco 4.1): the scene, the ``MjrContext``
    bound to the offscreen buffer, the colour, depth and segmentation passes.

    Args:
        model: The model drawn.
        height: Image height, pixels (at most the model's ``vis.global_.offheight``).
        width: Image width, pixels (at most ``vis.global_.offwidth``).
        context: The GL context to draw in, current on this thread while the renderer is used.

    Raises:
        ValueError: The image is larger than the model's offscreen buffer.
    """

    def __init__(self, model: mujoco.MjModel, height: int, width: int, context: object) -> None:
        # What mujoco.Renderer.__init__ does, less making a context: attributes first so that close() is safe
        # whatever fails below.
        self._gl_context = None
        self._mjr_context = None
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ValueError(
                f"image {width}x{height} larger than the model's offscreen buffer "
                f"{model.vis.global_.offwidth}x{model.vis.global_.offheight} (visual/global offwidth, offheight)"
            )
        self._width, self._height, self._model = width, height, model
        self._scene = mujoco.MjvScene(model=model, maxgeom=_MAX_GEOM)
        self._scene_option = mujoco.MjvOption()
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._gl_context = context
        context.make_current()  # type: ignore[attr-defined]
        self._mjr_context = mujoco.MjrContext(model, _FONT_SCALE.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._mjr_context)
        self._mjr_context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._depth_rendering = False
        self._segmentation_rendering = False

    def make_current(self) -> None:
        """Make the shared context current and bind this renderer's offscreen buffer: the binding is the
        context's, so the renderer made or drawn last in the thread holds it (without this, a renderer would
        draw into, and read from, another's buffer)."""
        self._gl_context.make_current()  # type: ignore[union-attr]
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._mjr_context)

    def render(self, *, out: np.ndarray | None = None) -> np.ndarray:
        """``mujoco.Renderer.render`` into this renderer's own offscreen buffer."""
        if self._mjr_context is not None:
            self.make_current()
        return super().render(out=out)

    def close(self) -> None:
        """Free this renderer's ``MjrContext``; the shared GL context stays (``mujoco.Renderer.close`` would
        destroy it under every other renderer of the thread)."""
        if self._mjr_context is not None:
            if self._gl_context is not None:
                with self._gl_context.as_current():  # type: ignore[attr-defined]
                    self._mjr_context.free()
            else:
                self._mjr_context.free()
        self._mjr_context = None
        self._gl_context = None


def thread_context() -> object:
    """This thread's shared EGL context, made on first use (per process: a forked child makes its own)."""
    from mujoco.egl import GLContext

    owner = getattr(_local, "pid", None)
    if owner != os.getpid():
        _local.context = GLContext(1, 1)  # surfaceless: MuJoCo draws into its own offscreen buffer
        _local.pid = os.getpid()
    return _local.context


def shares_contexts() -> bool:
    """Whether :func:`make_renderer` shares contexts: with the EGL backend only."""
    return os.environ.get("MUJOCO_GL", "").strip().lower() == "egl"


def make_current(renderer: mujoco.Renderer) -> None:
    """Prepare ``renderer`` for drawing with MuJoCo's own calls (``mjr_render``, ``mjr_readPixels``), as its
    ``render`` does: its context current and, for a :class:`SharedContextRenderer`, its buffer bound."""
    if isinstance(renderer, SharedContextRenderer):
        renderer.make_current()
    elif renderer._gl_context:
        renderer._gl_context.make_current()


def make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """A renderer of ``model`` at ``height`` x ``width`` pixels, in this thread's shared context with EGL
    (:class:`SharedContextRenderer`), else a ``mujoco.Renderer`` with a context of its own."""
    if shares_contexts():
        return SharedContextRenderer(model, int(height), int(width), thread_context())
    return mujoco.Renderer(model, int(height), int(width))
