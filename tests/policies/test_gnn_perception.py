"""The GNN with map perception (``GNNConfig(perception="cnn")``, LPAC's CNN in front of the paper's
graph filters): config, locality, permutation equivariance, the two policy paths on
CoverageControl's task, batch invariance, checkpoints and behaviour cloning on map data."""

from __future__ import annotations

import json

import numpy as np
import pettingzoo
import pytest
import torch

import coverage_env  # noqa: F401  (registers the ids)
from coverage_env.config import CoverageConfig
from coverage_env.env import CoverageEnv
from coverage_env.sim import MAP_CHANNELS, CoverageSim
from imitation.dataset import rollout
from imitation.train import TrainConfig, tensors, train_bc
from policies import ClairvoyantCVT
from policies.gnn import (
    CHECKPOINT_DIR,
    CoverageGNN,
    GNNConfig,
    GNNPolicy,
    MapEncoder,
    available_checkpoints,
    load_checkpoint,
    save_checkpoint,
    shift_operator,
)

torch.set_num_threads(1)

CC_ID = "coverage_env/CoverageControl-v0"
#: The paper architecture's fields: what `GNNConfig().to_dict()` holds (the shipped checkpoints hold
#: `shift_scale` under its former name, `edge_scale`).
PAPER_KEYS = {"k_hops", "layers", "width", "mlp_hidden", "activation", "shift_scale", "offset_scale", "mass_scale",
              "area_offsets"}
PERCEPTION_KEYS = {"perception", "map_channels", "map_size", "cnn_layers", "cnn_channels", "cnn_features"}
#: A small encoder for 8 x 8 maps, and a small graph part: fast, and every input still matters.
SMALL_CNN = {"perception": "cnn", "map_size": 8, "cnn_layers": 2, "cnn_channels": 4, "cnn_features": 6, "width": 16,
             "mlp_hidden": 8}
#: Input scaling for the 128² miniature world below (positions in pixels).
SMALL_SCALES = {"shift_scale": 1 / 40, "offset_scale": 1 / 8, "mass_scale": 6.0}


#: CoverageControl's task in miniature (as in test_coveragecontrol): 128², 6 robots, sensor 16,
#: window 48, with 8 x 8 map observations; `small_cc` and the registered id's overrides.
SMALL_FIELDS = {"width": 128.0, "length": 128.0, "n_robots": 6, "n_peaks": 6, "sigma_range": (6.0, 9.0),
                "sensor_size": 16.0, "comm_radius": 40.0, "local_map_size": 48.0, "max_speed": 3.0, "max_cycles": 6,
                "obs_mode": "maps", "obs_map_size": 8}


def small_cc(**changes) -> CoverageConfig:
    return CoverageConfig.coveragecontrol(**{**SMALL_FIELDS, **changes})


def cnn_config(**fields) -> GNNConfig:
    return GNNConfig(**{**SMALL_CNN, **fields})


def make_model(seed: int = 0, dtype: torch.dtype = torch.float64, **fields) -> CoverageGNN:
    torch.manual_seed(seed)
    return CoverageGNN(cnn_config(**fields)).to(dtype).eval()


