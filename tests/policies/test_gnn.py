"""The paper's GNN controller: equivariance, locality, ablation, the two policy paths, checkpoints."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

import coverage_env
import policies.gnn as gnn
from policies.gnn import (
    CoverageGNN,
    GNNConfig,
    GNNPolicy,
    load_checkpoint,
    save_checkpoint,
    shift_operator,
    shift_operator_from_neighbours,
)

torch.set_num_threads(1)


def make_model(seed: int = 0, **fields) -> CoverageGNN:
    torch.manual_seed(seed)
    model = CoverageGNN(GNNConfig(**fields)).double().eval()
    return model


def random_graph(n: int, rng: np.random.Generator, p: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    positions = rng.uniform(0, 10, size=(n, 2))
    adjacency = np.triu(rng.random((n, n)) < p, 1)
    adjacency = adjacency | adjacency.T
    return adjacency, positions


def path_graph(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    adjacency = np.zeros((n, n), dtype=bool)
    idx = np.arange(n - 1)
    adjacency[idx, idx + 1] = adjacency[idx + 1, idx] = True
    positions = np.stack([np.arange(n, dtype=float), rng.normal(0, 0.3, n)], axis=1)
    return adjacency, positions


def hop_distances(adjacency: np.ndarray, source: int) -> np.ndarray:
    n = len(adjacency)
    dist = np.full(n, np.inf)
    dist[source] = 0
    frontier, d = [source], 0
    while frontier:
        d += 1
        nxt = [j for i in frontier for j in np.flatnonzero(adjacency[i]) if dist[j] == np.inf]
        for j in nxt:
            dist[j] = d
        frontier = sorted(set(nxt))
    return dist


def features(n: int, rng: np.random.Generator) -> np.ndarray:
    return np.concatenate([rng.normal(0, 1, (n, 2)), rng.uniform(0, 0.2, (n, 1))], axis=1)


# ------------------------------------------------------------------------------------ config
def test_config_round_trip_and_validation():
    config = GNNConfig(
        k_hops=1, width=16, layers=3, mlp_hidden=8, activation="tanh", shift_scale=0.2, offset_scale=1.0, mass_scale=5.0
    )
    assert GNNConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
    assert GNNConfig() == GNNConfig(k_hops=2, layers=2, width=64, mlp_hidden=32, activation="relu", shift_scale=0.1)
    with pytest.raises(ValueError, match="unknown GNNConfig"):
        GNNConfig.from_dict({"hops": 2})
    # the former name of shift_scale, as the shipped checkpoints store it, still reads; both at once do not
    assert GNNConfig.from_dict({"edge_scale": 0.2}) == GNNConfig(shift_scale=0.2)
    with pytest.raises(ValueError, match="both 'edge_scale' and its new name 'shift_scale'"):
        GNNConfig.from_dict({"edge_scale": 0.2, "shift_scale": 0.2})
    # the map perception's sizes are the env's: the channel count is MAP_CHANNELS, the side obs_map_size's default
    from coverage_env import CoverageConfig
    from coverage_env.sim import MAP_CHANNELS
    assert (GNNConfig().map_channels, GNNConfig().map_size) == (MAP_CHANNELS, CoverageConfig().obs_map_size)
    with pytest.raises(ValueError, match="GNNConfig.map_channels=4: .*MAP_CHANNELS = 5"):
        GNNConfig(perception="cnn", map_channels=4)
    bads = ({"k_hops": -1}, {"width": 0}, {"activation": "gelu"}, {"shift_scale": 0.0}, {"mass_scale": math.inf}, {"layers": 1.5})
    for bad in bads:
        with pytest.raises(ValueError):
            GNNConfig(**bad)


def test_architecture_shapes():
    model = CoverageGNN(GNNConfig(k_hops=2, width=64, layers=2, mlp_hidden=32))
    shapes = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    assert shapes["filters.0.weight"] == (3, 3, 64)  # H_{1,k}: 3 x 64 for k = 0..2
    assert shapes["filters.1.weight"] == (3, 64, 64)
    assert shapes["filters.0.bias"] == (64,)
    assert shapes["decoder.0.weight"] == (32, 64) and shapes["decoder.2.weight"] == (2, 32)
    x = torch.randn(4, 7, 3)
    shift = torch.rand(4, 7, 7)
    assert model(x, shift).shape == (4, 7, 2)
    assert model(x[0], shift[0]).shape == (7, 2)


def test_forward_matches_explicit_polynomial():
    """z_l = σ(Σ_k S^k z H_k + b) with S^k formed explicitly, for a reference."""
    rng = np.random.default_rng(1)
    model = make_model(k_hops=2, width=8, layers=2, mlp_hidden=4)
    adjacency, positions = random_graph(6, rng, 0.5)
    shift = shift_operator(adjacency, positions, 0.3, dtype=torch.float64)
    x = torch.as_tensor(features(6, rng))
    z = x * model.feature_scale.double()
    for f in model.filters:
        total = sum(torch.linalg.matrix_power(shift, k) @ z @ f.weight[k] for k in range(3)) + f.bias
        z = torch.relu(total)
    expected = model.decoder(z)
    torch.testing.assert_close(model(x, shift), expected, rtol=1e-12, atol=1e-12)


def test_shift_operator_views_agree():
    rng = np.random.default_rng(2)
    adjacency, positions = random_graph(8, rng)
    shift = shift_operator(adjacency, positions, 0.1, dtype=torch.float64).numpy()
    dist = np.linalg.norm(positions[:, None] - positions[None], axis=-1)
    np.testing.assert_allclose(shift, np.where(adjacency, 0.1 * dist, 0.0), rtol=1e-12)
    assert (shift[~adjacency] == 0).all()
    neighbours = [np.flatnonzero(row) for row in adjacency]
    displacements = [positions[nb] - positions[i] for i, nb in enumerate(neighbours)]
    local = shift_operator_from_neighbours(neighbours, displacements, 0.1, dtype=torch.float64).numpy()
    np.testing.assert_allclose(local, shift, rtol=1e-12)
    batched = shift_operator(adjacency[None].repeat(3, 0), positions[None].repeat(3, 0), 0.1)
    assert batched.shape == (3, 8, 8) and batched.dtype == torch.float32


# ---------------------------------------------------------------------------- graph properties
@pytest.mark.parametrize("k_hops", [0, 1, 2])
def test_permutation_equivariance(k_hops):
    rng = np.random.default_rng(3)
    model = make_model(k_hops=k_hops, width=16)
    adjacency, positions = random_graph(9, rng, 0.4)
    shift = shift_operator(adjacency, positions, 0.5, dtype=torch.float64)
    x = torch.as_tensor(features(9, rng))
    perm = torch.as_tensor(rng.permutation(9))
    out = model(x, shift)
    out_perm = model(x[perm], shift[perm][:, perm])
    torch.testing.assert_close(out_perm, out[perm], rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("k_hops, layers", [(1, 1), (1, 2), (2, 2), (2, 1), (1, 3)])
@pytest.mark.parametrize("graph", ["path", "random"])
def test_locality(k_hops, layers, graph):
    """A node's output depends exactly on its K·L-hop neighbourhood and on nothing beyond it."""
    rng = np.random.default_rng(10 * k_hops + layers)
    n = 14
    adjacency, positions = path_graph(n, rng) if graph == "path" else random_graph(n, rng, 0.15)
    model = make_model(seed=k_hops, k_hops=k_hops, layers=layers, width=16)
    shift = shift_operator(adjacency, positions, 0.5, dtype=torch.float64)
    x = torch.as_tensor(features(n, rng))
    base = model(x, shift)
    reach = k_hops * layers
    checked_far = checked_near = 0
    for target in range(n):
        dist = hop_distances(adjacency, target)
        for other in range(n):
            x2 = x.clone()
            x2[other] += torch.tensor([0.7, -0.4, 0.3], dtype=torch.float64)
            out = model(x2, shift)[target]
            if dist[other] > reach:
                assert torch.equal(out, base[target]), (target, other, dist[other])
                checked_far += 1
            elif torch.any(out != base[target]):
                checked_near += 1
    assert checked_far > 0
    # Within reach the dependence is generic: on a path graph every near node matters.
    if graph == "path":
        for target in (0, n // 2):
            dist = hop_distances(adjacency, target)
            for other in np.flatnonzero(dist <= reach):
                x2 = x.clone()
                x2[other] += torch.tensor([0.7, -0.4, 0.3], dtype=torch.float64)
                assert not torch.equal(model(x2, shift)[target], base[target]), (target, other)
    assert checked_near > 0


def test_zero_hops_is_per_node():
    rng = np.random.default_rng(4)
    model = make_model(k_hops=0)
    adjacency, positions = random_graph(10, rng, 0.5)
    shift = shift_operator(adjacency, positions, 0.5, dtype=torch.float64)
    x = torch.as_tensor(features(10, rng))
    out = model(x, shift)
    alone = torch.cat([model(x[i : i + 1], torch.zeros(1, 1, dtype=torch.float64)) for i in range(10)])
    torch.testing.assert_close(out, alone, rtol=1e-12, atol=1e-14)  # 1-row matmuls round differently
    x2 = x.clone()
    x2[1:] += 1.0
    assert torch.equal(model(x2, shift)[0], out[0])
    assert torch.equal(model(x, torch.zeros_like(shift)), out)


def test_communication_ablation_makes_nodes_independent():
    rng = np.random.default_rng(5)
    model = make_model(k_hops=2)
    adjacency, positions = random_graph(10, rng, 0.5)
    shift = shift_operator(adjacency, positions, 0.5, dtype=torch.float64)
    x = torch.as_tensor(features(10, rng))
    ablated = model(x, shift, communication=False)
    torch.testing.assert_close(ablated, model(x, torch.zeros_like(shift)), rtol=0, atol=0)
    assert not torch.allclose(ablated, model(x, shift))
    x2 = x.clone()
    x2[1:] += 1.0
    assert torch.equal(model(x2, shift, communication=False)[0], ablated[0])
    off = CoverageGNN(model.config, communication=False).double()
    off.load_state_dict(model.state_dict())
    torch.testing.assert_close(off(x, shift), ablated, rtol=0, atol=0)


# ---------------------------------------------------------------------------- policy on the env
@pytest.fixture(scope="module")
def policy() -> GNNPolicy:
    torch.manual_seed(0)
    return GNNPolicy(CoverageGNN(GNNConfig(k_hops=2)))


def test_act_matches_act_batch_and_runs_an_episode(policy):
    env = coverage_env.parallel_env(max_cycles=5)
    observations, infos = env.reset(seed=7)
    policy.reset(env)
    assert policy.max_speed == env.config.max_speed
    steps = 0
    while env.agents:
        actions = policy.act(observations, infos)
        assert set(actions) == set(env.agents)
        for action in actions.values():
            assert action.shape == (2,) and action.dtype == np.float32 and np.isfinite(action).all()
            assert np.linalg.norm(action) <= env.config.max_speed + 1e-6
        sim = env.sim
        batched = policy.act_batch(sim.features(), sim.moments.adjacency, sim.positions)
        assert batched.shape == (1, env.config.n_robots, 2) and batched.dtype == np.float32
        joint = np.stack([actions[a] for a in env.possible_agents])
        np.testing.assert_allclose(joint, batched[0], rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(policy.act_batch(sim), batched)  # protocol form
        observations, rewards, terminations, truncations, infos = env.step(actions)
        steps += 1
    assert steps == 5


def test_policy_communication_switch(policy):
    env = coverage_env.parallel_env()
    observations, infos = env.reset(seed=3)
    policy.reset(env)
    try:
        with_comm = policy.act(observations, infos)
        policy.set_communication(False)
        without = policy.act(observations, infos)
        sim = env.sim
        alone = policy.act_batch(sim.features(), np.zeros_like(sim.moments.adjacency), sim.positions)[0]
        np.testing.assert_allclose(np.stack([without[a] for a in env.possible_agents]), alone, rtol=1e-6, atol=1e-7)
        assert any(not np.allclose(with_comm[a], without[a]) for a in env.agents)
    finally:
        policy.set_communication(True)


def test_batched_sim_path(policy):
    sim = coverage_env.CoverageSim(n_envs=3)
    sim.reset(seeds=[0, 1, 2])
    policy.reset_batch(sim)
    for _ in range(3):
        actions = policy.act_batch(sim)
        assert actions.shape == (3, sim.config.n_robots, 2) and np.isfinite(actions).all()
        sim.step(actions)


def test_action_gain_scales_the_outputs_before_the_speed_limit():
    torch.manual_seed(4)
    model = CoverageGNN(GNNConfig(k_hops=1))
    rng = np.random.default_rng(4)
    adjacency, positions = random_graph(8, rng)
    x = features(8, rng).astype(np.float32)
    raw = GNNPolicy(model).act_batch(x, adjacency, positions)
    tripled = GNNPolicy(model, action_gain=3).act_batch(x, adjacency, positions)
    np.testing.assert_allclose(tripled, 3 * raw, rtol=1e-6, atol=1e-7)
    limited = GNNPolicy(model, action_gain=3)
    limited.max_speed = 0.5 * float(np.linalg.norm(raw, axis=-1).min())
    out = limited.act_batch(x, adjacency, positions)
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), limited.max_speed, rtol=1e-5)
    np.testing.assert_allclose(out / np.linalg.norm(out, axis=-1, keepdims=True),
                               raw / np.linalg.norm(raw, axis=-1, keepdims=True), rtol=1e-5, atol=1e-6)
    for bad in (0, -1.0, math.nan, math.inf, True, "2"):
        with pytest.raises(ValueError, match="action_gain"):
            GNNPolicy(model, action_gain=bad)


