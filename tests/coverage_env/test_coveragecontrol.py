"""CoverageControl's large-world task: communication range, square sensor, explored maps, its
density, the registered ``coverage_env/CoverageControl-v0`` and the three CVT baselines, each
checked against an independent reference (scipy's Delaunay, per-pixel and per-row brute force,
a recomputation of the explored maps from the trajectory)."""

from __future__ import annotations

import math
import os
import warnings

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import gymnasium
import numpy as np
import pettingzoo
import pytest
from scipy.spatial import Delaunay
from scipy.special import erf

import coverage_env  # noqa: F401  (registers the ids)
from coverage_env.config import CoverageConfig
from coverage_env.coveragecontrol import FIELDS, coveragecontrol_cost
from coverage_env.density import GaussianMixture, row_tables
from coverage_env.domain import Domain
from coverage_env.env import CoverageEnv
from coverage_env.geometry import cell_moments
from coverage_env.sim import CoverageSim
from policies import CentralizedCVT, ClairvoyantCVT, DecentralizedCVT, Policy
from policies.cvt import cvt_actions
from reference import row_intervals

CC_ID = "coverage_env/CoverageControl-v0"
INF = math.inf


def small_cc(**changes):
    """A CoverageControl-like world small enough for tests: 128², 6 robots, sensor 16, window 48."""
    fields = dict(width=128.0, length=128.0, n_robots=6, n_peaks=6, sigma_range=(6.0, 9.0), sensor_size=16.0,
                  comm_radius=40.0, local_map_size=48.0, max_speed=3.0, max_cycles=40)
    fields.update(changes)
    return CoverageConfig.coveragecontrol(**fields)


def exact_row_integral(values, edges, low, high):
    """∫_low^high of the piecewise-constant row `values` (pixel edges `edges`), and of y · it."""
    out0 = out1 = 0.0
    for j in range(len(values)):
        a, b = max(low, edges[j]), min(high, edges[j + 1])
        if a < b:
            out0 += values[j] * (b - a)
            out1 += values[j] * 0.5 * (b * b - a * a)
    return out0, out1


# ------------------------------------------------------------------ config
@pytest.mark.parametrize("bad", [
    dict(comm_radius=0.0), dict(comm_radius=float("nan")), dict(sensor="round"), dict(sensor="square"),
    dict(sensor_size=4.0), dict(memory=True), dict(memory=1, sensor="square", sensor_size=2.0),
    dict(unknown_importance=-1.0), dict(local_map_size=0.0), dict(peak_range=(2.0, 1.0)), dict(truncation=2.0),
    dict(truncation=0.0, peak_range=(1.0, 2.0)), dict(start="corner"),
    dict(memory=True, sensor="square", sensor_size=0.3),
    dict(memory=True, sensor="square", sensor_size=2.0, domain=np.array([[0, 0], [8, 0], [0, 8.0]])),
])
def test_new_fields_are_validated(bad):
    with pytest.raises(ValueError, match="CoverageConfig"):
        CoverageConfig(**bad)


def test_preset_is_coveragecontrol_parameters_and_round_trips_through_json():
    config = CoverageConfig.coveragecontrol()
    for name, value in FIELDS.items():
        assert getattr(config, name) == value, name
    assert (config.width, config.n_robots, config.sensor_size, config.comm_radius, config.max_cycles) == (
        1024.0, 32, 64.0, 128.0, 600)
    assert CoverageConfig.from_json(config.to_json()) == config
    assert CoverageConfig.from_json(CoverageConfig().to_json()) == CoverageConfig()