def path_graph(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    adjacency = np.zeros((n, n), dtype=bool)
    idx = np.arange(n - 1)
    adjacency[idx, idx + 1] = adjacency[idx + 1, idx] = True
    return adjacency, np.stack([np.arange(n, dtype=float), rng.normal(0, 0.3, n)], axis=1)


def random_graph(n: int, rng: np.random.Generator, p: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    adjacency = np.triu(rng.random((n, n)) < p, 1)
    return adjacency | adjacency.T, rng.uniform(0, 10, size=(n, 2))


def hop_distances(adjacency: np.ndarray, source: int) -> np.ndarray:
    dist = np.full(len(adjacency), np.inf)
    dist[source], frontier, d = 0, [source], 0
    while frontier:
        d += 1
        frontier = sorted({j for i in frontier for j in np.flatnonzero(adjacency[i]) if dist[j] == np.inf})
        dist[frontier] = d
    return dist


def inputs(n: int, rng: np.random.Generator, dtype=torch.float64) -> tuple[torch.Tensor, torch.Tensor]:
    """Random features [p - c, m] (n, 3) and maps (n, MAP_CHANNELS, 8, 8)."""
    x = np.concatenate([rng.normal(0, 1, (n, 2)), rng.uniform(0, 0.2, (n, 1))], axis=1)
    maps = rng.uniform(0, 1, (n, MAP_CHANNELS, 8, 8))
    return torch.as_tensor(x, dtype=dtype), torch.as_tensor(maps, dtype=dtype)


@pytest.fixture
def torch_threads():
    """Restores torch's thread count after the test."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


# ------------------------------------------------------------------------------------ config
@pytest.mark.parametrize("field, value", [
    ("perception", "rnn"), ("perception", None), ("perception", "CNN"),
    ("map_channels", 0), ("map_size", 0), ("map_size", 8.5), ("cnn_layers", 0), ("cnn_channels", -4),
    ("cnn_features", 0), ("cnn_features", True), ("cnn_layers", "3"),
])
def test_invalid_perception_fields_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"GNNConfig\.{field}="):
        GNNConfig(**{**SMALL_CNN, field: value})
    with pytest.raises(ValueError, match=rf"GNNConfig\.{field}="):
        GNNConfig.from_dict({**cnn_config().to_dict(), field: value})


def test_to_dict_of_the_paper_architecture_has_no_perception_keys_and_both_kinds_round_trip():
    assert set(GNNConfig().to_dict()) == PAPER_KEYS
    assert set(GNNConfig(k_hops=1, area_offsets=True).to_dict()) == PAPER_KEYS
    assert not GNNConfig().takes_maps and GNNConfig().filter_inputs == GNNConfig().n_features == 3
    for config in (GNNConfig(), GNNConfig(k_hops=0, width=8, activation="tanh"), cnn_config(),
                   cnn_config(k_hops=3, area_offsets=True, map_size=16, cnn_features=5),
                   GNNConfig(perception="cnn")):
        stored = json.loads(json.dumps(config.to_dict()))
        assert GNNConfig.from_dict(stored) == config
        assert GNNConfig.from_dict(stored).to_dict() == config.to_dict()
    cnn = cnn_config(cnn_features=5, area_offsets=True)
    assert set(cnn.to_dict()) == PAPER_KEYS | PERCEPTION_KEYS
    assert cnn.to_dict()["perception"] == "cnn" and cnn.to_dict()["cnn_features"] == 5
    assert cnn.takes_maps and cnn.filter_inputs == 5 + 5
    # replace keeps every field it is not asked to change, the perception sizes included.
    assert cnn.replace(k_hops=0) == cnn_config(cnn_features=5, area_offsets=True, k_hops=0)
    assert GNNConfig(map_size=16).replace(perception="cnn").map_size == 16
    assert cnn.replace(perception="none").to_dict() == GNNConfig(area_offsets=True, width=16, mlp_hidden=8).to_dict()


def test_architecture_shapes_and_encoder_input_checks():
    model = make_model(k_hops=2)
    assert isinstance(model.encoder, MapEncoder)
    assert model.filters[0].weight.shape == (3, 3 + 6, 16)
    assert CoverageGNN().encoder is None
    assert not any(name.startswith("encoder") for name in CoverageGNN().state_dict())
    rng = np.random.default_rng(0)
    x, maps = inputs(5, rng)
    assert model.encoder(maps[None]).shape == (1, 5, 6)
    shift = torch.zeros(5, 5, dtype=torch.float64)
    out = model(x, shift, maps=maps)  # unbatched (N, ...) inputs
    assert out.shape == (5, 2)
    assert torch.equal(out, model(x[None], shift[None], maps=maps[None])[0])
    with pytest.raises(ValueError, match="maps"):
        model(x, shift, maps=torch.zeros(5, MAP_CHANNELS, 16, 16, dtype=torch.float64))  # side 16 for an 8 x 8 encoder
    with pytest.raises(ValueError, match="maps"):
        model(x[None], shift[None], maps=maps[None, :4])  # 4 robots' maps for 5 robots


# ------------------------------------------------------------------------------ graph properties
@pytest.mark.parametrize("k_hops, layers", [(1, 1), (1, 2), (2, 1), (2, 2)])
@pytest.mark.parametrize("graph", ["path", "random"])
@pytest.mark.parametrize("per_graph", [False, True])
def test_locality_maps_and_features(k_hops, layers, graph, per_graph):
    """Robot i's output depends on the maps and features of its K·L-hop neighbourhood only."""
    rng = np.random.default_rng(10 * k_hops + layers)
    n = 12
    adjacency, positions = path_graph(n, rng) if graph == "path" else random_graph(n, rng)
    model = make_model(seed=k_hops, k_hops=k_hops, layers=layers)
    shift = shift_operator(adjacency, positions, 0.5, dtype=torch.float64)[None]
    x, maps = inputs(n, rng)
    x, maps = x[None], maps[None]
    base = model(x, shift, per_graph=per_graph, maps=maps)[0]
    reach = k_hops * layers
    far = near = changed = 0
    for other in range(n):
        x2, maps2 = x.clone(), maps.clone()
        x2[0, other] += torch.tensor([0.7, -0.4, 0.3], dtype=torch.float64)
        maps2[0, other] = torch.as_tensor(rng.uniform(0, 1, (MAP_CHANNELS, 8, 8)))
        out = model(x2, shift, per_graph=per_graph, maps=maps2)[0]
        dist = hop_distances(adjacency, other)
        for target in range(n):
            if dist[target] > reach:
                assert torch.equal(out[target], base[target]), (target, other, dist[target])
                far += 1
            else:
                near += 1
                changed += bool(torch.any(out[target] != base[target]))
    assert far > 0 and near > 0
    if graph == "path":  # every robot within reach matters
        assert changed == near
    else:
        assert changed >= 0.9 * near


@pytest.mark.parametrize("per_graph", [False, True])
def test_maps_alone_reach_exactly_the_k_l_hop_neighbourhood(per_graph):
    """Only robot j's maps change: on a path graph, exactly the robots within K·L hops of j move."""
    rng = np.random.default_rng(7)
    n, k_hops, layers = 10, 1, 2
    adjacency, positions = path_graph(n, rng)
    model = make_model(seed=3, k_hops=k_hops, layers=layers)
    shift = shift_operator(adjacency, positions, 0.5, dtype=torch.float64)[None]
    x, maps = inputs(n, rng)
    base = model(x[None], shift, per_graph=per_graph, maps=maps[None])[0]
    for other in (0, 4, 9):
        maps2 = maps.clone()
        maps2[other] = torch.as_tensor(rng.uniform(0, 1, (MAP_CHANNELS, 8, 8)))
        out = model(x[None], shift, per_graph=per_graph, maps=maps2[None])[0]
        moved = {i for i in range(n) if not torch.equal(out[i], base[i])}
        assert moved == {i for i in range(n) if abs(i - other) <= k_hops * layers}, other


@pytest.mark.parametrize("per_graph", [False, True])
def test_zero_hops_perception_is_per_robot(per_graph):
    """K = 0: robot j's maps change robot j's output, and never that of another robot."""
    rng = np.random.default_rng(4)
    n = 8
    adjacency, positions = random_graph(n, rng, 0.6)
    model = make_model(seed=1, k_hops=0)
    shift = shift_operator(adjacency, positions, 0.5, dtype=torch.float64)[None]
    x, maps = inputs(n, rng)
    base = model(x[None], shift, per_graph=per_graph, maps=maps[None])[0]
    for j in range(n):
        maps2 = maps.clone()
        maps2[j] = torch.as_tensor(rng.uniform(0, 1, (MAP_CHANNELS, 8, 8)))
        out = model(x[None], shift, per_graph=per_graph, maps=maps2[None])[0]
        assert not torch.equal(out[j], base[j]), j
        others = [i for i in range(n) if i != j]
        assert torch.equal(out[others], base[others]), j
    # The graph plays no part with K = 0.
    assert torch.equal(model(x[None], torch.zeros_like(shift), per_graph=per_graph, maps=maps[None])[0], base)


@pytest.mark.parametrize("k_hops", [0, 1, 2])
def test_permutation_equivariance_with_maps(k_hops):
    rng = np.random.default_rng(3 + k_hops)
    n = 9
    adjacency, positions = random_graph(n, rng, 0.4)
    perm = torch.as_tensor(rng.permutation(n))
    # float32, the training forward (fused products over the batch).
    model = make_model(seed=k_hops, dtype=torch.float32, k_hops=k_hops)
    shift = shift_operator(adjacency, positions, 0.5, dtype=torch.float32)
    x, maps = inputs(n, rng, torch.float32)
    out = model(x, shift, maps=maps)
    assert out.abs().max() > 1e-3
    permuted = model(x[perm], shift[perm][:, perm], maps=maps[perm])
    torch.testing.assert_close(permuted, out[perm], rtol=1e-6, atol=1e-6)
    # float64 graph by graph, the policy's forward.
    model = model.double()
    shift, x, maps = shift.double(), x.double(), maps.double()
    out = model(x[None], shift[None], per_graph=True, maps=maps[None])[0]
    permuted = model(x[perm][None], shift[perm][:, perm][None], per_graph=True, maps=maps[perm][None])[0]
    torch.testing.assert_close(permuted, out[perm], rtol=1e-12, atol=1e-14)
    # The maps are permuted with the robots: permuting them alone is another input.
    assert not torch.allclose(model(x[None], shift[None], per_graph=True, maps=maps[perm][None])[0], out)


# ------------------------------------------------------------------------- policy on the task
def _joint(actions: dict, env) -> np.ndarray:
    return np.stack([actions[a] for a in env.possible_agents])


@pytest.mark.parametrize("world", ["miniature", "full"])
def test_act_in_the_pettingzoo_loop_equals_act_batch_bit_for_bit(world):
    if world == "miniature":
        env = pettingzoo.make("parallel", CC_ID, **SMALL_FIELDS)
        expected = small_cc()
        torch.manual_seed(0)
        policy = GNNPolicy(CoverageGNN(cnn_config(k_hops=2, **SMALL_SCALES)))
    else:  # the task itself, 1024² and 32 robots, with the default encoder (32 x 32 maps): 2 steps
        env = pettingzoo.make("parallel", CC_ID, obs_mode="maps", max_cycles=2)
        expected = CoverageConfig.coveragecontrol(obs_mode="maps", max_cycles=2)
        torch.manual_seed(0)
        policy = GNNPolicy(CoverageGNN(GNNConfig(perception="cnn", k_hops=3, shift_scale=1 / 128,
                                                 offset_scale=1 / 64, mass_scale=32)))
    sim = env.unwrapped.sim
    config = sim.config
    assert config == expected  # make's keywords, max_cycles included, override the task's
    observations, infos = env.reset(seed=11)
    policy.reset(env)
    assert set(observations["robot_0"]) == {"features", "maps"}
    steps = 0
    while env.agents:
        actions = policy.act(observations, infos)
        joint = _joint(actions, env)
        batched = policy.act_batch(sim)
        assert batched.shape == (1, config.n_robots, 2) and batched.dtype == np.float32
        assert np.array_equal(joint, batched[0]), np.abs(joint - batched[0]).max()
        maps = sim.map_observations()
        explicit = policy.act_batch(sim.features(), sim.moments.adjacency, sim.positions, maps=maps)
        assert np.array_equal(explicit, batched)
        assert np.array_equal(policy.act_batch(sim.features()[0], sim.moments.adjacency[0], sim.positions[0],
                                               maps=maps[0]), batched[0])  # unbatched form
        # The maps matter.
        blank = policy.act_batch(sim.features(), sim.moments.adjacency, sim.positions, maps=np.zeros_like(maps))
        assert not np.allclose(blank, batched)
        assert (np.linalg.norm(joint, axis=-1) <= config.max_speed * (1 + 1e-6)).all() and np.isfinite(joint).all()
        observations, _, _, _, infos = env.step(actions)
        steps += 1
    assert steps == config.max_cycles


def test_act_batch_is_batch_and_thread_invariant(torch_threads):
    """The shared world's actions from a B = 1 sim and from a B = 3 sim, 1 and 2 torch threads."""
    config = small_cc(max_cycles=4)
    torch.manual_seed(2)
    policy = GNNPolicy(CoverageGNN(cnn_config(k_hops=2, **SMALL_SCALES)))
    one, three = CoverageSim(config, n_envs=1), CoverageSim(config, n_envs=3)
    one.reset(seeds=[5])
    three.reset(seeds=[5, 8, 9])
    policy.reset_batch(one)
    for t in range(config.max_cycles):
        assert np.array_equal(one.map_observations()[0], three.map_observations()[0])  # the same state
        torch.set_num_threads(1)
        single = policy.act_batch(one)
        torch.set_num_threads(2)
        batched = policy.act_batch(three)
        assert np.abs(single).max() > 1e-3
        assert np.array_equal(single[0], batched[0]), (t, np.abs(single[0] - batched[0]).max())
        assert not np.array_equal(batched[1], batched[0])
        one.step(single)
        three.step(batched)


def test_perception_model_without_maps_raises():
    torch.manual_seed(0)
    policy = GNNPolicy(CoverageGNN(cnn_config(**SMALL_SCALES)))
    model = policy.model
    sim = CoverageSim(small_cc(), n_envs=1)
    sim.reset(seeds=[1])
    features, adjacency, positions = sim.features(), sim.moments.adjacency, sim.positions
    with pytest.raises(ValueError, match="maps"):
        policy.act_batch(features, adjacency, positions)
    with pytest.raises(ValueError, match="maps"):
        model(torch.as_tensor(features), model.shift_operator(adjacency, positions))
    with pytest.raises(ValueError, match="maps"):  # maps of another size than the encoder's
        policy.act_batch(features, adjacency, positions, maps=np.zeros((1, 6, MAP_CHANNELS, 16, 16), np.float32))
    # The PettingZoo loop of an env whose observations hold no maps.
    env = CoverageEnv(config=small_cc(obs_mode="paper"))
    observations, infos = env.reset(seed=1)
    policy.reset(env)
    with pytest.raises(ValueError, match="maps"):
        policy.act(observations, infos)
    # A sim without explored maps (the paper config) has no map observations.
    paper = CoverageSim(CoverageConfig(), n_envs=1)
    paper.reset(seeds=[1])
    with pytest.raises(ValueError, match="maps"):
        policy.act_batch(paper)


def test_paper_model_given_maps_raises_and_ignores_the_maps_of_the_env():
    torch.manual_seed(0)
    policy = GNNPolicy(CoverageGNN(GNNConfig(k_hops=1, **SMALL_SCALES)))
    sim = CoverageSim(small_cc(), n_envs=1)
    sim.reset(seeds=[2])
    maps = sim.map_observations()
    with pytest.raises(ValueError, match="maps"):
        policy.act_batch(sim.features(), sim.moments.adjacency, sim.positions, maps=maps)
    with pytest.raises(ValueError, match="maps"):
        policy.model(torch.as_tensor(sim.features()), policy.model.shift_operator(sim.moments.adjacency, sim.positions),
                     maps=torch.as_tensor(maps))
    # On the maps env the paper model reads the features of its Dict observations only.
    env = CoverageEnv(config=small_cc(max_cycles=2))
    observations, infos = env.reset(seed=2)
    policy.reset(env)
    while env.agents:
        actions = policy.act(observations, infos)
        assert np.array_equal(_joint(actions, env), policy.act_batch(env.sim)[0])
        observations, _, _, _, infos = env.step(actions)


# ------------------------------------------------------------------------------- checkpoints
def test_checkpoint_round_trip_of_a_cnn_model(tmp_path):
    torch.manual_seed(5)
    model = CoverageGNN(cnn_config(k_hops=1, cnn_features=7, activation="tanh", **SMALL_SCALES)).eval()
    env_config = small_cc()
    path = save_checkpoint(tmp_path / "cnn.pt", model, {"env_config": env_config})
    architecture = json.loads((tmp_path / "cnn.json").read_text())["architecture"]
    assert architecture == model.config.to_dict() and set(architecture) == PAPER_KEYS | PERCEPTION_KEYS
    loaded, metadata = load_checkpoint(path, expected_config={"obs_mode": "maps", "obs_map_size": 8})
    assert loaded.config == model.config and loaded.config.takes_maps
    assert metadata["architecture"]["perception"] == "cnn"
    reference, state = model.state_dict(), loaded.state_dict()
    assert set(state) == set(reference) and any(name.startswith("encoder.") for name in state)
    for name, tensor in reference.items():
        assert torch.equal(state[name], tensor), name
    rng = np.random.default_rng(1)
    x, maps = inputs(6, rng, torch.float32)
    shift = torch.rand(6, 6)
    assert torch.equal(loaded(x, shift, maps=maps), model(x, shift, maps=maps))
    policy = GNNPolicy.from_checkpoint(path)
    sim = CoverageSim(env_config, n_envs=1)
    sim.reset(seeds=[3])
    original = GNNPolicy(model)
    policy.reset_batch(sim)
    original.reset_batch(sim)
    assert np.array_equal(policy.act_batch(sim), original.act_batch(sim))
    # An architecture that disagrees with the weights is refused.
    blob = torch.load(path, weights_only=True)
    meta = json.loads(blob["metadata_json"])
    for change, message in (({"perception": "none"}, "unexpected encoder"), ({"cnn_features": 8}, "shape")):
        torch.save({"state_dict": blob["state_dict"],
                    "metadata_json": json.dumps({**meta, "architecture": {**meta["architecture"], **change}})}, path)
        with pytest.raises(ValueError, match=message):
            load_checkpoint(path)


def test_shipped_checkpoints_still_load():
    """Every shipped checkpoint loads, its stored architecture is its config's `to_dict` exactly
    (up to the former field names, `LEGACY_NAMES`); the paper's (written before perception existed)
    hold none of the perception keys."""
    from policies.gnn.config import LEGACY_NAMES

    names = available_checkpoints()
    paper = [name for name in names if name.startswith("paper-")]
    assert "paper-k2" in paper
    for name in names:
        model, metadata = load_checkpoint(CHECKPOINT_DIR / f"{name}.pt")
        stored = {LEGACY_NAMES.get(key, key): value for key, value in metadata["architecture"].items()}
        assert model.config.to_dict() == stored, name
        assert (model.encoder is not None) == model.config.takes_maps, name
        if name in paper:
            assert set(stored) <= PAPER_KEYS, name
            assert model.config.perception == "none" and model.encoder is None, name
            x, shift = torch.zeros(1, 4, model.config.n_features), torch.zeros(1, 4, 4)
            assert model(x, shift).shape == (1, 4, 2), name


# ---------------------------------------------------------------------------------- training
@pytest.fixture(scope="module")
def map_data() -> dict[str, np.ndarray]:
    """Two ClairvoyantCVT episodes of the miniature task, every 5th of 20 states, with the maps."""
    return rollout(small_cc(max_cycles=20), [0, 1], ClairvoyantCVT(), sample_every=5)


def test_rollout_records_the_maps(map_data):
    assert map_data["maps"].shape == (2, 4, 6, MAP_CHANNELS, 8, 8) and map_data["maps"].dtype == np.float16
    assert map_data["features"].shape == (2, 4, 6, 3) and map_data["actions"].shape == (2, 4, 6, 2)
    sim = CoverageSim(small_cc(max_cycles=20), n_envs=1)
    sim.reset(seeds=[0])
    np.testing.assert_array_equal(map_data["maps"][0, 0], sim.map_observations()[0].astype(np.float16))


def test_train_bc_with_perception_lowers_the_loss(map_data):
    architecture = cnn_config(k_hops=1, **SMALL_SCALES)
    config = TrainConfig(epochs=6, batch_size=4, lr=3e-3, val_fraction=0.0, seed=0)
    result = train_bc(map_data, architecture, config, progress=False)
    losses = [row["train_loss"] for row in result.history]
    assert len(losses) == 6 and all(np.isfinite(losses))
    assert losses[-1] < losses[0], losses
    assert result.model.config == architecture and result.model.encoder is not None
    torch.manual_seed(config.seed)
    untouched = CoverageGNN(architecture)
    assert not torch.equal(result.model.encoder.project[0].weight, untouched.encoder.project[0].weight)


def test_tensors_needs_maps_for_a_cnn_model(map_data):
    samples = tensors(map_data, cnn_config())
    assert samples.maps.shape == (8, 6, MAP_CHANNELS, 8, 8) and samples.maps.dtype == torch.float16
    assert samples.features.shape == (8, 6, 3)
    assert tensors(map_data, GNNConfig()).maps is None  # the paper model leaves them out
    without = {name: array for name, array in map_data.items() if name != "maps"}
    with pytest.raises(ValueError, match="maps"):
        tensors(without, cnn_config())
    with pytest.raises(ValueError, match="maps"):
        train_bc(without, cnn_config(), TrainConfig(epochs=1, val_fraction=0.0), progress=False)
    assert tensors(without, GNNConfig()).maps is None


def test_edge_radius_makes_the_edge_weights_relative_to_the_communication_range():
    from policies.gnn import CoverageGNN, GNNConfig

    torch.manual_seed(0)
    model = CoverageGNN(GNNConfig(perception="cnn", map_size=8, cnn_layers=2, cnn_channels=4, cnn_features=8,
                                  shift_scale=0.025, k_hops=2))
    actions = {}
    for radius in (40.0, 80.0):
        config = CoverageConfig.coveragecontrol(width=128.0, length=128.0, n_robots=6, n_peaks=6,
                                                sigma_range=(6.0, 9.0), sensor_size=16.0, comm_radius=radius,
                                                local_map_size=48.0, max_speed=3.0, max_cycles=5, obs_map_size=8)
        sim = CoverageSim(config)
        sim.reset(seeds=[3])
        for _ in range(3):
            sim.step(np.random.default_rng(1).normal(size=(1, 6, 2)))
        relative, absolute = GNNPolicy(model, edge_radius=40.0), GNNPolicy(model)
        halved = copy_with_shift_scale(model, 0.025 * 40.0 / radius)
        for policy in (relative, absolute, halved):
            policy.reset_batch(sim)
        actions[radius] = relative.act_batch(sim)
        np.testing.assert_array_equal(actions[radius], halved.act_batch(sim))
        if radius == 40.0:  # at the training radius the relative weights are the model's own
            np.testing.assert_array_equal(actions[radius], absolute.act_batch(sim))
        else:
            assert not np.array_equal(actions[radius], absolute.act_batch(sim))
    with pytest.raises(ValueError, match="edge_radius"):
        GNNPolicy(model, edge_radius=0.0)
    infinite = CoverageSim(CoverageConfig())
    infinite.reset(seeds=[0])
    with pytest.raises(ValueError, match="relative to the communication range"):
        GNNPolicy(CoverageGNN(GNNConfig()), edge_radius=40.0).reset_batch(infinite)


def test_a_map_model_refuses_an_env_of_another_map_size():
    from policies.gnn import CoverageGNN, GNNConfig

    model = CoverageGNN(GNNConfig(perception="cnn", map_size=8, cnn_layers=2, cnn_channels=4, cnn_features=8))
    config = CoverageConfig.coveragecontrol(width=128.0, length=128.0, n_robots=4, n_peaks=4, sigma_range=(6.0, 9.0),
                                            sensor_size=16.0, local_map_size=48.0, max_cycles=2, obs_map_size=16)
    sim = CoverageSim(config)
    with pytest.raises(ValueError, match=r"reads 8x8 maps \(GNNConfig.map_size\), but the env's obs_map_size is 16"):
        GNNPolicy(model).reset_batch(sim)


def copy_with_shift_scale(model, shift_scale):
    """A GNNPolicy of a copy of `model` whose C is `shift_scale`."""
    import copy

    clone = copy.deepcopy(model)
    clone.config = clone.config.replace(shift_scale=shift_scale)
    return GNNPolicy(clone)
