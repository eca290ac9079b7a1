"""Composing one video frame: perspective view and top view side by side, overlays, caption.

The layout follows the paper's figures: the perspective view on the left, the top view on the
right (straight down: where vertical overlap shows), a caption strip below with the simulated
time and the current minimum horizontal distance. PyBullet draws the bodies (through
:mod:`.backend`); everything else is drawn here in numpy onto its images with the same camera
matrices (:mod:`.camera`), hidden where the depth buffer says something is in front:

- the ground plane z = ``ground_z_m``, wherever nothing nearer hides it, flat with a metric
  grid and, in the perspective view, a drop shadow under each agent. The world's ground box is
  not drawn by the back-end (each back-end would shade it its own way, and it would fill the
  views: with only the bodies to draw, the back-end draws only rectangles round them, see
  :meth:`FrameRenderer.capture`); the plane also occludes the overlays below it. Both
  back-ends then look alike;
- the reference curve (dark grey polyline);
- each agent's trail (its last ``trail_length`` positions, fading with age) and a horizontal
  ring around it (radius ``footprint_sum_m / 2`` when given: two rings touch exactly when the
  agents' footprints start to overlap), both in the agent's colour;
- air particles, as small dots;
- the agents themselves when they are sprites (:meth:`FrameRenderer.draw_sprites`), with
  their depth, before the overlays that they may hide.

Text is drawn with PIL (``ImageDraw``), a core dependency.

Speed (a frame costs tens of milliseconds on two cores, 8 or 1 024 agents, see
``bench/render_speed.py``): what does not move is computed once per camera (the ground and
each pixel's ground point, the curve's pixels, the trails' samples once drawn, the caption's
words); what moves is drawn through flat pixel indices a colour channel at a time (numpy's
fast kind of fancy indexing), for all agents at once (no Python loop over agents: rings,
trails and drop shadows are each one batch of samples or pixels); a frame that repeats the
scene of the one before (video frame rate above the control rate) reuses the back-end's
images. At scale the trails are decimated (at most :data:`TRAIL_SEGMENTS_MAX` segments a
view), rings a few pixels across get fewer vertices, and agents whose image is at most
:data:`SPRITE_MAX_PX` in radius (1 024 in a 1280×480 frame) are drawn here as shaded discs,
all at once, rather than by the back-end, whose every image costs microseconds per body.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw

from bullet_swarm.output.render.backend import (RenderClient, SceneSnapshot, open_render_client,
                                                scene_source)
from bullet_swarm.output.render.camera import Camera, perspective_camera, top_camera
from bullet_swarm.output.render.caption import TEXT_RGB, Caption, caption_height_px, fonts
from bullet_swarm.output.render.raster import (DEPTH_BUFFER_SLACK, FixedLine, TrailPiece,
                                               depth_limit, draw_fixed_line, draw_segments,
                                               fixed_line, flat_view, put, splat, splat_px,
                                               trail_piece, visible)
from bullet_swarm.output.render.tiles import body_rects, gl_matrix, merge_rects, sub_projection
from bullet_swarm.output.video_spec import DEFAULT

GROUND_RGB = np.array([222, 221, 214], dtype=np.float32)
GRID_RGB = np.array([185, 185, 178], dtype=np.float32)
SKY_RGB = np.array([236, 240, 245], dtype=np.uint8)
CURVE_RGB = np.array([45, 45, 45], dtype=np.uint8)
PARTICLE_RGB = np.array([25, 95, 200], dtype=np.uint8)
SKY_DEPTH = 1.0 - 1e-6
"""Depth-buffer value from which a pixel shows nothing (TinyRenderer clears to 1 − 2⁻²⁴)."""


@dataclass(frozen=True)
class View:
    """One camera and where its image sits in the frame (top-left corner, pixels)."""

    name: str
    camera: Camera
    x0_px: int
    y0_px: int



def _nice_length_m(max_m: float) -> float:
    for v in (10.0, 5.0, 2.0, 1.0, 0.5, 0.2, 0.1, 0.05, 0.02, 0.01):
        if v <= max_m:
            return v
    return 0.01


FRAME_MARGIN = 0.15  # margin around the curve in the top view, as a fraction of its extent
TRAIL_SEGMENTS_MAX = 8192
"""Most trail segments drawn per view and frame (:meth:`FrameRenderer.draw_trails`): more
agents than this over the trail's length, and a segment spans several frames."""
RING_VERTICES = 48
"""Vertices of the ring round an agent..."""
RING_VERTICES_MIN = 8
"""...at least, for rings only a few pixels across: about one vertex per ``RING_STEP_PX``
pixels of the largest ring's circumference in the view, between these two."""
RING_STEP_PX = 1.0
SPRITE_MAX_PX = 3.0
"""Agents whose image is at most this radius (pixels) in every view at the start are drawn
here as shaded discs ("sprites", all at once) instead of by the back-end: a back-end image
costs some 7-17 µs per body, whether it shows or not (.backend.RenderClient.BODY_COST_PX),
which for a thousand agents is most of a frame, and at three pixels its shading shows
nothing a disc does not."""
SPRITE_MIN_PX = 0.5
"""A sprite's radius at least: a body smaller than a pixel still covers the one it is in."""
SPRITE_LIGHT = np.array([-0.35, 0.55, 0.76]) / np.linalg.norm([-0.35, 0.55, 0.76])
"""Direction to the light in eye space (x right, y up, z towards the viewer): from the upper
left and in front, as the back-ends light the bodies."""