# ------------------------------------------------------------------ communication graph
def test_comm_graph_is_delaunay_filtered_by_length():
    rng = np.random.default_rng(3)
    for trial in range(4):
        config = CoverageConfig(width=128.0, length=128.0, resolution=1.0, n_robots=24, comm_radius=35.0,
                                start="uniform", n_peaks=4, sigma_range=(10.0, 20.0))
        sim = CoverageSim(config)
        sim.reset(seeds=[trial])
        p = sim.positions[0]
        expected = np.zeros((24, 24), dtype=bool)
        for simplex in Delaunay(p).simplices:
            for a in range(3):
                i, j = simplex[a], simplex[(a + 1) % 3]
                expected[i, j] = expected[j, i] = True
        expected &= np.linalg.norm(p[:, None] - p[None], axis=-1) < 35.0
        np.testing.assert_array_equal(sim.moments.adjacency[0], expected)
        unlimited = CoverageSim(config.replace(comm_radius=INF))
        unlimited.reset(seeds=[trial])
        assert (unlimited.moments.adjacency[0] >= sim.moments.adjacency[0]).all()
        sim.step(rng.normal(size=(1, 24, 2)))


def test_comm_radius_reaches_graph_infos_and_dict_observations():
    env = CoverageEnv(width=64.0, length=64.0, resolution=1.0, n_robots=10, comm_radius=12.0, obs_mode="dict",
                      sensing_radius=8.0, sigma_range=(5.0, 8.0))
    observations, infos = env.reset(seed=4)
    p = env.positions
    edges, weights = env.graph()
    assert edges.size and (np.linalg.norm(p[edges[0]] - p[edges[1]], axis=-1) < 12.0).all()
    for i, agent in enumerate(env.agents):
        assert (np.linalg.norm(infos[agent]["displacements"], axis=-1) < 12.0).all()
        assert observations[agent]["neighbour_mask"].sum() == min(len(infos[agent]["neighbours"]), 6)


# ------------------------------------------------------------------ square sensor
def _square_reference(positions, phi, domain, half):
    """Per-row brute force: the whole Voronoi cell's row interval (reference.row_intervals) cut by
    the square's, φ integrated exactly along the row. Returns mass, centroid."""
    h = domain.resolution
    x0, y0, _, _ = domain.bounds
    nx, ny = domain.shape
    xk = x0 + (np.arange(nx) + 0.5) * h
    edges = y0 + np.arange(ny + 1) * h
    low, high = row_intervals(positions, domain, INF)
    mass, centroid = np.zeros(len(positions)), positions.copy()
    for i, (px, py) in enumerate(positions):
        m0 = mx = my = 0.0
        for k in np.flatnonzero(np.abs(xk - px) <= half):
            a, b = max(low[1, i, k], py - half, edges[0]), min(high[1, i, k], py + half, edges[-1])
            if a < b:
                f0, f1 = exact_row_integral(phi[k], edges, a, b)
                m0, mx, my = m0 + f0 * h, mx + xk[k] * f0 * h, my + f1 * h
        mass[i] = m0
        if m0 > 0:
            centroid[i] = mx / m0, my / m0
    return mass, centroid


def test_square_sensor_moments_match_row_and_pixel_brute_force():
    domain = Domain.rectangle(40.0, 30.0, 0.5)
    rng = np.random.default_rng(8)
    phi = GaussianMixture.random(domain, 5, (2.0, 5.0), rng).rasterize(domain)
    tables = row_tables(phi, domain)[None]
    for trial in range(3):
        positions = domain.sample(rng, 7)
        half = 4.0 + trial
        moments = cell_moments(positions, tables, domain.origin, domain.resolution, half, square=True)
        mass, centroid = _square_reference(positions, phi, domain, half)
        np.testing.assert_allclose(moments.mass, mass, rtol=1e-9, atol=1e-13)
        np.testing.assert_allclose(moments.centroid, centroid, rtol=1e-9, atol=1e-9)
        # per-pixel labelling (nearest robot, centre inside the square), within its rounding bound
        q = domain.pixel_centres().reshape(-1, 2)
        w = phi.reshape(-1) * domain.resolution**2
        owner = np.argmin(((q[:, None] - positions[None]) ** 2).sum(-1), axis=1)
        for i in range(7):
            inside = (owner == i) & (np.abs(q - positions[i]).max(-1) <= half)
            bound = 2 * 2 * (2 * half / domain.resolution) * phi.max() * domain.resolution**2 / 2
            assert abs(w[inside].sum() - moments.mass[i]) <= bound
    # r = inf parity: the full-cell moments do not depend on the sensor
    disk = cell_moments(positions, tables, domain.origin, domain.resolution, 3.0)
    np.testing.assert_array_equal(disk.mass_full, moments.mass_full)
    np.testing.assert_array_equal(disk.cost, moments.cost)


