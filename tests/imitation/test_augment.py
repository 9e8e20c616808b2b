"""The symmetries of `imitation.augment` against mirrored and rotated worlds: a state of the
transformed world has the transformed features, map observations and expert actions."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from coverage_env.config import CoverageConfig
from coverage_env.domain import Domain, l_shaped_room
from coverage_env.sim import CoverageSim
from imitation.augment import Symmetry, symmetries
from imitation.dataset import generate
from imitation.train import TrainConfig, train_bc
from policies import ClairvoyantCVT
from policies.gnn import GNNConfig
from tests.envs import EXPERT, SMALL

SIDE = 96.0
FIELDS = dict(width=SIDE, length=SIDE, n_robots=5, sensor_size=16.0, comm_radius=40.0, local_map_size=48.0,
              max_speed=3.0, max_cycles=30, obs_mode="maps", obs_map_size=8)


def _raster(symmetry: Symmetry, raster: np.ndarray) -> np.ndarray:
    """The density raster (indexed [x, y]) of the world mapped by `symmetry`."""
    if symmetry.swap:
        raster = raster.T
    if symmetry.flip_x:
        raster = raster[::-1, :]
    if symmetry.flip_y:
        raster = raster[:, ::-1]
    return np.ascontiguousarray(raster)


def _points(symmetry: Symmetry, points: np.ndarray) -> np.ndarray:
    """World positions mapped by `symmetry` about the centre of the square."""
    centred = torch.as_tensor(points - SIDE / 2)
    return symmetry.vectors(centred).numpy() + SIDE / 2


def test_the_square_has_eight_symmetries_and_a_rectangle_four():
    square, rectangle = symmetries(), symmetries(square=False)
    assert len(set(square)) == 8 and square[0] == Symmetry(False, False, False)
    assert len(rectangle) == 4 and not any(s.swap for s in rectangle)
    vector = torch.tensor([1.0, 2.0])
    assert {tuple(s.vectors(vector).tolist()) for s in square} == {
        (1, 2), (-1, 2), (1, -2), (-1, -2), (2, 1), (-2, 1), (2, -1), (-2, -1)}


@pytest.mark.parametrize("symmetry", symmetries()[1:], ids=str)
def test_a_transformed_world_gives_the_transformed_sample(symmetry):
    rng = np.random.default_rng(3)
    raster = rng.gamma(0.3, size=(int(SIDE), int(SIDE)))
    raster[:, :30] = 0.0  # an empty band: explored and unexplored zero-density pixels must differ
    start = rng.uniform(5.0, SIDE - 5.0, size=(1, 5, 2))
    steps = rng.normal(size=(12, 1, 5, 2)) * 3.0
    original = CoverageSim(CoverageConfig.coveragecontrol(density=raster, **FIELDS))
    mirrored = CoverageSim(CoverageConfig.coveragecontrol(density=_raster(symmetry, raster), **FIELDS))
    original.reset(seeds=[0], positions=start)
    mirrored.reset(seeds=[0], positions=_points(symmetry, start))
    for step in steps:
        original.step(step)
        mirrored.step(symmetry.vectors(torch.as_tensor(step)).numpy())
    np.testing.assert_allclose(mirrored.positions, _points(symmetry, original.positions), atol=1e-9)
    features, maps = (torch.as_tensor(a) for a in (original.features(), original.map_observations()))
    np.testing.assert_allclose(mirrored.map_observations(), symmetry.maps(maps).numpy(), atol=1e-5)
    expert = ClairvoyantCVT()
    expert.reset_batch(original)
    labels = torch.as_tensor(expert.act_batch(original))
    # Cell moments integrate raster rows (along x) exactly in y: mirror images are exact, a swap of
    # x and y holds up to that discretization (here within 1 % of the features' and actions' scale).
    tolerance = {"atol": 0.1, "rtol": 0.02} if symmetry.swap else {"atol": 1e-4}
    np.testing.assert_allclose(mirrored.features()[..., :2], symmetry.features(features).numpy()[..., :2], **tolerance)
    np.testing.assert_allclose(mirrored.features()[..., 2], features.numpy()[..., 2], rtol=0.02 if symmetry.swap else 1e-4)
    np.testing.assert_allclose(expert.act_batch(mirrored), symmetry.vectors(labels).numpy(), **tolerance)


def test_augmented_training_is_seeded_and_differs_from_plain_training():
    rng = np.random.default_rng(0)
    data = {"features": rng.normal(size=(4, 6, 5, 3)).astype(np.float32),
            "adjacency": np.ones((4, 6, 5, 5), bool), "positions": rng.uniform(0, 8, (4, 6, 5, 2)).astype(np.float32),
            "actions": rng.normal(size=(4, 6, 5, 2)).astype(np.float32), "seeds": np.arange(4)}
    world = CoverageConfig(width=8.0, length=8.0, n_robots=5)
    runs = [train_bc(data, GNNConfig(), TrainConfig(epochs=2, batch_size=4, augment=augment), progress=False,
                     env_config=world) for augment in ("dihedral", "dihedral", "none")]
    first, again, plain = ([float(r["train_loss"]) for r in run.history] for run in runs)
    assert first == again and first != plain
    with pytest.raises(ValueError, match="TrainConfig.augment='rotate'"):
        TrainConfig(augment="rotate")


TRAPEZOID = np.array([[0.0, 0.0], [10.0, 0.0], [7.0, 6.0], [3.0, 6.0]])  # mirror-symmetric in x only


def test_a_domain_knows_its_symmetries_from_its_mask():
    names = ["identity", "flip y", "flip x", "half turn", "swap", "swap, flip y", "swap, flip x", "diagonal"]
    have = {
        "rectangle": Domain.rectangle(8.0, 40.0, 0.1), "square": Domain.rectangle(8.0, 8.0, 0.1),
        "L room": Domain.polygon(l_shaped_room(), 0.5), "trapezoid": Domain.polygon(TRAPEZOID, 0.5),
    }
    found = {name: [label for label, s in zip(names, symmetries()) if domain.has_symmetry(s.swap, s.flip_x, s.flip_y)]
             for name, domain in have.items()}
    assert found == {"rectangle": names[:4], "square": names,
                     "L room": ["identity", "swap"],  # the mirror in the diagonal y = x only (translated)
                     "trapezoid": ["identity", "flip x"]}
    square = Domain.rectangle(4.0, 4.0, 1.0)
    raster = np.arange(16.0).reshape(4, 4)
    assert not square.has_symmetry(False, True, False, raster)
    assert square.has_symmetry(True, False, False, raster + raster.T)


@pytest.mark.parametrize("augment, world, missing", [
    ("dihedral", CoverageConfig(), "(x, y) -> (y, x)"),  # the 8 x 40 world has no swap
    ("flips", CoverageConfig(domain=TRAPEZOID, resolution=0.5), "(x, y) -> (x, -y)"),
    ("flips", CoverageConfig(domain=l_shaped_room(), resolution=0.5), "(x, y) -> (x, -y)"),
    ("flips", CoverageConfig(width=4.0, length=4.0, resolution=1.0, density=np.arange(16.0).reshape(4, 4)),
     "(x, y) -> (x, -y)"),
])
def test_an_augmentation_the_world_lacks_is_refused_naming_a_missing_symmetry(augment, world, missing):
    with pytest.raises(ValueError, match=rf"TrainConfig.augment='{augment}': .* onto itself under {re.escape(missing)}"):
        train_bc(_synthetic(), GNNConfig(), TrainConfig(epochs=1, augment=augment), progress=False, env_config=world)
    with pytest.raises(ValueError, match=r"TrainConfig.augment='flips' needs the env config"):
        train_bc(_synthetic(), GNNConfig(), TrainConfig(epochs=1, augment="flips"), progress=False)
    assert TrainConfig(augment="flips").symmetries(CoverageConfig()) == symmetries(square=False)


def test_train_refuses_dihedral_on_the_8_by_40_data_in_one_line_before_writing(tmp_path, capsys):
    from imitation.__main__ import main

    generate(tmp_path / "data", SMALL, 1, expert=EXPERT, workers=1, progress=False)
    out = tmp_path / "models" / "m.pt"
    with pytest.raises(SystemExit) as failure:
        main(["train", "--data", str(tmp_path / "data"), "--out", str(out), "--epochs", "1", "--augment", "dihedral"])
    assert failure.value.code == 1
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith("error: TrainConfig.augment='dihedral'") and "80x400-pixel domain" in line, line
    assert "['none', 'flips']" in line and not out.exists() and not out.with_suffix(".json").exists()


def _synthetic() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {"features": rng.normal(size=(2, 3, 5, 3)).astype(np.float32), "adjacency": np.ones((2, 3, 5, 5), bool),
            "positions": rng.uniform(0, 8, (2, 3, 5, 2)).astype(np.float32),
            "actions": rng.normal(size=(2, 3, 5, 2)).astype(np.float32), "seeds": np.arange(2)}


def test_dagger_refuses_an_augmentation_the_world_lacks_before_any_rollout(tmp_path):
    from imitation.dagger import dagger
    from policies.gnn import CoverageGNN

    with pytest.raises(ValueError, match=r"TrainConfig.augment='dihedral': the data's world \(80x400-pixel domain\)"):
        dagger(CoverageGNN(GNNConfig()), _synthetic(), SMALL, 1, 1, 0, tmp_path / "rollouts",
               TrainConfig(epochs=1, augment="dihedral"))
    assert not (tmp_path / "rollouts").exists()