# --------------------------------------------------------------------------------- checkpoints
def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(1)
    model = CoverageGNN(GNNConfig(k_hops=1, width=24, activation="leaky_relu")).eval()
    env_config = coverage_env.CoverageConfig()
    metadata = {"env_config": env_config, "training": {"epochs": 3, "loss": np.float32(0.5)}}
    path = save_checkpoint(tmp_path / "m.pt", model, metadata)
    blob = torch.load(path, weights_only=True)
    assert set(blob) == {"state_dict", "metadata_json"}
    assert json.loads((tmp_path / "m.json").read_text())["architecture"] == model.config.to_dict()
    loaded, metadata = load_checkpoint(path, expected_config=env_config)
    assert loaded.config == model.config
    assert metadata["coverage_env_version"] == coverage_env.__version__
    assert metadata["training"]["epochs"] == 3
    assert metadata["env_config"]["sensing_radius"] == 2.0
    x, shift = torch.randn(2, 10, 3), torch.rand(2, 10, 10)
    torch.testing.assert_close(loaded(x, shift), model(x, shift), rtol=0, atol=0)
    policy = GNNPolicy.from_checkpoint(path, expected_config={"n_robots": 10})
    assert policy.metadata["architecture"]["k_hops"] == 1
    with pytest.raises(ValueError, match="env config mismatch.*n_robots"):
        load_checkpoint(path, expected_config=env_config.replace(n_robots=20))