def test_square_sensor_peaks_and_features_in_the_env():
    env = CoverageEnv(width=64.0, length=64.0, resolution=1.0, n_robots=5, sensor="square", sensor_size=10.0,
                      sigma_range=(3.0, 5.0))
    env.reset(seed=2)
    p, means = env.positions, env.oracle().mixture.means
    sensed = (np.abs(means[:, None] - p[None]).max(-1) <= 5.0).any(-1)
    assert env.peaks_covered() == pytest.approx(sensed.mean())
    assert env.observation_space("robot_0").contains(env._observations()["robot_0"])


# ------------------------------------------------------------------ density and cost
def test_coveragecontrol_raster_and_cost_match_independent_per_pixel_computation():
    config = CoverageConfig.coveragecontrol()
    sim = CoverageSim(config)
    sim.reset(seeds=[11])
    means, sigmas, weights = sim.means[0], sim.sigmas[0], sim.weights[0]
    assert (sigmas >= 40).all() and (sigmas <= 50).all()
    # independent raster: Σ_k w_k ∫_pixel N(μ_k, σ_k²), erf form, truncated at 2σ from the midpoint
    edges = np.arange(1025.0)
    centres = edges[:-1] + 0.5
    raw = np.zeros((1024, 1024))
    for (mx, my), s, w in zip(means, sigmas, weights):
        gx = np.diff(0.5 * erf((edges - mx) / (s * math.sqrt(2))))
        gy = np.diff(0.5 * erf((edges - my) / (s * math.sqrt(2))))
        near = (centres[:, None] - mx) ** 2 + (centres[None, :] - my) ** 2 <= (2 * s) ** 2
        raw += np.where(near, w * np.outer(gx, gy), 0.0)
    np.testing.assert_allclose(sim.density[0], raw / raw.sum(), rtol=1e-6, atol=1e-16)
    # independent cost: every pixel centre to its nearest robot, φ (d² + h²/6) h², in row chunks
    p = sim.positions[0]
    cost = 0.0
    phi = sim.density[0]
    for start in range(0, 1024, 128):
        qx, qy = np.meshgrid(centres[start:start + 128], centres, indexing="ij")
        d2 = (qx[..., None] - p[:, 0]) ** 2 + (qy[..., None] - p[:, 1]) ** 2
        cost += (phi[start:start + 128] * (d2.min(-1) + 1.0 / 6.0)).sum()
    assert -sim.reward[0] == pytest.approx(cost, rel=2e-4)
    assert coveragecontrol_cost(sim.reward[0], raw / raw.max()) == pytest.approx(cost * (raw / raw.max()).sum(), rel=2e-4)
    # uniform start over the whole world
    assert p.min() >= 0 and p.max() <= 1024 and np.ptp(p[:, 0]) > 256


# ------------------------------------------------------------------ explored maps
def _window(p, pixels, shape):
    """CoverageControl's window (independently): round half up, ± pixels / 2, clipped."""
    gx, gy = int(math.floor(p[0] + 0.5)), int(math.floor(p[1] + 0.5))
    half = pixels // 2
    return slice(max(0, gx - half), min(shape[0], gx + half)), slice(max(0, gy - half), min(shape[1], gy + half))


