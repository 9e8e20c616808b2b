"""The four config dataclasses validate one way (`coverage_env.config.check_fields` / `reject`): a
bad value, of the wrong type included, is a one-line ``ValueError("Class.field=value: why")``."""

import pytest

from coverage_env.config import CoverageConfig

torch = pytest.importorskip("torch")

from imitation.rl import RLConfig  # noqa: E402
from imitation.train import TrainConfig  # noqa: E402
from policies.gnn import GNNConfig  # noqa: E402

CASES = [
    (CoverageConfig, "n_robots", "ten", "must be an integer >= 1"),
    (CoverageConfig, "width", None, "must be a finite number > 0"),
    (GNNConfig, "width", 1.5, "must be an integer >= 1"),
    (GNNConfig, "shift_scale", "0.1", "must be a finite number > 0"),
    (TrainConfig, "epochs", "3", "must be an integer >= 1"),
    (TrainConfig, "val_fraction", None, "must be in [0, 1)"),
    (RLConfig, "num_envs", 2.5, "must be an integer >= 1"),
    (RLConfig, "gamma", "1", "must be in (0, 1]"),
    (RLConfig, "minutes", "5", "must be None or a finite number > 0"),
]


@pytest.mark.parametrize(("cls", "name", "value", "why"), CASES, ids=lambda c: getattr(c, "__name__", str(c)))
def test_a_bad_field_is_one_value_error_naming_it(cls, name, value, why):
    with pytest.raises(ValueError) as error:
        cls(**{name: value})
    assert str(error.value) == f"{cls.__name__}.{name}={value!r}: {why}"