def test_checkpoint_architecture_mismatch(tmp_path):
    model = CoverageGNN(GNNConfig(k_hops=2))
    path = save_checkpoint(tmp_path / "m.pt", model, {})
    blob = torch.load(path, weights_only=True)
    meta = json.loads(blob["metadata_json"])
    meta["architecture"]["k_hops"] = 1  # stored config no longer matches the weights
    torch.save({"state_dict": blob["state_dict"], "metadata_json": json.dumps(meta)}, path)
    with pytest.raises(ValueError, match="does not match the stored architecture.*shape"):
        load_checkpoint(path)
    meta["architecture"]["k_hops"] = 2
    meta["architecture"]["layers"] = 3
    torch.save({"state_dict": blob["state_dict"], "metadata_json": json.dumps(meta)}, path)
    with pytest.raises(ValueError, match="missing filters.2"):
        load_checkpoint(path)
    with pytest.raises(ValueError, match="records none"):
        load_checkpoint(save_checkpoint(tmp_path / "n.pt", model), expected_config={"n_robots": 10})
    with pytest.raises(ValueError, match="reserved"):
        save_checkpoint(tmp_path / "o.pt", model, {"architecture": {}})
    torch.save({"weights": 1}, tmp_path / "junk.pt")
    with pytest.raises(ValueError, match="not a GNN checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")