def test_explored_maps_equal_the_union_of_sensed_windows_after_random_walks():
    config = small_cc(n_robots=5, max_speed=4.0)
    sim = CoverageSim(config, n_envs=3)
    sim.reset(seeds=[0, 1, 2])
    rng = np.random.default_rng(0)
    masks = np.zeros((3, 5, 128, 128), dtype=bool)
    for t in range(61):
        for b in range(3):
            for i in range(5):
                masks[b, i][_window(sim.positions[b, i], 16, (128, 128))] = True
        for b in range(3):
            for i in range(5):
                np.testing.assert_array_equal(sim.explored_mask(b, i), masks[b, i])
            np.testing.assert_array_equal(sim.explored_mask(b), masks[b].any(0))
        sim.step(rng.normal(size=(3, 5, 2)) * 4.0)
    assert sim.explored.shape[-2] >= 4 and sim.explored_counts.max() >= 2  # runs were merged and split
    # a partial reset clears only that environment's maps
    for i in range(5):
        masks[0, i][_window(sim.positions[0, i], 16, (128, 128))] = True
    sim.reset(seeds=[7], env_indices=[1])
    assert sim.explored_mask(1, 0).sum() <= 16 * 16 and sim.explored_mask(0).sum() == masks[0].any(0).sum()


def _local_reference(sim, b, i, explored_map):
    """Robot i's local cell on `explored_map` by brute force: the robots within comm range, the
    window's Domain, reference.row_intervals, exact row integrals."""
    config = sim.config
    p = sim.positions[b]
    known = [j for j in range(len(p)) if j == i or np.linalg.norm(p[j] - p[i]) < config.comm_radius]
    xs, ys = _window(p[i], int(config.local_map_size), sim.domain.shape)
    window = Domain((float(xs.start), float(ys.start)), 1.0, np.ones((xs.stop - xs.start, ys.stop - ys.start), bool),
                    np.zeros((4, 2)))
    low, high = row_intervals(p[known], window, INF)
    rank = known.index(i)
    values = explored_map[xs, ys]
    edges = ys.start + np.arange(values.shape[1] + 1.0)
    m0 = mx = my = 0.0
    for k in range(values.shape[0]):
        f0, f1 = exact_row_integral(values[k], edges, max(low[1, rank, k], edges[0]), min(high[1, rank, k], edges[-1]))
        m0, mx, my = m0 + f0, mx + (xs.start + k + 0.5) * f0, my + f1
    return m0, (mx / m0, my / m0) if m0 > 0 else None


@pytest.mark.parametrize("unknown", [0.0, 0.3])
def test_memory_features_are_the_local_cell_on_the_own_explored_map(unknown):
    sim = CoverageSim(small_cc(unknown_importance=unknown), n_envs=2)
    sim.reset(seeds=[5, 6])
    rng = np.random.default_rng(1)
    for _ in range(15):
        sim.step(rng.normal(size=(2, 6, 2)) * 3.0)
    mass, centroid = sim.map_moments
    features = sim.features()
    checked = 0
    for b in range(2):
        for i in range(6):
            explored_map = sim.explored_map(b, i)
            np.testing.assert_array_equal(explored_map == unknown * sim.density[b].max(), ~sim.explored_mask(b, i)
                                          | (sim.density[b] == unknown * sim.density[b].max()))
            ref_mass, ref_centroid = _local_reference(sim, b, i, explored_map)
            assert mass[b, i] == pytest.approx(ref_mass, rel=1e-9, abs=1e-15)
            if ref_centroid is not None and ref_mass > 1e-6:
                np.testing.assert_allclose(centroid[b, i], ref_centroid, rtol=1e-9)
                np.testing.assert_allclose(features[b, i, :2], sim.positions[b, i] - ref_centroid, rtol=1e-5, atol=1e-3)
                checked += 1
    assert checked >= 6


def test_a_cell_without_mass_goes_to_the_mean_of_its_polygon_vertices():
    density = np.zeros((128, 128))
    density[:8, :8] = 1.0  # mass only in a corner no robot senses
    sim = CoverageSim(small_cc(n_robots=1, density=density, local_map_size=None))
    sim.reset(positions=np.array([[100.0, 40.0]]))
    mass, centroid = sim.map_moments
    assert mass[0, 0] == 0.0
    np.testing.assert_allclose(centroid[0, 0], (64.0, 64.0))  # the domain's four corners
    sim2 = CoverageSim(small_cc(n_robots=2, density=density, local_map_size=None, comm_radius=INF))
    sim2.reset(positions=np.array([[100.0, 40.0], [100.0, 80.0]]))
    _, c_true = sim2.true_map_moments()
    np.testing.assert_allclose(c_true[0, 1], ((128 + 128 + 0 + 0) / 4, (60 + 60 + 128 + 128) / 4))


