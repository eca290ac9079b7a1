"""The render back-end: a private PyBullet client that mirrors the world's bodies and draws them.

Owns the choice ``renderer = "auto" | "egl" | "tiny"`` and everything PyBullet-specific about
drawing: loading the EGL renderer plugin (hardware OpenGL through EGL, headless; on a machine
without GPU Mesa's llvmpipe runs it on the CPU) or using the built-in TinyRenderer, and
``getCameraImage``.

Why a private client rather than the world's own: the EGL plugin only draws bodies created
*after* it was loaded into a client (measured: bodies that exist at load time are missing from
its images), and the world's bodies exist before any renderer does. So :class:`RenderClient`
copies every visual shape of the world's client into its own client, created after the plugin,
and before each image copies the poses over. The world is only read, never changed.

Facts about the EGL plugin this module is built around (PyBullet 3.2.7, Mesa 22.3 llvmpipe):

- ``p.loadPlugin`` returns the plugin id, ≥ 0, or −1 when the plugin could not be loaded; but
  most EGL failures (no display, no context) make the plugin call ``exit()`` on the whole
  process (``EGLOpenGLWindow::createWindow``). So the first EGL request in a process tries the
  plugin in a throw-away subprocess before loading it here; the answer is cached.
- ``p.unloadPlugin`` before ``p.disconnect`` is what PyBullet's own ``eglRenderTest.py`` does;
  disconnecting without it also works. We unload, then disconnect.
- Closing (unload or disconnect) one of two clients that both hold the plugin makes the other
  crash on its next image (segfault). So at most one EGL client is open per process at a
  time: a second ``"egl"`` request raises, a second ``"auto"`` falls back to TinyRenderer.
- With the plugin loaded, ``getCameraImage`` renders through it whatever ``renderer`` flag is
  passed; TinyRenderer needs its own client without the plugin.

Set the environment variable ``BULLET_SWARM_FORCE_EGL_FAIL=1`` to make the EGL load fail as if
``loadPlugin`` had returned −1 (for tests of the fallback).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import importlib.util
import os
import subprocess
import sys
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

RENDERERS = ("auto", "egl", "tiny")
FORCE_EGL_FAIL_ENV = "BULLET_SWARM_FORCE_EGL_FAIL"

_open_egl_client: "RenderClient | None" = None


class RenderBackendError(RuntimeError):
    """The requested renderer cannot be used."""


@contextlib.contextmanager
def _quiet_native_output():
    """Silence what native code prints on fds 1 and 2 (the EGL plugin reports its GL vendor,
    version and window on load, on images and on unload); Python's exceptions still show."""
    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    sys.stderr.flush()
    libc.fflush(None)
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        libc.fflush(None)
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def _egl_plugin_path() -> str | None:
    spec = importlib.util.find_spec("eglRenderer")   # what pkgutil.get_loader found, pre-3.12
    return spec.origin if spec is not None else None


_PROBE = """
import sys, pybullet as p
c = p.connect(p.DIRECT)
if p.loadPlugin(sys.argv[1], "_eglRendererPlugin", physicsClientId=c) < 0:
    sys.exit(3)
p.getCameraImage(8, 8, renderer=p.ER_BULLET_HARDWARE_OPENGL, physicsClientId=c)
"""