def test_pretrained(tmp_path, monkeypatch):
    monkeypatch.setattr(gnn.checkpoint, "CHECKPOINT_DIR", tmp_path)
    with pytest.raises(ValueError, match="none"):
        GNNPolicy.pretrained("paper-k2")
    save_checkpoint(tmp_path / "paper-k2.pt", CoverageGNN(), {"env_config": coverage_env.CoverageConfig()})
    save_checkpoint(tmp_path / "paper-k1.pt", CoverageGNN(GNNConfig(k_hops=1)), {})
    assert gnn.available_checkpoints() == ["paper-k1", "paper-k2"]
    assert GNNPolicy.pretrained("paper-k2").model.config.k_hops == 2
    assert GNNPolicy.pretrained("paper-k2").action_gain == 1.0
    save_checkpoint(tmp_path / "paper-k0.pt", CoverageGNN(GNNConfig(k_hops=0)), {"action_gain": 4.0})
    assert GNNPolicy.pretrained("paper-k0").action_gain == 4.0
    assert GNNPolicy.pretrained("paper-k0", action_gain=2.0).action_gain == 2.0
    with pytest.raises(ValueError, match="'paper-k1', 'paper-k2'"):
        GNNPolicy.pretrained("nope")


# --------------------------------------------------------------------- area offsets (beyond the paper)
def test_area_offsets_config_and_old_architectures():
    assert GNNConfig().n_features == 3 and GNNConfig(area_offsets=True).n_features == 5
    with pytest.raises(ValueError, match="area_offsets"):
        GNNConfig(area_offsets=1)
    stored = GNNConfig().to_dict()
    del stored["area_offsets"]  # what checkpoints written before the option hold
    assert GNNConfig.from_dict(stored) == GNNConfig()
    model = make_model(area_offsets=True)
    assert model.filters[0].weight.shape == (3, 5, 64)
    with pytest.raises(ValueError, match=r"\(B, N, 5\)"):
        model(torch.zeros(1, 4, 3, dtype=torch.float64), torch.zeros(1, 4, 4, dtype=torch.float64))


