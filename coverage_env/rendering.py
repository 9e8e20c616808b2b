"""Frames of a `CoverageEnv`: rgb_array images, a pygame window, and episode GIFs.

A frame shows, from back to front:

* the importance density φ as a heatmap, linear in φ (white = 0, dark blue = the episode's maximum);
* the (Euclidean) Voronoi partition of the robots as thin dark lines, clipped to the raster's box;
* pixels outside the domain's mask in grey (hiding the lines there), the domain's outline in black;
* each robot's sensing disk (thin circle in its colour; omitted when the radius is infinite);
* each robot's trail since `reset` and the robot itself (filled dot in its colour);
* a caption bar below the map: step, coverage reward J and the fraction of peaks covered.

Orientation: a domain whose y-extent exceeds its x-extent (the default 8 x 40 rectangle) is drawn
rotated a quarter turn clockwise, y running to the right and x running down, so that frames are
landscape; any other domain is drawn with x to the right and y up. The longer side of the map is
`long_side` pixels (default 1000), so the default domain gives a 200 x 1000 map plus a 22-pixel
caption: frames of shape (222, 1000, 3).

Drawing uses pygame-ce and GIFs imageio (both in ``pip install "coverage_env[render]"``),
imported on first use; "rgb_array" frames are drawn offscreen and need no display.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from coverage_env.extras import require
from coverage_env.geometry import cell_polygons

RENDER_MODES = ("human", "rgb_array")
CAPTION_HEIGHT = 22

_DENSITY_ANCHORS = np.array(
    [[255, 255, 255], [222, 235, 247], [158, 202, 225], [66, 146, 198], [33, 113, 181], [8, 48, 107]], dtype=float
)
_OUTSIDE = (150, 150, 150)
_INK = (20, 20, 20)
_VORONOI = (60, 60, 60)
_CAPTION_BACKGROUND = (245, 245, 245)
_COLORKEY = (255, 0, 255)
#: Robot colours (tab10 with its blue and grey, which the heatmap and lines use, replaced), cycled.
ROBOT_COLOURS = (
    (214, 39, 40), (255, 127, 14), (44, 160, 44), (148, 103, 189), (140, 86, 75),
    (227, 119, 194), (188, 189, 34), (23, 190, 207), (184, 134, 11), (0, 0, 0),
)  # fmt: skip


def _density_lut() -> np.ndarray:
    """(257, 3) uint8 colour table: 256 heatmap levels of φ, then the outside-the-domain grey."""
    ramp = np.linspace(0.0, len(_DENSITY_ANCHORS) - 1, 256)
    channels = [np.interp(ramp, np.arange(len(_DENSITY_ANCHORS)), _DENSITY_ANCHORS[:, c]) for c in range(3)]
    return np.vstack([np.stack(channels, axis=-1), _OUTSIDE]).round().astype(np.uint8)


class Renderer:
    """Draws frames of a `CoverageEnv` (see the module docstring for what a frame shows).

    Args:
        mode: "rgb_array" (`render` returns an (H, W, 3) uint8 frame) or "human" (`render`
            shows the frame in a pygame window, ticking a clock at `fps`, and returns None).
        fps: frames per second of the "human" window.
        long_side: length in pixels of the map's longer side.
    """

    def __init__(self, mode: str, fps: int, long_side: int = 1000) -> None:
        if mode not in RENDER_MODES:
            raise ValueError(f"render mode {mode!r}: must be one of {RENDER_MODES}")
        self.mode = mode
        self.fps = fps
        self.long_side = long_side
        self._pygame = require("pygame")
        self._pygame.font.init()
        self._font = self._pygame.font.Font(None, 20)
        self._lut = _density_lut()
        self._domain = None
        self._window = None
        self._clock = None

    def render(self, env: Any) -> np.ndarray | None:
        """Draw the current state of `env`; the frame for "rgb_array", None for "human"."""
        pygame = self._pygame
        if env.sim.domain is not self._domain:
            self._layout(env.sim.domain)
        surface = self._frame
        map_width, map_height = self._map_size
        density = env.sim.density[0]
        if not np.array_equal(density, self._density):
            self._paint_density(density)
        surface.blit(self._heatmap, (0, 0))
        positions = env.positions
        for cell in cell_polygons(positions, env.sim.domain.bounds):
            if cell is not None:
                pygame.draw.aalines(surface, _VORONOI, True, self._to_screen(cell).tolist())
        if self._overlay is not None:
            surface.blit(self._overlay, (0, 0))
        outline = np.clip(self._to_screen(env.sim.domain.outline), 0, [map_width - 1, map_height - 1])
        pygame.draw.lines(surface, _INK, True, outline.tolist(), 2)
        self._draw_robots(surface, positions, np.asarray(env.trails), env.config)
        self._draw_caption(surface, env)
        if self.mode == "rgb_array":
            return pygame.surfarray.pixels3d(surface).transpose(1, 0, 2).copy()
        if self._window is None:
            pygame.display.init()
            pygame.display.set_caption(env.metadata.get("name", "coverage"))
            self._window = pygame.display.set_mode(surface.get_size())
            self._clock = pygame.time.Clock()
        self._window.blit(surface, (0, 0))
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.fps)
        return None

    def close(self) -> None:
        """Close the "human" window, if one was opened."""
        if self._window is not None:
            self._pygame.display.quit()
            self._window = None
            self._clock = None

    # ------------------------------------------------------------ layout
    def _layout(self, domain: Any) -> None:
        """Screen geometry of `domain`: the world-to-pixel map, raster look-up and mask overlay."""
        pygame = self._pygame
        x0, y0, x1, y1 = domain.bounds
        scale = self.long_side / max(x1 - x0, y1 - y0)
        if y1 - y0 > x1 - x0:  # quarter turn clockwise: column <- y, row <- x
            self._matrix = np.array([[0.0, scale], [scale, 0.0]])
            self._offset = np.array([-scale * y0, -scale * x0])
            size = (round((y1 - y0) * scale), round((x1 - x0) * scale))
        else:  # column <- x, row <- -y
            self._matrix = np.array([[scale, 0.0], [0.0, -scale]])
            self._offset = np.array([-scale * x0, scale * y1])
            size = (round((x1 - x0) * scale), round((y1 - y0) * scale))
        self._scale = scale
        self._map_size = size
        columns, rows = np.meshgrid(np.arange(size[0]) + 0.5, np.arange(size[1]) + 0.5, indexing="ij")
        world = (np.stack([columns, rows], axis=-1) - self._offset) @ np.linalg.inv(self._matrix).T
        ix, iy = domain.pixel_index(world)
        self._raster_index = ix * domain.shape[1] + iy  # (width, height), surfarray layout
        self._frame = pygame.Surface((size[0], size[1] + CAPTION_HEIGHT))
        self._heatmap = pygame.Surface(size)
        self._density = None
        self._overlay = None
        if not domain.is_box:
            outside = ~domain.mask[ix, iy]
            overlay = np.where(outside[..., None], np.array(_OUTSIDE, np.uint8), np.array(_COLORKEY, np.uint8))
            self._overlay = pygame.Surface(size)
            pygame.surfarray.blit_array(self._overlay, overlay)
            self._overlay.set_colorkey(_COLORKEY)
        self._domain = domain

    def _to_screen(self, points: np.ndarray) -> np.ndarray:
        """(..., 2) world points -> (..., 2) pixel coordinates (column, row)."""
        return np.asarray(points, dtype=float) @ self._matrix.T + self._offset

    # ----------------------------------------------------------- drawing
    def _paint_density(self, density: np.ndarray) -> None:
        """Redraw the cached heatmap (φ changes only at reset, so most frames reuse it)."""
        peak = density.max()
        levels = np.zeros(density.shape, dtype=np.intp) if not peak > 0 else (density * (255.0 / peak)).astype(np.intp)
        levels[~self._domain.mask] = 256
        pixels = np.take(self._lut[levels.ravel()], self._raster_index, axis=0)
        self._pygame.surfarray.blit_array(self._heatmap, pixels)
        self._density = density.copy()

    def _draw_robots(self, surface: Any, positions: np.ndarray, trails: np.ndarray, config: Any) -> None:
        """Each robot's trail, its sensor (the disk of `sensing_radius`, or the square window of
        side `sensor_size`) and its marker."""
        pygame = self._pygame
        radius = config.sensing_radius
        screen = self._to_screen(positions)
        paths = self._to_screen(trails) if trails.ndim == 3 else screen[None]
        clip = surface.get_clip()
        surface.set_clip((0, 0, *self._map_size))
        for i, (column, row) in enumerate(screen):
            colour = ROBOT_COLOURS[i % len(ROBOT_COLOURS)]
            if config.sensor == "square":
                side = config.sensor_size * self._scale
                pygame.draw.rect(surface, colour, (column - side / 2, row - side / 2, side, side), 1)
            elif math.isfinite(radius) and radius > 0:
                pygame.draw.aacircle(surface, colour, (column, row), radius * self._scale, 1)
            if len(paths) > 1:
                pygame.draw.lines(surface, colour, False, paths[:, i].tolist(), 2)
        for i in reversed(range(len(screen))):  # lower indices on top, as they win ties
            pygame.draw.circle(surface, ROBOT_COLOURS[i % len(ROBOT_COLOURS)], screen[i].tolist(), 6)
            pygame.draw.circle(surface, _INK, screen[i].tolist(), 6, 1)
        surface.set_clip(clip)

    def _draw_caption(self, surface: Any, env: Any) -> None:
        map_width, map_height = self._map_size
        surface.fill(_CAPTION_BACKGROUND, (0, map_height, map_width, CAPTION_HEIGHT))
        text = f"step {int(env.sim.steps[0])}/{env.config.max_cycles}    J = {env.coverage_reward:.3f}"
        peaks = env.peaks_covered()
        if math.isfinite(peaks):
            text += f"    peaks covered {peaks:.0%}"
        label = self._font.render(text, True, _INK)
        surface.blit(label, (6, map_height + (CAPTION_HEIGHT - label.get_height()) // 2))


def save_gif(frames: Sequence[np.ndarray], path: str, fps: int = 8) -> None:
    """Write (H, W, 3) uint8 `frames` to an endlessly looping GIF at `path`, `fps` frames a second."""
    if len(frames) == 0:
        raise ValueError("save_gif needs at least one frame")
    iio = require("imageio.v3")
    iio.imwrite(path, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)


def record_episode(
    env: Any, policy: Any = None, path: str | None = None, seed: int | None = None, max_steps: int | None = None
) -> list[np.ndarray]:
    """Run one episode of `env` and return its frames (the reset state, then one per step).

    Args:
        env: a `CoverageEnv` built with ``render_mode="rgb_array"``.
        policy: an object of the policy protocol: ``policy.reset(env)`` is called after the env's
            reset and ``policy.act(observations, infos)`` must return ``{agent: action}``. None
            keeps every robot still (zero actions).
        path: where to write the episode as a GIF (at the env's ``render_fps``); None writes nothing.
        seed: seed of the env's reset.
        max_steps: stop after this many steps even if the episode has not ended.
    """
    if env.render_mode != "rgb_array":
        raise ValueError(
            f"record_episode needs an env built with render_mode='rgb_array', got render_mode={env.render_mode!r}"
        )
    observations, infos = env.reset(seed=seed)
    if policy is not None:
        policy.reset(env)
    frames = [env.render()]
    steps = 0
    while env.agents and (max_steps is None or steps < max_steps):
        if policy is None:
            actions = {agent: np.zeros(2, dtype=np.float32) for agent in env.agents}
        else:
            actions = policy.act(observations, infos)
        observations, _, _, _, infos = env.step(actions)
        frames.append(env.render())
        steps += 1
    if path is not None:
        save_gif(frames, path, fps=env.metadata["render_fps"])
    return frames