@functools.cache
def _probe_egl(plugin_path: str) -> str | None:
    """Load the plugin and draw one image in a subprocess; None if that worked, else why not."""
    try:
        run = subprocess.run([sys.executable, "-c", _PROBE, plugin_path], capture_output=True,
                             text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as err:
        return f"probe failed to run ({err})"
    if run.returncode == 0:
        return None
    if run.returncode == 3:
        return "loadPlugin returned -1"
    tail = (run.stderr.strip().splitlines() or run.stdout.strip().splitlines() or ["?"])[-1]
    return f"the plugin exits its process (code {run.returncode}: {tail})"


def _load_egl(client: int) -> int:
    """Load the EGL plugin into ``client``; its id, or raise RenderBackendError saying why not."""
    if os.environ.get(FORCE_EGL_FAIL_ENV, "") not in ("", "0"):
        raise RenderBackendError(f"EGL renderer plugin failed to load "
                                 f"(forced by {FORCE_EGL_FAIL_ENV})")
    if _open_egl_client is not None:
        raise RenderBackendError("an EGL render client is already open in this process "
                                 "(closing one of two crashes the other)")
    path = _egl_plugin_path()
    if path is None:
        raise RenderBackendError("this pybullet has no eglRenderer module")
    reason = _probe_egl(path)
    if reason is not None:
        raise RenderBackendError(f"EGL renderer plugin unusable: {reason}")
    with _quiet_native_output():
        plugin_id = p.loadPlugin(path, "_eglRendererPlugin", physicsClientId=client)
    if plugin_id < 0:
        raise RenderBackendError("EGL renderer plugin failed to load (loadPlugin returned -1)")
    return plugin_id


# getVisualShapeData's ``dimensions`` → createVisualShape keywords, per geometry type.
def _shape_kwargs(geom: int, dims, mesh_file: bytes) -> dict | None:
    dims = list(dims)
    if geom == p.GEOM_SPHERE:
        return {"radius": dims[0]}
    if geom == p.GEOM_BOX:
        return {"halfExtents": [d / 2.0 for d in dims]}           # reported as full extents
    if geom in (p.GEOM_CYLINDER, p.GEOM_CAPSULE):
        return {"radius": dims[1], "length": dims[0]}
    if geom == p.GEOM_MESH and mesh_file:
        return {"fileName": mesh_file.decode(), "meshScale": dims}
    return None                     # planes, meshes built from vertex lists: not mirrored


@dataclass
class RenderClient:
    """A DIRECT client that renders copies of another client's bodies.

    Use :func:`open_render_client`. ``name`` is the renderer in use, ``"egl"`` or ``"tiny"``.
    """

    name: str
    client: int
    plugin_id: int | None = None
    skipped_shapes: int = 0
    """Visual shapes that could not be copied (planes, meshes given as vertex lists)."""
    ground_shapes: int = 0
    """Flat boxes at ground level left out on purpose (see :meth:`sync`)."""
    _copies: dict[int, list[tuple[int, list[int]]]] = field(default_factory=dict, repr=False)

    # --- mirroring ------------------------------------------------------------------------

    def sync(self, source_client: int, ground_z_m: float | None = None) -> None:
        """Bring the copies up to date with ``source_client``: new bodies are copied, removed
        ones dropped, and every copy moved to its link's current pose.

        With ``ground_z_m``, flat boxes (at most 2 cm thick) lying at that height are not
        copied: the caller draws the ground itself. (The world's 40 m ground box costs the EGL
        renderer about 25 ms per image on llvmpipe, for its shadow map.)
        """
        ids = {p.getBodyUniqueId(i, physicsClientId=source_client)
               for i in range(p.getNumBodies(physicsClientId=source_client))}
        for gone in set(self._copies) - ids:
            for _, copies in self._copies.pop(gone):
                for cid in copies:
                    p.removeBody(cid, physicsClientId=self.client)
        for new in sorted(ids - set(self._copies)):
            self._copies[new] = self._copy_body(source_client, new, ground_z_m)
        for body, links in self._copies.items():
            for link, copies in links:
                if link < 0:
                    pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=source_client)
                else:
                    pos, orn = p.getLinkState(body, link, physicsClientId=source_client)[:2]
                for cid in copies:
                    p.resetBasePositionAndOrientation(cid, pos, orn, physicsClientId=self.client)

    def _copy_body(self, source_client: int, body: int,
                   ground_z_m: float | None) -> list[tuple[int, list[int]]]:
        # The visual frame is given relative to the link's centre-of-mass frame, which is what
        # getBasePositionAndOrientation and getLinkState()[:2] return.
        by_link: dict[int, list[int]] = {}
        base_z = p.getBasePositionAndOrientation(body, physicsClientId=source_client)[0][2]
        for shape in p.getVisualShapeData(body, physicsClientId=source_client):
            link, geom, dims, mesh_file, local_pos, local_orn, rgba = shape[1:8]
            if (ground_z_m is not None and link < 0 and geom == p.GEOM_BOX and dims[2] <= 0.02
                    and abs(base_z + local_pos[2] - ground_z_m) <= 0.01):
                self.ground_shapes += 1
                continue
            kwargs = _shape_kwargs(geom, dims, mesh_file)
            if kwargs is None:
                self.skipped_shapes += 1
                continue
            vis = p.createVisualShape(geom, rgbaColor=rgba, visualFramePosition=local_pos,
                                      visualFrameOrientation=local_orn,
                                      physicsClientId=self.client, **kwargs)
            by_link.setdefault(link, []).append(
                p.createMultiBody(0.0, -1, vis, physicsClientId=self.client))
        return list(by_link.items())

    # --- images ---------------------------------------------------------------------------

    def capture(self, width_px: int, height_px: int, view_gl,
                projection_gl) -> tuple[np.ndarray, np.ndarray]:
        """One image: RGB (H, W, 3) uint8 and the raw OpenGL depth buffer (H, W) in [0, 1]."""
        flag = p.ER_BULLET_HARDWARE_OPENGL if self.name == "egl" else p.ER_TINY_RENDERER
        # The plugin prints its GL vendor on some images (the first two, at least).
        quiet = _quiet_native_output() if self.name == "egl" else contextlib.nullcontext()
        with quiet:
            _, _, rgba, depth, _ = p.getCameraImage(
                width_px, height_px, viewMatrix=view_gl, projectionMatrix=projection_gl,
                shadow=0, lightDirection=[0.4, -0.6, 1.0], renderer=flag,
                flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=self.client)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(height_px, width_px, 4)[..., :3]
        return rgb, np.asarray(depth, dtype=np.float32).reshape(height_px, width_px)

    def close(self) -> None:
        """Unload the plugin and disconnect; safe to call twice."""
        global _open_egl_client
        if p.isConnected(self.client):
            with _quiet_native_output():
                if self.plugin_id is not None:
                    p.unloadPlugin(self.plugin_id, physicsClientId=self.client)
                p.disconnect(self.client)
        if _open_egl_client is self:
            _open_egl_client = None

    def __enter__(self) -> "RenderClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_render_client(renderer: str = "auto") -> RenderClient:
    """Open a render client with ``renderer``: ``"egl"`` (raise RenderBackendError if it cannot
    be used), ``"tiny"``, or ``"auto"`` (EGL, else TinyRenderer with one line on stderr)."""
    global _open_egl_client
    if renderer not in RENDERERS:
        raise ValueError(f"renderer must be one of {RENDERERS}, got {renderer!r}")
    client = p.connect(p.DIRECT)
    if renderer == "tiny":
        return RenderClient("tiny", client)
    try:
        plugin_id = _load_egl(client)
    except RenderBackendError as err:
        if renderer == "egl":
            p.disconnect(client)
            raise
        print(f"bullet_swarm.render: {err}; falling back to TinyRenderer", file=sys.stderr)
        return RenderClient("tiny", client)
    _open_egl_client = RenderClient("egl", client, plugin_id)
    return _open_egl_client
