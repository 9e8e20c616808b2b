"""Rendering: rgb_array frames, the human window (dummy SDL driver), GIFs and Voronoi cells."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pygame")

from coverage_env import coverage_v0
from coverage_env.domain import l_shaped_room
from coverage_env.env import CoverageEnv
from coverage_env.geometry import cell_polygons
from coverage_env.rendering import CAPTION_HEIGHT, Renderer, record_episode, save_gif


def _step(env: CoverageEnv) -> None:
    env.step({agent: np.array([0.5, 0.5]) for agent in env.agents})


def _frame(**fields) -> np.ndarray:
    env = CoverageEnv(render_mode="rgb_array", **fields)
    env.reset(seed=0)
    _step(env)
    frame = env.render()
    env.close()
    return frame


def test_default_frame_is_landscape_uint8_and_not_constant():
    frame = _frame()
    assert frame.shape == (200 + CAPTION_HEIGHT, 1000, 3)
    assert frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 10


def test_frame_changes_when_robots_move():
    env = CoverageEnv(render_mode="rgb_array")
    env.reset(seed=0)
    before = env.render()
    _step(env)
    after = env.render()
    assert not np.array_equal(before[:-CAPTION_HEIGHT], after[:-CAPTION_HEIGHT])
    env.reset(seed=0)
    assert np.array_equal(env.render(), before)


@pytest.mark.parametrize(
    "fields",
    [
        {"n_robots": 1},
        {"n_robots": 2},
        {"sensing_radius": math.inf},
        {"domain": l_shaped_room(), "width": 20, "length": 20},
        {"domain": l_shaped_room(), "width": 20, "length": 20, "n_robots": 2, "sensing_radius": math.inf},
    ],
    ids=["n1", "n2", "r_inf", "l_room", "l_room_n2_r_inf"],
)
def test_small_teams_infinite_radius_and_polygon_domains_render(fields):
    frame = _frame(**fields)
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert max(frame.shape[:2]) >= 1000
    assert frame.std() > 0


def test_heatmap_follows_the_raster_orientation():
    # default 8 x 40 rectangle drawn rotated: screen rows follow x, columns follow y (25 px / unit)
    density = np.full((80, 400), 1e-3)
    density[:20, 300:] = 1.0  # x in [0, 2], y in [30, 40]
    env = CoverageEnv(render_mode="rgb_array", n_robots=1, density=density, sensing_radius=1.0)
    env.reset(options={"positions": np.array([[6.0, 5.0]])})
    frame = env.render()
    hot, cold = frame[25, 900], frame[150, 500]
    assert hot.astype(int).sum() < 200  # dark blue
    assert cold.min() > 240  # white


def test_outside_of_non_convex_domain_is_grey():
    # the L-shaped room is square, drawn x right / y up; its notch is x, y in [10, 20]
    env = CoverageEnv(render_mode="rgb_array", domain=l_shaped_room(), width=20, length=20, n_robots=2)
    env.reset(seed=0, options={"positions": np.array([[2.0, 2.0], [4.0, 2.0]])})
    frame = env.render()
    assert frame.shape == (1000 + CAPTION_HEIGHT, 1000, 3)
    assert tuple(frame[250, 750]) == (150, 150, 150)  # (x, y) = (15, 15)
    assert tuple(frame[750, 750]) != (150, 150, 150)  # (x, y) = (15, 5), inside


def test_coincident_and_collinear_robots_render():
    env = CoverageEnv(render_mode="rgb_array", n_robots=4)
    env.reset(seed=0, options={"positions": np.array([[4.0, 10.0], [4.0, 10.0], [4.0, 20.0], [4.0, 30.0]])})
    assert env.render().shape == (200 + CAPTION_HEIGHT, 1000, 3)


def test_human_mode_with_dummy_video_driver(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = CoverageEnv(render_mode="human")
    env.reset(seed=0)  # renders
    _step(env)  # renders
    assert env.render() is None
    env.close()


def test_pettingzoo_render_test(monkeypatch):
    from pettingzoo.test import render_test

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    # render_test drives its env with the AEC API, so it gets the AEC form of CoverageEnv
    render_test(lambda render_mode=None: coverage_v0.env(render_mode=render_mode))


def test_renderer_rejects_unknown_mode():
    with pytest.raises(ValueError, match="render mode"):
        Renderer("ansi", fps=8)


def test_record_episode_writes_a_readable_gif(tmp_path):
    imageio = pytest.importorskip("imageio.v3")
    env = CoverageEnv(render_mode="rgb_array", max_cycles=4)
    path = tmp_path / "episode.gif"
    frames = record_episode(env, path=str(path), seed=0)
    assert len(frames) == 5  # the reset state and one frame per step
    gif = imageio.imread(path, index=None)
    assert gif.shape == (5, *frames[0].shape)


def test_record_episode_runs_a_policy_and_stops_at_max_steps(tmp_path):
    class Drift:
        def reset(self, env):
            self.resets = getattr(self, "resets", 0) + 1

        def act(self, observations, infos):
            return {agent: np.array([0.0, 1.0]) for agent in observations}

    policy = Drift()
    env = CoverageEnv(render_mode="rgb_array")
    frames = record_episode(env, policy, seed=1, max_steps=3)
    assert len(frames) == 4 and policy.resets == 1
    assert not np.array_equal(frames[0], frames[-1])
    assert len(env.trails) == 4


def test_record_episode_needs_rgb_array_mode():
    with pytest.raises(ValueError, match="rgb_array"):
        record_episode(CoverageEnv())


def test_save_gif_needs_frames(tmp_path):
    with pytest.raises(ValueError, match="at least one frame"):
        save_gif([], str(tmp_path / "empty.gif"))


def _area(polygon: np.ndarray) -> float:
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _inside(polygon: np.ndarray, point: np.ndarray, tolerance: float = 1e-9) -> bool:
    """Whether `point` lies in the convex `polygon` (either orientation, boundary included)."""
    edges = np.roll(polygon, -1, axis=0) - polygon
    offsets = point - polygon
    cross = edges[:, 0] * offsets[:, 1] - edges[:, 1] * offsets[:, 0]
    return bool(np.all(cross >= -tolerance) or np.all(cross <= tolerance))


@pytest.mark.parametrize(
    "positions",
    [
        [[1.0, 1.0]],
        [[1.0, 1.0], [3.0, 7.0]],
        [[1.0, 5.0], [2.0, 5.0], [3.0, 5.0], [4.0, 5.0]],  # collinear
        [[0.0, 0.0], [8.0, 40.0], [0.0, 40.0]],  # corners
        np.random.default_rng(7).uniform([0, 0], [8, 40], size=(60, 2)).tolist(),
    ],
    ids=["n1", "n2", "collinear", "corners", "random60"],
)
def test_voronoi_cells_tile_the_box(positions):
    bounds = (0.0, 0.0, 8.0, 40.0)
    cells = cell_polygons(np.array(positions), bounds)
    assert all(cell is not None for cell in cells)
    assert sum(_area(cell) for cell in cells) == pytest.approx(8.0 * 40.0)
    for q in np.random.default_rng(0).uniform([0, 0], [8, 40], size=(200, 2)):
        owner = int(np.argmin(np.linalg.norm(np.array(positions) - q, axis=-1)))
        assert _inside(cells[owner], q)


def test_voronoi_ties_go_to_the_lower_index():
    cells = cell_polygons(np.array([[2.0, 2.0], [5.0, 5.0], [2.0, 2.0]]), (0.0, 0.0, 8.0, 40.0))
    assert cells[2] is None
    assert _area(cells[0]) + _area(cells[1]) == pytest.approx(320.0)


def test_a_square_sensor_is_drawn_as_its_window():
    from coverage_env.rendering import ROBOT_COLOURS

    env = CoverageEnv(render_mode="rgb_array", width=20, length=20, resolution=0.5, n_robots=1, sensor="square",
                      sensor_size=8.0)
    env.reset(seed=0, options={"positions": np.array([[10.0, 10.0]])})
    frame = env.render()
    colour = np.array(ROBOT_COLOURS[0])

    def drawn(point):
        column, row = env._renderer._to_screen(np.array([point]))[0].astype(int)
        return bool((frame[row - 2:row + 3, column - 2:column + 3] == colour).all(axis=-1).any())

    assert all(drawn(corner) for corner in ([6.0, 6.0], [14.0, 6.0], [6.0, 14.0], [14.0, 14.0]))
    assert not drawn([10.0 + 4.0 * 0.5**0.5, 10.0 + 4.0 * 0.5**0.5])  # on the disk of the window's half side
