"""Composing one video frame: perspective view and top view side by side, overlays, caption.

The layout follows the paper's figures: the perspective view on the left, the top view on the
right (straight down: where vertical overlap shows), a caption strip below with the simulated
time and the current minimum horizontal distance. PyBullet draws the bodies (through
:mod:`.backend`); everything else is drawn here in numpy onto its images with the same camera
matrices (:mod:`.camera`), hidden where the depth buffer says something is in front:

- the ground plane z = ``ground_z_m``, wherever nothing nearer hides it, flat with a metric
  grid and, in the perspective view, a drop shadow under each agent. The world's ground box is
  not drawn by the back-end (the EGL renderer shades it with shadow-map artefacts, and pays
  some 25 ms an image for it); the plane also occludes the overlays below it. Both back-ends
  then look alike;
- the reference curve (dark grey polyline);
- each agent's trail (its last ``trail_length`` positions, fading with age) and a horizontal
  ring around it (radius ``footprint_sum_m / 2`` when given: two rings touch exactly when the
  agents' footprints start to overlap), both in the agent's colour;
- air particles, as small dots.

Text is drawn with PIL (``ImageDraw``), which matplotlib already depends on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p
from PIL import Image, ImageDraw, ImageFont

from bullet_swarm.render.backend import RenderClient, open_render_client
from bullet_swarm.render.camera import Camera, perspective_camera, top_camera

GROUND_RGB = np.array([222, 221, 214], dtype=np.float32)
GRID_RGB = np.array([185, 185, 178], dtype=np.float32)
SKY_RGB = np.array([236, 240, 245], dtype=np.uint8)
CURVE_RGB = np.array([45, 45, 45], dtype=np.uint8)
PARTICLE_RGB = np.array([25, 95, 200], dtype=np.uint8)
CAPTION_BG_RGB = (248, 248, 246)
TEXT_RGB = (20, 20, 20)
WARN_RGB = (200, 20, 20)
SKY_DEPTH = 1.0 - 1e-6
"""Depth-buffer value from which a pixel shows nothing (TinyRenderer clears to 1 − 2⁻²⁴)."""
DEPTH_TOLERANCE_M = 0.02
"""An overlay point counts as visible if it is at most this much behind the depth buffer..."""
DEPTH_BUFFER_SLACK = 4e-5
"""...or this much in depth-buffer units, whichever is more: TinyRenderer's buffer reads about
2e-5 nearer than the OpenGL formula for the same point (measured; constant in buffer units,
so worth centimetres far from the camera)."""


@dataclass(frozen=True)
class View:
    """One camera and where its image sits in the frame (top-left corner, pixels)."""

    name: str
    camera: Camera
    x0_px: int
    y0_px: int


def _brush(size_px: int) -> np.ndarray:
    o = np.arange(size_px) - (size_px - 1) // 2
    return np.stack(np.meshgrid(o, o), axis=-1).reshape(-1, 2)


def _splat(img: np.ndarray, xy_px: np.ndarray, rgb: np.ndarray, size_px: int,
           alpha: float = 1.0) -> None:
    """Paint square dots of ``size_px`` at pixels ``xy_px`` (N, 2); ``rgb`` (3,) or (N, 3)."""
    if len(xy_px) == 0:
        return
    h, w = img.shape[:2]
    base = np.floor(xy_px).astype(np.int64)
    offsets = _brush(size_px)
    pix = (base[:, None, :] + offsets[None, :, :]).reshape(-1, 2)
    col = np.broadcast_to(np.asarray(rgb, float), (len(xy_px), 3))
    col = np.repeat(col, len(offsets), axis=0)
    ok = (pix[:, 0] >= 0) & (pix[:, 0] < w) & (pix[:, 1] >= 0) & (pix[:, 1] < h)
    x, y, col = pix[ok, 0], pix[ok, 1], col[ok]
    if alpha >= 1.0:
        img[y, x] = col.astype(np.uint8)
    else:
        img[y, x] = (img[y, x] * (1.0 - alpha) + col * alpha).astype(np.uint8)


def _visible(camera: Camera, depth_buffer: np.ndarray | None, points_m: np.ndarray):
    """Pixel positions of the points and a mask: inside the image and not hidden by what the
    raw OpenGL ``depth_buffer`` holds (None: no occlusion test)."""
    xy, depth, inside = camera.project(points_m)
    if depth_buffer is not None and inside.any():
        ix = np.clip(xy[:, 0].astype(np.int64), 0, camera.width_px - 1)
        iy = np.clip(xy[:, 1].astype(np.int64), 0, camera.height_px - 1)
        # Linearise only the looked-up pixels.
        raw = depth_buffer[iy, ix].astype(float)
        limit = np.maximum(camera.eye_depth_m(raw) + DEPTH_TOLERANCE_M,
                           camera.eye_depth_m(np.minimum(raw + DEPTH_BUFFER_SLACK, 1.0)))
        inside &= depth <= limit
    return xy, inside


def _segment_samples(camera: Camera, a_m: np.ndarray, b_m: np.ndarray, step_px: float = 0.7):
    """World-space points along segments a→b, about ``step_px`` apart once projected (sampled
    in world space, so that perspective foreshortening is right), and each one's segment."""
    xa, _, _ = camera.project(a_m)
    xb, _, _ = camera.project(b_m)
    length = np.linalg.norm(xb - xa, axis=1)
    length = np.where(np.isfinite(length), length, 0.0)
    k = np.clip(np.ceil(length / step_px), 1, 4000).astype(np.int64)
    seg = np.repeat(np.arange(len(a_m)), k + 1)
    starts = np.cumsum(k + 1) - (k + 1)
    t = (np.arange(len(seg)) - np.repeat(starts, k + 1)) / np.repeat(k, k + 1)
    return a_m[seg] + t[:, None] * (b_m[seg] - a_m[seg]), seg