def test_state_bytes_of_the_coveragecontrol_task():
    sim = CoverageSim(CoverageConfig.coveragecontrol())
    sim.reset(seeds=[0])
    sizes = sim.state_bytes()
    memory = sizes["explored"] + sizes["explored_counts"] + sizes["union_explored"] + sizes["union_counts"]
    assert memory < 2**21  # < 2 MiB of explored-map state, vs 32 x 1024² x 4 B = 128 MiB of float32 maps
    assert sizes["explored"] == 32 * 1024 * 4 * 2 * 2


# ------------------------------------------------------------------ registered task
def test_coveragecontrol_v0_is_registered_with_pettingzoo_and_gymnasium():
    par = pettingzoo.make("parallel", CC_ID)
    assert par.config == CoverageConfig.coveragecontrol()
    assert pettingzoo.make("aec", CC_ID, n_robots=4).unwrapped.config.n_robots == 4
    gym_env = gymnasium.make(CC_ID, n_robots=6)
    assert gym_env.unwrapped.config.memory and gym_env.observation_space.shape == (18,)
    vec = gymnasium.make_vec(CC_ID, num_envs=2, n_robots=3)
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (2, 9)


def test_upstream_checkers_pass_for_the_new_task():
    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import parallel_api_test

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        parallel_api_test(pettingzoo.make("parallel", CC_ID, max_cycles=30), num_cycles=30)
        parallel_api_test(CoverageEnv(config=small_cc(obs_mode="dict")), num_cycles=40)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gymnasium.make(CC_ID, max_cycles=20).unwrapped, skip_render_check=True)
    # The one advisory left: Gymnasium recommends a [-1, 1] action box; this task's actions are
    # displacements up to CoverageControl's speed 5, as the paper's are up to max_speed.
    found = [str(w.message) for w in caught if "gymnasium" in w.filename and "symmetric and normalized" not in str(w.message)]
    assert not found, found


# ------------------------------------------------------------------ baselines
@pytest.mark.parametrize("policy_class", [DecentralizedCVT, CentralizedCVT, ClairvoyantCVT])
def test_cvt_baselines_follow_the_protocol_and_agree_batched(policy_class):
    policy = policy_class()
    assert isinstance(policy, Policy)
    config = small_cc(max_cycles=12)
    env = CoverageEnv(config=config)
    observations, infos = env.reset(seed=3)
    policy.reset(env)
    singles = []
    while env.agents:
        actions = policy.act(observations, infos)
        singles.append(np.stack([actions[a] for a in env.possible_agents]))
        observations, _, _, _, infos = env.step(actions)
    sim = CoverageSim(config, n_envs=2)
    sim.reset(seeds=[3, 4])
    policy.reset_batch(sim)
    for t in range(12):
        actions = policy.act_batch(sim)
        np.testing.assert_array_equal(actions[0], singles[t])
        assert (np.linalg.norm(actions, axis=-1) <= config.max_speed * (1 + 1e-6)).all()
        sim.step(actions)