class FrameRenderer:
    """Renders frames of a run from the world's PyBullet client.

    Parameters
    ----------
    client : int or SceneSnapshot
        The world's physics client, only read (see :mod:`.backend`); or a snapshot of it kept
        up to date by the caller (a renderer in another process).
    body_ids : list[int]
        The agents' bodies, in the order of ``positions_m`` passed to :meth:`render`.
    colors : (n, 4) array
        RGBA in [0, 1] per agent (``bullet_swarm.colors.agent_colors``).
    curve_points_m : (K, 3) array
        The reference curve as a polyline (drawn closed if its ends are within 1 mm).
    size : (width, height)
        Of the whole frame, pixels.
    renderer : "auto" | "egl" | "tiny"
        See :func:`.backend.open_render_client`. The defaults of the size, renderer and
        camera are a run's (:data:`~bullet_swarm.output.video_spec.DEFAULT`, from the
        scenario's ``[video]``).
    camera_target_m, camera_distance_m, camera_yaw_deg, camera_pitch_deg
        Perspective camera; target and distance default to framing the curve and the agents'
        starting positions (computed once here), yaw and pitch as PyBullet's debug camera.
    footprint_sum_m : float, optional
        Horizontal distance below which two agents overlap: rings of half that radius are
        drawn round the agents, and the caption turns red when the distance is below it.
    trail_length : int
        Number of past positions kept per agent for its trail.
    ground_z_m : float or None
        Height of the ground's top face (the world's ground is at 0); None leaves the ground
        as the back-end drew it.
    tiles : bool
        Have the back-end draw only rectangles round the bodies rather than whole views
        (when the ground is drawn here; see :meth:`capture`). False: whole views.
    views : sequence of "perspective" | "top"
        The views side by side, left to right, sharing the width equally (the default, both:
        the perspective view on the left, the top view on the right). The cameras frame the
        same points whichever views are drawn.
    sprites : bool or None
        Draw the agents as shaded discs here rather than through the back-end (see
        :data:`SPRITE_MAX_PX`); None (the default): when they are at most that small.
    """

    VIEWS = ("perspective", "top")

    def __init__(self, client: int | SceneSnapshot, body_ids: list[int], colors: np.ndarray,
                 curve_points_m: np.ndarray, size: tuple[int, int] = DEFAULT.size,
                 renderer: str = DEFAULT.renderer, *, camera_target_m=None,
                 camera_distance_m: float | None = None,
                 camera_yaw_deg: float = DEFAULT.camera_yaw_deg,
                 camera_pitch_deg: float = DEFAULT.camera_pitch_deg,
                 footprint_sum_m: float | None = None,
                 trail_length: int = 45, ground_z_m: float | None = 0.0,
                 tiles: bool = True, views=VIEWS, sprites: bool | None = None) -> None:
        width, height = (int(v) for v in size)
        if width < 64 or height < 64:
            raise ValueError(f"frame size must be at least 64x64 px, got {width}x{height}")
        views = tuple(views)
        if (not views or len(set(views)) != len(views)
                or any(v not in self.VIEWS for v in views)):
            raise ValueError(f"views must be distinct names among {self.VIEWS}, got {views}")
        self.source_client = client
        self.body_ids = list(body_ids)
        n = len(self.body_ids)
        colors = np.asarray(colors, float)
        if colors.shape not in ((n, 3), (n, 4)):
            raise ValueError(f"colors must be ({n}, 4) for {n} bodies, got {colors.shape}")
        self.colors_rgb = np.round(colors[:, :3] * 255).astype(np.uint8)
        curve = np.asarray(curve_points_m, float).reshape(-1, 3)
        if np.linalg.norm(curve[0] - curve[-1]) < 1e-3:
            curve = curve[:-1]
            self._curve_closed = True
        else:
            self._curve_closed = False
        self.curve_points_m = curve
        self.size = (width, height)
        self.footprint_sum_m = footprint_sum_m
        self.ground_z_m = ground_z_m

        scene = scene_source(client)
        aabbs = np.array([scene.aabb(b) for b in self.body_ids], dtype=float).reshape(n, 2, 3)
        corners = aabbs.reshape(-1, 3)
        if footprint_sum_m is not None:
            self.ring_radius_m = np.full(n, footprint_sum_m / 2.0)
        else:
            self.ring_radius_m = 0.65 * np.max(aabbs[:, 1, :2] - aabbs[:, 0, :2], axis=1)
        # The top view frames the curve with a margin: agents pushed off it sideways in jams
        # (by the ORCA cylinders, typically 0.2-0.4 m on the paper's 2 m loop) stay in view.
        margin = FRAME_MARGIN * float(np.max(np.ptp(curve[:, :2], axis=0)))
        lo, hi = curve.min(axis=0) - margin, curve.max(axis=0) + margin
        box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (curve[:, 2].min(), curve[:, 2].max())])
        framed = np.vstack([curve, corners])

        self.caption_h_px = caption_height_px(height)
        view_h = height - self.caption_h_px
        edges = [width * k // len(views) for k in range(len(views) + 1)]
        self.views = {}
        for name, x0, x1 in zip(views, edges[:-1], edges[1:]):
            if name == "perspective":
                camera = perspective_camera(
                    framed, x1 - x0, view_h, yaw_deg=camera_yaw_deg,
                    pitch_deg=camera_pitch_deg, target_m=camera_target_m,
                    distance_m=camera_distance_m)
            else:
                camera = top_camera(np.vstack([framed, box]), x1 - x0, view_h)
            self.views[name] = View(name, camera, x0, 0)
        self.brush_px = 1 if width <= 900 else 2
        # A sphere round each body (its AABB's half diagonal is too much for flat bodies; half
        # the largest side holds a sphere or a level airframe), for sprites.
        self.body_radius_m = 0.5 * np.max(aabbs[:, 1] - aabbs[:, 0], axis=1)
        if sprites is None:
            centres = aabbs.mean(axis=1)
            sprites = n > 0 and all(
                float(np.max(self.sprite_radius_px(v.camera, centres)[0])) <= SPRITE_MAX_PX
                for v in self.views.values())
        self.sprites = bool(sprites)
        """Whether the agents are drawn as sprites (:meth:`draw_sprites`)."""
        self._skip = frozenset(self.body_ids) if self.sprites else frozenset()
        extent = float(np.max(np.ptp(framed[:, :2], axis=0)))
        self.grid_m = _nice_length_m(max(extent, 0.1) / 6.0)
        self._ground_cache: dict[int, tuple] = {}
        self._curve_cache: dict[int, FixedLine] = {}
        self._view_images: dict[int, tuple] = {}
        self._empty_images: dict[int, tuple] = {}
        self.tiles = bool(tiles)
        self.last_tiles: dict[int, list | None] = {}
        """Per camera (``id``), the rectangles its last image was drawn in; None: whole."""
        self._trail = np.zeros((int(trail_length), n, 3))
        self._trail_count = 0
        self._pushes = 0
        """Positions pushed so far: the newest trail point's number is ``_pushes - 1``."""
        self._trail_stride = max(1, -(-n * (int(trail_length) - 1) // TRAIL_SEGMENTS_MAX))
        """Pushes per trail segment: 1 (every frame's position) up to TRAIL_SEGMENTS_MAX."""
        self._trail_pieces: dict[int, dict[int, TrailPiece]] = {}
        steps = np.arange(max(int(trail_length), 1))
        fade = (0.7 * steps / max(int(trail_length) - 1, 1))[:, None, None]
        # The agent's colour fading to white with age (in frames), per age and agent.
        self._trail_rgb = (self.colors_rgb[None] * (1.0 - fade)
                           + 255.0 * fade).astype(np.uint8)
        self.backend: RenderClient = open_render_client(renderer)
        self._label_font = fonts(self.caption_h_px)[1]
        self._caption = Caption(width, self.caption_h_px, footprint_sum_m,
                                "EGL" if self.backend.name == "egl" else "TinyRenderer")
        self._static = self._static_overlay()

    # --- public ---------------------------------------------------------------------------

    @property
    def perspective_camera(self) -> Camera:
        return self.views["perspective"].camera

    @property
    def top_camera(self) -> Camera:
        return self.views["top"].camera

    @property
    def trail_length(self) -> int:
        """Past positions kept per agent for its trail (one per frame drawn)."""
        return len(self._trail)

    def push_trail(self, positions_m: np.ndarray) -> None:
        """Extend the trails as a frame at ``positions_m`` (n, 3) would, without drawing it:
        a video started part-way through a run (:mod:`bullet_swarm.output.replay`) shows the
        trails the frames before would have left."""
        self._push_trail(np.asarray(positions_m, float).reshape(len(self.body_ids), 3))

    def render_view(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        """The bodies as PyBullet draws them from ``camera``, no overlays: RGB (H, W, 3) uint8
        and eye depth (H, W) in metres. Agents drawn as sprites (:attr:`sprites`) are not in
        it."""
        self.backend.sync(self.source_client, self.ground_z_m, self._skip)
        rgb, depth = self.capture(camera)
        return rgb.copy(), camera.eye_depth_m(depth)

    def render(self, t_s: float, positions_m: np.ndarray, min_horizontal_distance_m: float,
               particles_m: np.ndarray | None = None) -> np.ndarray:
        """One frame, (height, width, 3) uint8. ``positions_m`` (n, 3) are the agents' current
        positions (they extend the trails); ``particles_m`` (P, 3) or None."""
        pos = np.asarray(positions_m, float).reshape(len(self.body_ids), 3)
        self._push_trail(pos)
        self.backend.sync(self.source_client, self.ground_z_m, self._skip)
        width, height = self.size
        frame = np.empty((height, width, 3), dtype=np.uint8)
        for view in self.views.values():
            rgb, depth = self.capture(view.camera)
            h, w = rgb.shape[:2]
            img = np.empty((h, w, 3), dtype=np.uint8)      # contiguous: drawn by flat index
            if self.ground_z_m is None:
                img[...] = rgb
            else:
                depth = self.paint_ground(img, rgb, depth, view.camera, pos,
                                           view.name == "perspective")
            if self.sprites:
                depth = self.draw_sprites(img, depth, view.camera, pos)
            self._overlay(img, depth, view.camera, pos, particles_m)
            frame[view.y0_px:view.y0_px + h, view.x0_px:view.x0_px + w] = img
        rows, cols, rgb = self._static
        frame[rows, cols] = rgb
        frame[height - self.caption_h_px:] = self._caption(t_s, min_horizontal_distance_m)
        return frame

    def close(self) -> None:
        self.backend.close()

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- internals ------------------------------------------------------------------------

    def capture(self, camera: Camera):
        """The back-end's image of the bodies from ``camera`` (read-only RGB and raw depth).

        With the ground drawn here (``ground_z_m`` set) nothing but the bodies comes from the
        back-end, and outside them its image is empty: so only rectangles round the bodies are
        drawn (merged while that is cheaper, see :func:`merge_rects`), each as an image of
        its own through a shifted projection (:func:`sub_projection`: same pixels, depth
        within one step of the 16-bit EGL buffer), and pasted on an empty image. An image costs
        the back-end a fixed part, a part per shape it holds and a part per pixel, mostly
        PyBullet copying pixels about (:meth:`.backend.RenderClient.image_cost_px`): eight
        agents take a few small images instead of the whole view, a thousand the whole view
        once (each image would draw all thousand). Kept until the scene changes
        (:attr:`.backend.RenderClient.scene_version`)."""
        backend = self.backend
        w, h = camera.width_px, camera.height_px
        if self.ground_z_m is None or not self.tiles:
            return backend.capture(w, h, camera.view_gl, camera.projection_gl)
        key = id(camera)
        kept = self._view_images.get(key)
        if kept is not None and kept[0] == backend.scene_version:
            return kept[1], kept[2]
        boxes = body_rects(camera, backend.bounding_spheres())
        cost_px = backend.image_cost_px()
        rects = None if boxes is None else merge_rects(boxes, cost_px)
        if rects is not None:
            tiles_px = sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in rects)
            if len(rects) * cost_px + tiles_px >= cost_px + w * h:
                rects = None
        if rects is None:
            rgb, depth = backend.capture(w, h, camera.view_gl, camera.projection_gl)
        else:
            if key not in self._empty_images:
                empty_rgb = np.empty((h, w, 3), np.uint8)
                empty_rgb[...] = backend.CLEAR_RGB.get(backend.name, (0, 0, 0))
                self._empty_images[key] = (empty_rgb, np.full(
                    (h, w), backend.CLEAR_DEPTH.get(backend.name, 1.0), np.float32))
            rgb, depth = (a.copy() for a in self._empty_images[key])
            for rect in rects:
                x0, y0, x1, y1 = rect
                tile_rgb, tile_depth = backend.capture(
                    x1 - x0, y1 - y0, camera.view_gl,
                    gl_matrix(sub_projection(camera.projection, w, h, rect)), cache=False)
                rgb[y0:y1, x0:x1] = tile_rgb
                depth[y0:y1, x0:x1] = tile_depth
            rgb.flags.writeable = False
            depth.flags.writeable = False
        self._view_images[key] = (backend.scene_version, rgb, depth)
        self.last_tiles[key] = rects
        return rgb, depth

    def _ground_for(self, camera: Camera):
        """The ground plane as this fixed camera sees it, computed once: the depth-buffer value
        where each pixel's ray meets z = ground_z_m (2 where it does not), the value from which
        a pixel shows the background (ground or sky), and the background's colours (the ground
        with its grid, or sky), lit and in drop shadow."""
        key = id(camera)
        if key not in self._ground_cache:
            ones = np.ones((camera.height_px, camera.width_px), np.float32)
            rays = camera.unproject(ones) - camera.eye_m.astype(np.float32)  # eye depth 1 m
            with np.errstate(divide="ignore", invalid="ignore"):
                d = (self.ground_z_m - camera.eye_m[2]) / rays[..., 2]
            far = camera.eye_depth_m(1.0)
            hit = np.isfinite(d) & (d > 0) & (d < far)
            d = np.where(hit, d, 1.0)
            # Ground = nothing nearer than 1 cm above it (a depth window that widens at grazing
            # angles), with DEPTH_BUFFER_SLACK to spare; sky = nothing at all.
            window = 0.01 / np.maximum(np.abs(rays[..., 2]), 1e-6)
            plane = camera.depth_buffer_value(d)
            lo = np.minimum(camera.depth_buffer_value(np.maximum(d - window, 1e-6)),
                            plane - DEPTH_BUFFER_SLACK)
            plane, lo = np.where(hit, plane, 2.0), np.where(hit, lo, SKY_DEPTH)
            xy = camera.eye_m[:2] + d[..., None] * rays[..., :2]
            off = np.abs(xy - self.grid_m * np.round(xy / self.grid_m))
            on_line = np.any(off < (0.6 * d / camera.focal_px)[..., None], axis=-1)
            # Lines closer than ~4 px apart fade out, so that the far grid does not turn to moiré.
            fade = np.clip(self.grid_m * camera.focal_px / d / 4.0 - 1.0, 0.0, 1.0)[..., None]
            lit = np.where(on_line[..., None], GROUND_RGB + fade * (GRID_RGB - GROUND_RGB),
                           GROUND_RGB)
            lit = np.where(hit[..., None], lit, SKY_RGB.astype(np.float32))
            ground_xy = np.where(hit[..., None], xy, np.nan).reshape(-1, 2)
            self._ground_cache[key] = (plane.astype(np.float32), lo.astype(np.float32),
                                       lit.astype(np.uint8), (0.78 * lit).astype(np.uint8),
                                       ground_xy)
        return self._ground_cache[key]

    def paint_ground(self, img, rgb, depth, camera: Camera, pos, drop_shadows: bool):
        """Fill ``img`` with ground and sky, then the rendered pixels of whatever is nearer,
        and drop shadows straight below the agents; return the depth buffer with the ground
        plane in it."""
        plane, lo, lit, dark, ground_xy = self._ground_for(camera)
        w, h = camera.width_px, camera.height_px
        img[...] = lit
        background = depth >= lo
        body = np.flatnonzero(~background)           # the bodies: few pixels, copy those
        put(flat_view(img), body, rgb[body // w, body % w])
        if drop_shadows and len(pos):
            assert self.ground_z_m is not None       # the ground is painted here only with one
            # A drop shadow is the disc of radius ring_radius_m on the ground straight below
            # the agent: the background pixels whose ground point (where the pixel centre's
            # ray meets the plane) lies in it. Looked for, for all agents at once, in the
            # rectangle round each disc's image (its outline projected).
            ang = np.linspace(0.0, 2.0 * np.pi, 33)[:-1]
            disc = np.stack([pos[:, 0:1] + self.ring_radius_m[:, None] * np.cos(ang),
                             pos[:, 1:2] + self.ring_radius_m[:, None] * np.sin(ang),
                             np.full((len(pos), len(ang)), float(self.ground_z_m))], axis=-1)
            pix, _, _ = camera.project(disc.reshape(-1, 3))
            pix = pix.reshape(len(pos), len(ang), 2)
            finite = np.isfinite(pix).all(axis=(1, 2))
            pix = np.where(finite[:, None, None], pix, 0.0)
            x0 = np.clip(np.floor(pix[..., 0].min(axis=1)) - 1, 0, w).astype(np.int64)
            y0 = np.clip(np.floor(pix[..., 1].min(axis=1)) - 1, 0, h).astype(np.int64)
            x1 = np.clip(np.ceil(pix[..., 0].max(axis=1)) + 2, 0, w).astype(np.int64)
            y1 = np.clip(np.ceil(pix[..., 1].max(axis=1)) + 2, 0, h).astype(np.int64)
            bw = np.where(finite, np.maximum(x1 - x0, 0), 0)
            bh = np.where(finite, np.maximum(y1 - y0, 0), 0)
            count = bw * bh
            agent = np.repeat(np.arange(len(pos)), count)
            local = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
            bw_a = bw[agent]
            flat = (y0[agent] + local // bw_a) * w + x0[agent] + local % bw_a
            off = ground_xy[flat] - pos[agent, :2]
            inside = (np.einsum("ij,ij->i", off, off) <= self.ring_radius_m[agent] ** 2)
            shade = flat[inside & background.reshape(-1)[flat]]
            put(flat_view(img), shade, flat_view(dark)[shade])
        return np.minimum(depth, plane)

    def sprite_radius_px(self, camera: Camera, pos: np.ndarray):
        """Each agent's image radius in pixels (at least SPRITE_MIN_PX; 0 behind the camera),
        its pixel position and eye depth."""
        xy, depth, _ = camera.project(pos)
        front = (depth > 1e-6) & np.isfinite(xy).all(axis=1)
        r = np.zeros(len(pos))
        r[front] = np.maximum(camera.focal_px * self.body_radius_m[front] / depth[front],
                              SPRITE_MIN_PX)
        return r, xy, depth

    def draw_sprites(self, img, depth, camera: Camera, pos: np.ndarray) -> np.ndarray:
        """Draw the agents as spheres seen from afar: a disc of each body's image radius,
        shaded as a sphere lit from :data:`SPRITE_LIGHT`, hidden where ``depth`` (raw buffer)
        is nearer; the nearest sprite wins a pixel. Returns the depth buffer with the sprites
        in it (so that trails and particles behind them are hidden). All agents at once: the
        pixels of the square round each disc, gathered in one array."""
        h, w = camera.height_px, camera.width_px
        r, xy, d = self.sprite_radius_px(camera, pos)
        x0 = np.clip(np.floor(xy[:, 0] - r), 0, w).astype(np.int64)
        x1 = np.clip(np.floor(xy[:, 0] + r) + 1, 0, w).astype(np.int64)
        y0 = np.clip(np.floor(xy[:, 1] - r), 0, h).astype(np.int64)
        y1 = np.clip(np.floor(xy[:, 1] + r) + 1, 0, h).astype(np.int64)
        bw = np.where(r > 0, np.maximum(x1 - x0, 0), 0)
        count = bw * np.where(r > 0, np.maximum(y1 - y0, 0), 0)
        agent = np.repeat(np.arange(len(pos)), count)
        local = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
        bw_a = bw[agent]
        px, py = x0[agent] + local % bw_a, y0[agent] + local // bw_a
        # Offsets of the pixel centres from the disc's centre, in radii; image y is down.
        dx = (px + 0.5 - xy[agent, 0]) / r[agent]
        dy = (xy[agent, 1] - py - 0.5) / r[agent]
        q = dx * dx + dy * dy
        home = (px == np.floor(xy[agent, 0])) & (py == np.floor(xy[agent, 1]))
        on = (q <= 1.0) | home
        agent, px, py, dx, dy = agent[on], px[on], py[on], dx[on], dy[on]
        nz = np.sqrt(np.clip(1.0 - q[on], 0.0, 1.0))
        lit = np.clip(dx * SPRITE_LIGHT[0] + dy * SPRITE_LIGHT[1] + nz * SPRITE_LIGHT[2],
                      0.0, 1.0)
        eye_m = d[agent] - self.body_radius_m[agent] * nz
        raw = camera.depth_buffer_value(eye_m).astype(np.float32)
        flat = py * w + px
        depth = np.array(depth, dtype=np.float32)           # a copy that can be written
        seen = raw < depth.reshape(-1)[flat]
        order = np.argsort(-eye_m[seen], kind="stable")     # far first: the nearest wins
        flat, agent, lit, raw = flat[seen][order], agent[seen][order], lit[seen][order], \
            raw[seen][order]
        col = np.clip(self.colors_rgb[agent] * (0.4 + 0.6 * lit)[:, None], 0, 255)
        put(flat_view(img), flat, col.astype(np.uint8))
        depth.reshape(-1)[flat] = raw
        return depth

    def _push_trail(self, pos: np.ndarray) -> None:
        self._trail = np.roll(self._trail, -1, axis=0)
        self._trail[-1] = pos
        self._trail_count = min(self._trail_count + 1, len(self._trail))
        self._pushes += 1

    def draw_trails(self, img, camera: Camera, depth) -> None:
        """Each agent's trail: a polyline through its last positions, in its colour fading to
        white with age, hidden where ``depth`` (raw buffer, or None) is nearer.

        The trail's points do not move, nor does the camera: each segment's samples are
        projected once and kept (per camera, by the number of the position it ends at), and
        a frame only looks up the depth buffer at them. Segments join every
        :attr:`_trail_stride`-th position (numbered since the first, so a kept segment stays
        valid as the trail moves on), plus one from the last such to the newest position,
        sampled anew every frame: at most :data:`TRAIL_SEGMENTS_MAX` segments per view
        however many agents (1 024 agents with 45-frame trails: a segment per 6 frames)."""
        m = self._trail_count
        if m < 2:
            return
        n, length = len(self.body_ids), len(self._trail)
        head = self._pushes - 1
        oldest, stride = head - m + 1, self._trail_stride
        first = -(-oldest // stride) * stride
        ends = list(range(first + stride, head + 1, stride)) if first < head else []
        last = ends[-1] if ends else (first if first < head else oldest)

        def at(i: int) -> np.ndarray:
            return self._trail[length - 1 - (head - i)]

        kept = self._trail_pieces.get(id(camera), {})
        kept = {e: kept[e] for e in ends if e in kept}
        missing = [e for e in ends if e not in kept]
        if missing:
            a = np.concatenate([at(e - stride) for e in missing])
            b = np.concatenate([at(e) for e in missing])
            kept.update(zip(missing, trail_piece(camera, a, b, n)))
        self._trail_pieces[id(camera)] = kept
        pieces = [(kept[e], head - e) for e in ends]            # oldest first: newer on top
        if last < head:
            pieces.append((trail_piece(camera, at(last), at(head), n)[0], 0))
        cat = [np.concatenate(v) for v in zip(*((q.x_px, q.y_px, q.pixel, q.depth_m, q.agent,
                                                  np.full(len(q.agent), age))
                                                 for q, age in pieces))]
        x, y, pixel, depth_m, agent, age = cat
        if depth is not None:
            shown = depth_m <= depth_limit(camera, depth.reshape(-1)[pixel])
            x, y, agent, age = x[shown], y[shown], agent[shown], age[shown]
        splat_px(img, np.column_stack([x, y]), self._trail_rgb[age, agent],
                  self.brush_px + 1)

    def _overlay(self, img, depth, camera, pos, particles_m) -> None:
        brush = self.brush_px
        # Reference curve: fixed, like the camera; its pixels are found once.
        key = id(camera)
        if key not in self._curve_cache:
            a = self.curve_points_m
            b = np.roll(a, -1, axis=0)
            if not self._curve_closed:
                a, b = a[:-1], b[:-1]
            self._curve_cache[key] = fixed_line(camera, a, b, brush + 1)
        draw_fixed_line(img, camera, depth, self._curve_cache[key], CURVE_RGB)
        self.draw_trails(img, camera, depth)
        # Air particles.
        if particles_m is not None and len(particles_m):
            xy, ok = visible(camera, depth, np.asarray(particles_m, float))
            splat(img, xy[ok], PARTICLE_RGB, brush, alpha=0.75)
        # Rings round the agents: annotations, drawn over everything; as polygons of
        # RING_VERTICES, fewer when the largest ring is only a few pixels across (1 024
        # agents in a 1280x480 frame: about a pixel) but never fewer than RING_VERTICES_MIN.
        _, depth_c, _ = camera.project(pos)
        front = depth_c > 0
        r_px = (camera.focal_px * float(np.max(self.ring_radius_m[front] / depth_c[front]))
                if front.any() else 0.0)
        k = int(np.clip(np.ceil(2.0 * np.pi * r_px / RING_STEP_PX), RING_VERTICES_MIN,
                        RING_VERTICES))
        ang = np.linspace(0.0, 2.0 * np.pi, k + 1)
        circle = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(k + 1)])
        ring = pos[:, None, :] + self.ring_radius_m[:, None, None] * circle[None]
        col = np.repeat(self.colors_rgb, k, axis=0)
        draw_segments(img, camera, None, ring[:, :-1].reshape(-1, 3),
                       ring[:, 1:].reshape(-1, 3), col, brush + 1, include_end=False)

    def _static_overlay(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """View labels, the divider and the top view's scale bar: drawn once, pasted on every
        frame (rows, columns and colours of their pixels)."""
        width, height = self.size
        img = Image.new("RGB", (width, height), (0, 0, 0))
        mask = Image.new("L", (width, height), 0)
        draw, mdraw = ImageDraw.Draw(img), ImageDraw.Draw(mask)
        pad = max(4, self.caption_h_px // 5)

        def put_text(xy, text):
            draw.text(xy, text, fill=TEXT_RGB, font=self._label_font)
            mdraw.text(xy, text, fill=255, font=self._label_font)

        def put_rect(box, rgb):
            draw.rectangle(box, fill=rgb)
            mdraw.rectangle(box, fill=255)

        labels = {"perspective": "perspective view", "top": "top view (x right, y up)"}
        view_h = height - self.caption_h_px
        for view in self.views.values():
            put_text((view.x0_px + pad, pad), labels[view.name])
            if view.x0_px > 0:                                  # a divider on its left
                put_rect((view.x0_px - 1, 0, view.x0_px, view_h - 1), (90, 90, 90))
        top = self.views.get("top")
        if top is None:
            rows, cols = np.nonzero(np.asarray(mask) > 127)
            return rows, cols, np.asarray(img)[rows, cols]
        # Scale bar: the top camera's scale at the agents' mean height.
        cam = top.camera
        centre_depth = float(np.linalg.norm(cam.eye_m - np.append(
            cam.eye_m[:2], self.curve_points_m[:, 2].mean())))
        px_per_m = cam.focal_px / centre_depth
        length_m = _nice_length_m(0.25 * cam.width_px / px_per_m)
        bar_px = round(length_m * px_per_m)
        x0, y1 = top.x0_px + pad, view_h - pad
        put_rect((x0, y1 - max(2, self.brush_px + 1), x0 + bar_px, y1), TEXT_RGB)
        label = f"{length_m:g} m"
        tb = draw.textbbox((0, 0), label, font=self._label_font)
        put_text((x0 + bar_px + pad, y1 - (tb[3] - tb[1]) - tb[1] + 1), label)
        rows, cols = np.nonzero(np.asarray(mask) > 127)
        return rows, cols, np.asarray(img)[rows, cols]