def _draw_segments(img, camera, depth_buffer, a_m, b_m, rgb, size_px) -> None:
    pts, seg = _segment_samples(camera, a_m, b_m)
    xy, ok = _visible(camera, depth_buffer, pts)
    col = np.asarray(rgb, float)
    col = col[seg[ok]] if col.ndim == 2 else col
    _splat(img, xy[ok], col, size_px)


def _nice_length_m(max_m: float) -> float:
    for v in (10.0, 5.0, 2.0, 1.0, 0.5, 0.2, 0.1, 0.05, 0.02, 0.01):
        if v <= max_m:
            return v
    return 0.01


class FrameRenderer:
    """Renders frames of a run from the world's PyBullet client.

    Parameters
    ----------
    client : int
        The world's physics client; only read (see :mod:`.backend`).
    body_ids : list[int]
        The agents' bodies, in the order of ``positions_m`` passed to :meth:`render`.
    colors : (n, 4) array
        RGBA in [0, 1] per agent (``bullet_swarm.world.agent_colors``).
    curve_points_m : (K, 3) array
        The reference curve as a polyline (drawn closed if its ends are within 1 mm).
    size : (width, height)
        Of the whole frame, pixels.
    renderer : "auto" | "egl" | "tiny"
        See :func:`.backend.open_render_client`.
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
    """

    def __init__(self, client: int, body_ids: list[int], colors: np.ndarray,
                 curve_points_m: np.ndarray, size: tuple[int, int] = (1280, 720),
                 renderer: str = "auto", *, camera_target_m=None,
                 camera_distance_m: float | None = None, camera_yaw_deg: float = 30.0,
                 camera_pitch_deg: float = -25.0, footprint_sum_m: float | None = None,
                 trail_length: int = 45, ground_z_m: float | None = 0.0) -> None:
        width, height = (int(v) for v in size)
        if width < 64 or height < 64:
            raise ValueError(f"frame size must be at least 64x64 px, got {width}x{height}")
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

        aabbs = np.array([p.getAABB(b, physicsClientId=client) for b in self.body_ids],
                         dtype=float).reshape(n, 2, 3)
        corners = aabbs.reshape(-1, 3)
        if footprint_sum_m is not None:
            self.ring_radius_m = np.full(n, footprint_sum_m / 2.0)
        else:
            self.ring_radius_m = 0.65 * np.max(aabbs[:, 1, :2] - aabbs[:, 0, :2], axis=1)
        framed = np.vstack([curve, corners])

        self.caption_h_px = max(20, round(0.055 * height))
        view_h = height - self.caption_h_px
        left_w = width // 2
        self.views = {
            "perspective": View("perspective", perspective_camera(
                framed, left_w, view_h, yaw_deg=camera_yaw_deg, pitch_deg=camera_pitch_deg,
                target_m=camera_target_m, distance_m=camera_distance_m), 0, 0),
            "top": View("top", top_camera(framed, width - left_w, view_h), left_w, 0),
        }
        self._brush_px = 1 if width <= 900 else 2
        extent = float(np.max(np.ptp(framed[:, :2], axis=0)))
        self.grid_m = _nice_length_m(max(extent, 0.1) / 6.0)
        self._ground_cache: dict[int, tuple] = {}
        self._trail = np.zeros((int(trail_length), n, 3))
        self._trail_count = 0
        self.backend: RenderClient = open_render_client(renderer)
        self._font = ImageFont.load_default(size=max(10, round(0.55 * self.caption_h_px)))
        self._label_font = ImageFont.load_default(size=max(9, round(0.45 * self.caption_h_px)))
        self._static = self._static_overlay()

    # --- public ---------------------------------------------------------------------------

    @property
    def perspective_camera(self) -> Camera:
        return self.views["perspective"].camera

    @property
    def top_camera(self) -> Camera:
        return self.views["top"].camera

    def render_view(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        """The bodies as PyBullet draws them from ``camera``, no overlays: RGB (H, W, 3) uint8
        and eye depth (H, W) in metres."""
        self.backend.sync(self.source_client, self.ground_z_m)
        rgb, depth = self._capture(camera)
        return rgb.copy(), camera.eye_depth_m(depth)

    def render(self, t_s: float, positions_m: np.ndarray, min_horizontal_distance_m: float,
               particles_m: np.ndarray | None = None) -> np.ndarray:
        """One frame, (height, width, 3) uint8. ``positions_m`` (n, 3) are the agents' current
        positions (they extend the trails); ``particles_m`` (P, 3) or None."""
        pos = np.asarray(positions_m, float).reshape(len(self.body_ids), 3)
        self._push_trail(pos)
        self.backend.sync(self.source_client, self.ground_z_m)
        width, height = self.size
        frame = np.empty((height, width, 3), dtype=np.uint8)
        for view in self.views.values():
            rgb, depth = self._capture(view.camera)
            h, w = rgb.shape[:2]
            img = frame[view.y0_px:view.y0_px + h, view.x0_px:view.x0_px + w]
            if self.ground_z_m is None:
                img[...] = rgb
            else:
                depth = self._paint_ground(img, rgb, depth, view.camera, pos,
                                           view.name == "perspective")
            self._overlay(img, depth, view.camera, pos, particles_m)
        rows, cols, rgb = self._static
        frame[rows, cols] = rgb
        frame[height - self.caption_h_px:] = self._caption(t_s, min_horizontal_distance_m)
        return frame

    def close(self) -> None:
        self.backend.close()

    def __enter__(self) -> "FrameRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- internals ------------------------------------------------------------------------

    def _capture(self, camera: Camera):
        return self.backend.capture(camera.width_px, camera.height_px, camera.view_gl,
                                    camera.projection_gl)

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
            self._ground_cache[key] = (plane.astype(np.float32), lo.astype(np.float32),
                                       lit.astype(np.uint8), (0.78 * lit).astype(np.uint8))
        return self._ground_cache[key]

    def _paint_ground(self, img, rgb, depth, camera: Camera, pos, drop_shadows: bool):
        """Fill ``img`` with ground and sky, then the rendered pixels of whatever is nearer,
        and drop shadows straight below the agents; return the depth buffer with the ground
        plane in it."""
        plane, lo, lit, dark = self._ground_for(camera)
        img[...] = lit
        background = depth >= lo
        rows, cols = np.nonzero(~background)          # the bodies: few pixels, copy those
        img[rows, cols] = rgb[rows, cols]
        if drop_shadows and len(pos):
            mask = Image.new("L", (camera.width_px, camera.height_px), 0)
            draw = ImageDraw.Draw(mask)
            ang = np.linspace(0.0, 2.0 * np.pi, 33)[:-1]
            for p_m, r_m in zip(pos, self.ring_radius_m):
                disc = np.column_stack([p_m[0] + r_m * np.cos(ang), p_m[1] + r_m * np.sin(ang),
                                        np.full(len(ang), self.ground_z_m)])
                pix, _, _ = camera.project(disc)
                draw.polygon([tuple(q) for q in pix], fill=255)
            rows, cols = np.nonzero(background & (np.asarray(mask) > 0))
            img[rows, cols] = dark[rows, cols]
        return np.minimum(depth, plane)

    def _push_trail(self, pos: np.ndarray) -> None:
        self._trail = np.roll(self._trail, -1, axis=0)
        self._trail[-1] = pos
        self._trail_count = min(self._trail_count + 1, len(self._trail))

    def _overlay(self, img, depth, camera, pos, particles_m) -> None:
        brush = self._brush_px
        # Reference curve.
        a = self.curve_points_m
        b = np.roll(a, -1, axis=0)
        if not self._curve_closed:
            a, b = a[:-1], b[:-1]
        _draw_segments(img, camera, depth, a, b, CURVE_RGB, brush + 1)
        # Trails: the agent's colour fading to white with age.
        m = self._trail_count
        if m >= 2:
            trail = self._trail[-m:]
            a, b = trail[:-1].reshape(-1, 3), trail[1:].reshape(-1, 3)
            n = len(self.body_ids)
            age = np.repeat(np.arange(m - 1)[::-1] / max(len(self._trail) - 1, 1), n)
            fade = 0.7 * age[:, None]
            col = np.tile(self.colors_rgb, (m - 1, 1)) * (1.0 - fade) + 255.0 * fade
            _draw_segments(img, camera, depth, a, b, col, brush + 1)
        # Air particles.
        if particles_m is not None and len(particles_m):
            xy, ok = _visible(camera, depth, np.asarray(particles_m, float))
            _splat(img, xy[ok], PARTICLE_RGB, brush, alpha=0.75)
        # Rings round the agents: annotations, drawn over everything.
        k = 48
        ang = np.linspace(0.0, 2.0 * np.pi, k + 1)
        circle = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(k + 1)])
        ring = pos[:, None, :] + self.ring_radius_m[:, None, None] * circle[None]
        col = np.repeat(self.colors_rgb, k, axis=0)
        _draw_segments(img, camera, None, ring[:, :-1].reshape(-1, 3),
                       ring[:, 1:].reshape(-1, 3), col, brush + 1)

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

        top = self.views["top"]
        put_text((pad, pad), "perspective view")
        put_text((top.x0_px + pad, pad), "top view (x right, y up)")
        view_h = height - self.caption_h_px
        put_rect((top.x0_px - 1, 0, top.x0_px, view_h - 1), (90, 90, 90))
        # Scale bar: the top camera's scale at the agents' mean height.
        cam = top.camera
        centre_depth = float(np.linalg.norm(cam.eye_m - np.append(
            cam.eye_m[:2], self.curve_points_m[:, 2].mean())))
        px_per_m = cam.focal_px / centre_depth
        length_m = _nice_length_m(0.25 * cam.width_px / px_per_m)
        bar_px = round(length_m * px_per_m)
        x0, y1 = top.x0_px + pad, view_h - pad
        put_rect((x0, y1 - max(2, self._brush_px + 1), x0 + bar_px, y1), TEXT_RGB)
        label = f"{length_m:g} m"
        tb = draw.textbbox((0, 0), label, font=self._label_font)
        put_text((x0 + bar_px + pad, y1 - (tb[3] - tb[1]) - tb[1] + 1), label)
        rows, cols = np.nonzero(np.asarray(mask) > 127)
        return rows, cols, np.asarray(img)[rows, cols]

    def _caption(self, t_s: float, d_m: float) -> np.ndarray:
        width, h = self.size[0], self.caption_h_px
        img = Image.new("RGB", (width, h), CAPTION_BG_RGB)
        draw = ImageDraw.Draw(img)
        pad = max(4, h // 4)
        d_text = f"{d_m:.3f} m" if np.isfinite(d_m) else "-"
        text = f"t = {t_s:.2f} s     min horizontal distance = {d_text}"
        overlap = (self.footprint_sum_m is not None and np.isfinite(d_m)
                   and d_m < self.footprint_sum_m)
        if self.footprint_sum_m is not None:
            text += f"  (overlap below {self.footprint_sum_m:.3f} m)"
        tb = draw.textbbox((0, 0), "t=0.9", font=self._font)
        y = (h - (tb[3] - tb[1])) // 2 - tb[1]
        draw.text((pad, y), text, fill=WARN_RGB if overlap else TEXT_RGB, font=self._font)
        if overlap:
            x = pad + draw.textlength(text + "   ", font=self._font)
            draw.text((x, y), "OVERLAP", fill=WARN_RGB, font=self._font)
        name = "EGL" if self.backend.name == "egl" else "TinyRenderer"
        draw.text((width - pad - draw.textlength(name, font=self._label_font), y + 1), name,
                  fill=(140, 140, 140), font=self._label_font)
        return np.asarray(img)