def test_cvt_goals_are_the_documented_centroids():
    sim = CoverageSim(small_cc(comm_radius=INF, local_map_size=None))
    sim.reset(seeds=[9])
    rng = np.random.default_rng(2)
    for _ in range(10):
        sim.step(rng.normal(size=(1, 6, 2)) * 3)
    # ClairvoyantCVT: the true-density centroid of the whole cell (where it has mass)
    _, goal = sim.true_map_moments()
    heavy = sim.moments.mass_full > 1e-9
    np.testing.assert_allclose(goal[heavy], sim.moments.centroid_full[heavy], rtol=1e-9)
    clairvoyant = ClairvoyantCVT()
    clairvoyant.reset_batch(sim)
    np.testing.assert_array_equal(clairvoyant.act_batch(sim), cvt_actions(goal - sim.positions, sim.config.max_speed))
    # Centralized = decentralized when every robot knows every other and the union is each map: a
    # sensor as large as the world makes every robot's explored map the whole world at once
    seeing = CoverageSim(small_cc(comm_radius=INF, local_map_size=None, sensor_size=256.0))
    seeing.reset(seeds=[9])
    everything = seeing.union_map_moments()[1]
    _, own = seeing.map_moments
    for i in range(6):
        assert np.array_equal(seeing.explored_mask(0, i), seeing.explored_mask(0))
        np.testing.assert_allclose(own[0, i], everything[0, i], rtol=1e-9)
    decentralized, centralized = DecentralizedCVT(), CentralizedCVT()
    for policy in (decentralized, centralized):
        policy.reset_batch(seeing)
    np.testing.assert_allclose(decentralized.act_batch(seeing), centralized.act_batch(seeing), atol=1e-4)
    with pytest.raises(ValueError, match="memory"):
        DecentralizedCVT().reset_batch(CoverageSim(CoverageConfig()))


def test_batched_explored_moments_and_graph_equal_single_envs_bit_for_bit():
    """B = 5 takes the threaded paths of the explored-map moments, one B = 1 sim per env the serial
    ones; a partial reset of two envs recomputes only theirs."""
    seeds = [30, 31, 32, 33, 34]
    batched = CoverageSim(small_cc(), n_envs=5)
    batched.reset(seeds=seeds)
    singles = [CoverageSim(small_cc(), n_envs=1) for _ in seeds]
    for sim, seed in zip(singles, seeds):
        sim.reset(seeds=[seed])
    rng = np.random.default_rng(0)
    for t in range(12):
        actions = rng.normal(size=(5, 6, 2)) * 3.0
        batched.step(actions)
        for b, sim in enumerate(singles):
            sim.step(actions[b:b + 1])
        if t == 5:
            batched.reset(seeds=[40, 41], env_indices=[1, 3])
            for b, seed in ((1, 40), (3, 41)):
                singles[b].reset(seeds=[seed])
        for b, sim in enumerate(singles):
            assert np.array_equal(batched.map_moments[0][b], sim.map_moments[0][0])
            assert np.array_equal(batched.map_moments[1][b], sim.map_moments[1][0])
            assert np.array_equal(batched.moments.adjacency[b], sim.moments.adjacency[0])
            assert np.array_equal(batched.features()[b], sim.features()[0])


def test_robots_spread_over_threads_give_the_serial_results_bit_for_bit(monkeypatch):
    """The kernels that spread one large configuration's robots over threads (the moments, the
    explored-map moments, the local maps) compute every robot as the serial loop does: the same
    trajectory either way. Three strides force the threaded code whatever the machine's cores."""
    from coverage_env import geometry

    def trajectory(threads):
        monkeypatch.setattr(geometry.dispatch, "_spread_threads", lambda robot_rows: threads)
        sim = CoverageSim(small_cc(n_robots=7, obs_mode="maps", obs_map_size=16), n_envs=2)
        sim.reset(seeds=[50, 51])
        rng = np.random.default_rng(1)
        out = []
        for t in range(8):
            sim.step(rng.normal(size=(2, 7, 2)) * 3.0)
            if t == 4:
                sim.reset(seeds=[52], env_indices=[0])
            out += [sim.positions.copy(), sim.features(), sim.map_observations(), sim.moments.cost.copy(),
                    sim.moments.adjacency.copy(), *sim.union_map_moments(),
                    *[cell_moments(sim.positions[b], sim.tables[b:b + 1], sim.domain.origin, sim.domain.resolution,
                                   sim.sensor_reach, square=True).centroid for b in range(2)]]
        return out

    serial = trajectory(1)
    for threads in (2, 3):
        spread = trajectory(threads)
        assert all(np.array_equal(a, b) for a, b in zip(serial, spread))


