"""The settings of `generate`, `dagger` and `gain` live in one dataclass each, the only source of
their defaults and checks (as `TrainConfig`'s and `RLConfig`'s)."""

from __future__ import annotations

import dataclasses

import pytest

from coverage_env.cli import dataclass_from_arguments
from imitation.__main__ import _parser
from imitation.dagger import DaggerConfig
from imitation.dataset import GenerateConfig
from imitation.gain import GainConfig

COMMANDS = {
    "generate": (GenerateConfig, ["generate", "--out", "d", "--episodes", "1"]),
    "dagger": (DaggerConfig, ["dagger", "--data", ".", "--init", "pyproject.toml", "--out", "m.pt"]),
    "gain": (GainConfig, ["gain", "--checkpoint", "pyproject.toml", "--gains", "1"]),
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_the_command_line_takes_its_defaults_and_options_from_the_dataclass(command):
    cls, argv = COMMANDS[command]
    args = _parser().parse_args(argv)
    assert dataclass_from_arguments(cls, args) == cls()
    field = dataclasses.fields(cls)[0]
    value = field.default + 1
    args = _parser().parse_args([*argv, "--" + field.name.replace("_", "-"), str(value)])
    assert getattr(dataclass_from_arguments(cls, args), field.name) == value


@pytest.mark.parametrize("cls, name, value", [
    (GenerateConfig, "shard_size", 0), (GenerateConfig, "expert", "Lloyd"), (GenerateConfig, "workers", 1.5),
    (DaggerConfig, "rounds", 0), (DaggerConfig, "beta", 1.5), (DaggerConfig, "action_gain", float("inf")),
    (GainConfig, "episodes", 0), (GainConfig, "first_seed", -1),
])
def test_a_bad_setting_is_refused_naming_the_field(cls, name, value):
    with pytest.raises(ValueError, match=rf"{cls.__name__}\.{name}="):
        cls(**{name: value})


def test_the_seed_ranges_follow_the_settings():
    assert DaggerConfig(rounds=2, episodes_per_round=3, first_seed=10).rollout_seeds() == range(10, 16)
    assert DaggerConfig(validation_episodes=2, validation_first_seed=5).validation_seeds() == range(5, 7)
    assert GainConfig(episodes=3, first_seed=7).seeds() == [7, 8, 9]
    assert GenerateConfig(expert="ClairvoyantCVT").expert_record() == {"policy": "ClairvoyantCVT"}
    assert GenerateConfig(expert_runs=4).expert_record() == {"n_runs": 4}