def test_area_offset_model_is_equivariant_and_local():
    rng = np.random.default_rng(8)
    model = make_model(area_offsets=True, width=16)
    n = 12
    adjacency, positions = path_graph(n, rng)
    shift = shift_operator(adjacency, positions, 0.5, dtype=torch.float64)
    x = torch.as_tensor(np.concatenate([features(n, rng), rng.normal(0, 1, (n, 2))], axis=1))
    out = model(x, shift)
    perm = torch.as_tensor(rng.permutation(n))
    torch.testing.assert_close(model(x[perm], shift[perm][:, perm]), out[perm], rtol=1e-10, atol=1e-12)
    for other, changes in ((0, True), (4, True), (5, False)):  # K·L = 4 hops reach node 4, not 5
        x2 = x.clone()
        x2[other, 3:] += torch.tensor([0.6, -0.5], dtype=torch.float64)
        assert (not torch.equal(model(x2, shift)[0], out[0])) == changes, other


def test_act_matches_act_batch_for_an_area_offset_model(tmp_path):
    torch.manual_seed(1)
    policy = GNNPolicy(CoverageGNN(GNNConfig(area_offsets=True)))
    env = coverage_env.parallel_env(max_cycles=4)
    observations, infos = env.reset(seed=9)
    with pytest.raises(ValueError, match="reset"):
        policy.act(observations, infos)
    policy.reset(env)
    while env.agents:
        actions = policy.act(observations, infos)
        sim = env.sim
        inputs = np.concatenate([sim.features(), sim.area_offsets()], axis=-1)
        batched = policy.act_batch(inputs, sim.moments.adjacency, sim.positions)
        np.testing.assert_allclose(np.stack([actions[a] for a in env.possible_agents]), batched[0], rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(policy.act_batch(sim), batched)
        # The offsets matter: the same state without them gives other actions.
        zeroed = np.concatenate([sim.features(), np.zeros_like(sim.area_offsets())], axis=-1)
        assert not np.allclose(policy.act_batch(zeroed, sim.moments.adjacency, sim.positions), batched)
        observations, _, _, _, infos = env.step(actions)
    path = save_checkpoint(tmp_path / "area.pt", policy.model, {"env_config": env.config})
    assert load_checkpoint(path)[0].config.area_offsets