def test_clairvoyant_cvt_beats_decentralized_on_a_short_episode():
    costs = {}
    for policy in (ClairvoyantCVT(), DecentralizedCVT(), CentralizedCVT()):
        sim = CoverageSim(small_cc(max_cycles=40), n_envs=4)
        sim.reset(seeds=[20, 21, 22, 23])
        policy.reset_batch(sim)
        total = 0.0
        while not sim.truncated().all():
            total += -sim.step(policy.act_batch(sim)).mean()
        costs[type(policy).__name__] = total
    assert costs["ClairvoyantCVT"] < costs["DecentralizedCVT"]
    assert costs["ClairvoyantCVT"] < costs["CentralizedCVT"]


# ------------------------------------------------------------------ map observations
def test_rows_compare_by_their_runs_inside_the_window():
    from coverage_env.geometry.local_maps import _equal_rows

    runs = np.zeros((4, 3, 2), dtype=np.int16)
    counts = np.array([2, 1, 2, 1], dtype=np.int16)
    runs[0, :2] = [(0, 5), (10, 20)]   # a run left of the window [8, 30), then [10, 20)
    runs[1, :1] = [(10, 20)]           # the same inside the window
    runs[2, :2] = [(0, 5), (10, 21)]
    runs[3, :1] = [(9, 20)]            # [9, 20) starts inside the window too: different
    assert _equal_rows(runs, counts, 0, 1, 8, 30) and _equal_rows(runs, counts, 1, 0, 8, 30)
    assert _equal_rows(runs, counts, 0, 0, 8, 30)
    assert not _equal_rows(runs, counts, 0, 2, 8, 30) and not _equal_rows(runs, counts, 1, 3, 8, 30)
    assert _equal_rows(runs, counts, 0, 2, 8, 20) and _equal_rows(runs, counts, 1, 3, 10, 30)


@pytest.mark.parametrize("unknown", [0.0, 0.5])
def test_map_observations_equal_an_independent_rasterization(unknown):
    config = small_cc(obs_mode="maps", obs_map_size=8, unknown_importance=unknown)
    sim = CoverageSim(config, n_envs=2)
    sim.reset(seeds=[1, 2])
    rng = np.random.default_rng(4)
    for _ in range(12):
        sim.step(rng.normal(size=(2, 6, 2)) * 3.0)
    maps = sim.map_observations()
    assert maps.shape == (2, 6, 5, 8, 8) and maps.dtype == np.float32
    window, size = 48, 8
    for b in range(2):
        peak = sim.density[b].max()
        for i in range(6):
            # channels 0, 3, 4: pad the dense maps with zeros, cut the window, average blocks
            padded = np.zeros((128 + 2 * window, 128 + 2 * window))
            padded[window:-window, window:-window] = sim.explored_map(b, i) / peak
            sensed = np.zeros_like(padded)
            sensed[window:-window, window:-window] = sim.explored_mask(b, i)
            world = np.zeros_like(padded)
            world[window:-window, window:-window] = 1.0
            gx, gy = (int(math.floor(v + 0.5)) - window // 2 + window for v in sim.positions[b, i])
            cut = padded[gx:gx + window, gy:gy + window].reshape(size, 6, size, 6).mean(axis=(1, 3))
            outside = 1 - world[gx:gx + window, gy:gy + window].reshape(size, 6, size, 6).mean(axis=(1, 3))
            np.testing.assert_allclose(maps[b, i, 0], cut, rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(maps[b, i, 3], outside, atol=1e-6)
            share = sensed[gx:gx + window, gy:gy + window].reshape(size, 6, size, 6).mean(axis=(1, 3))
            np.testing.assert_allclose(maps[b, i, 4], share, atol=1e-6)
            assert 0 < maps[b, i, 4].max() <= 1
            # channels 1, 2: every robot within range, by CoverageControl's formula
            expected = np.zeros((2, size, size))
            for j in range(6):
                delta = sim.positions[b, j] - sim.positions[b, i]
                if j != i and np.linalg.norm(delta) < config.comm_radius:
                    cx, cy = np.rint(delta * size / (2 * config.comm_radius) + size / 2 - 0.5).astype(int)
                    expected[:, cx, cy] += delta / config.comm_radius
            np.testing.assert_allclose(maps[b, i, 1:3], expected, atol=1e-6)


def test_map_observations_refuse_a_window_of_partial_blocks():
    """A memory config outside obs_mode="maps" need not have a window of whole blocks; asking its
    sim for map observations is then an error, not a write past the pooled maps."""
    sim = CoverageSim(small_cc(), n_envs=1)  # a 48-pixel window, obs_map_size 32
    sim.reset(seeds=[0])
    with pytest.raises(ValueError, match="window=48 pixels is not a multiple of pooled=32"):
        sim.map_observations()
    sim.step(np.zeros((1, 6, 2)))  # the sim is unharmed


def test_maps_observation_mode_passes_the_checkers():
    from pettingzoo.test import parallel_api_test

    env = CoverageEnv(config=small_cc(obs_mode="maps", obs_map_size=16, max_cycles=15))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        parallel_api_test(env, num_cycles=20)
        parallel_api_test(pettingzoo.make("parallel", CC_ID, obs_mode="maps", max_cycles=5), num_cycles=5)
    observations, _ = env.reset(seed=0)
    space = env.observation_space("robot_0")
    assert all(space.contains(o) for o in observations.values())
    with pytest.raises(ValueError, match="obs_mode"):
        CoverageConfig(obs_mode="maps")
    with pytest.raises(ValueError, match="obs_map_size"):
        small_cc(obs_mode="maps", obs_map_size=7)


def test_paper_config_json_is_unchanged_by_the_new_fields():
    assert list(CoverageConfig().to_json()) == [
        "width", "length", "domain", "resolution", "n_robots", "sensing_radius", "max_speed", "max_cycles", "n_peaks",
        "sigma_range", "density", "init_spread", "reward_mode", "obs_mode", "max_neighbours", "edge_scale"]
    changed = CoverageConfig(comm_radius=3.0)
    assert changed.to_json()["comm_radius"] == 3.0 and CoverageConfig.from_json(changed.to_json()) == changed


# ------------------------------------------------------------------ the evaluation command
@pytest.mark.slow
def test_coveragecontrol_benchmark_writes_a_checksummed_test_set_and_its_tables(tmp_path):
    import argparse
    import json

    from benchmarks import coveragecontrol
    from coverage_env.files import sha256_file

    parser = argparse.ArgumentParser()
    coveragecontrol.add_arguments(parser)
    args = parser.parse_args(["--worlds", "3", "--steps", "4", "--batch", "2", "--out", str(tmp_path / "out"),
                              "--no-progress"])
    results = coveragecontrol.run(args)
    summary = results["summary"]
    assert set(summary) == {"ClairvoyantCVT", "CentralizedCVT", "DecentralizedCVT"}
    clairvoyant, decentralized = (np.array(results["costs"][name]) for name in ("ClairvoyantCVT", "DecentralizedCVT"))
    row = summary["DecentralizedCVT"]
    assert row["horizon_ratio_mean"] == pytest.approx((decentralized.mean(1) / clairvoyant.mean(1)).mean())
    assert row["final_ratio_mean"] == pytest.approx((decentralized[:, -1] / clairvoyant[:, -1]).mean())
    for name in ("results.json", "results.md", "normalized_cost.csv", "summary.csv", "normalized_cost.png"):
        assert (tmp_path / "out" / name).stat().st_size > 0
    costs = np.array(json.loads((tmp_path / "out" / "results.json").read_text())["costs"]["DecentralizedCVT"])
    assert costs.shape == (3, 5) and (costs > 0).all()
    # the test set is reused (verified) on a second run, and refused once tampered with
    again = coveragecontrol.run(args)
    assert again["costs"] == results["costs"]
    manifest_path = tmp_path / "out" / "test_set" / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["worlds_sha256"] = "0" * 64
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="sha256"):
        coveragecontrol.run(args)
    # a world whose regenerated raster is not the manifest's is refused too
    manifest = json.loads(manifest_path.read_text())
    manifest["worlds_sha256"] = sha256_file(tmp_path / "out" / "test_set" / "worlds.npz")
    manifest["raster_sha256"][0] = "0" * 64
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="does not regenerate"):
        coveragecontrol.run(args)
