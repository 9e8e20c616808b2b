"""`python -m imitation rl`'s command line: its PPO options are made from `RLConfig`
(`coverage_env.cli.add_dataclass_arguments`), and every recorded command (the shipped RL
checkpoints' metadata, docs/rl.md, tests/imitation/test_rl.py) still gives the RLConfig the former
hand-written parser gave."""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import shlex
from pathlib import Path

import pytest

pytest.importorskip("torch")

from coverage_env.cli import add_dataclass_arguments, dataclass_from_arguments
from coverage_env.config import CoverageConfig
from imitation.__main__ import _parser, _rl_config, _rl_from_scratch, main
from imitation.rl import RLConfig
from policies.gnn import GNNConfig, load_checkpoint

ROOT = Path(__file__).resolve().parents[2]

#: `dataclasses.asdict(RLConfig)` of `rl --out m.pt`, as the hand-written parser (before the
#: options were made from RLConfig) built it.
OLD_DEFAULTS = {
    "num_envs": 256, "iterations": 1000, "minutes": None, "epochs": 4, "minibatch": 2048, "actor_full_batch": False,
    "lr": 0.0003, "critic_lr": 0.001, "gamma": 1.0, "lmbda": 0.95, "clip_epsilon": 0.2, "entropy_coef": 0.001,
    "critic_coef": 1.0, "max_grad_norm": 1.0, "init_std": 0.5, "reward_mode": "delta", "reward_scale": 0.1,
    "critic_hidden": 256, "critic_warmup": 0, "bc_coef": 0.0, "bc_decay": 0.5, "first_seed": 1100000,
    "validation_seeds": (2000000, 256), "eval_every": 5, "state_every": 1, "seed": 0, "threads": None,
}

#: RLConfig fields added after the hand-written parser, at their defaults (which do what the old
#: runs did).
ADDED_DEFAULTS = {"credit": "team"}

#: Run 3 of docs/rl.md (the first stage of paper-k2-rl), captured by running the old parser on its
#: command line.
RUN_3 = {"iterations": 100000, "minutes": 20.0, "lr": 0.0001, "entropy_coef": 0.0, "init_std": 0.3, "critic_warmup": 10,
         "first_seed": 1500000, "threads": 1}

#: The shipped RL checkpoints' recorded commands -> the RLConfig they were trained with, as changes
#: to OLD_DEFAULTS.
CHECKPOINTS = {
    "paper-k2-rl": {"iterations": 100000, "minutes": 60.0, "lr": 3e-05, "entropy_coef": 0.0, "init_std": 0.15,
                    "critic_warmup": 10, "eval_every": 10, "validation_seeds": (2000000, 1024), "first_seed": 1900000,
                    "threads": 1},
    "paper-k2-area-rl": {"iterations": 100000, "minutes": 38.0, "lr": 3e-05, "entropy_coef": 0.0, "init_std": 0.15,
                         "critic_warmup": 10, "eval_every": 10, "validation_seeds": (2000000, 1024),
                         "first_seed": 1600000, "threads": 1},
}

COMMON = ("--num-envs 256 --iterations 100000 --critic-lr 1e-3 --critic-warmup 10 --init-std 0.15 --entropy 0 "
          "--eval-every 5 --validation-episodes 256 --threads 1")
#: The commands of docs/rl.md (`$COMMON` written out) and of tests/imitation/test_rl.py's CLI run, and one
#: with every old option -> the old parser's RLConfig, as changes to OLD_DEFAULTS.
RECORDED = {
    "docs: fine-tune": (
        ("--init policies/checkpoints/paper-k2-area-dagger.pt --out models/area-rl.pt --num-envs 256 --minutes 20 "
         "--lr 3e-5 --critic-warmup 10 --init-std 0.15 --entropy 0 --eval-every 5 --validation-episodes 256 "
         "--threads 1 --log runs/area-rl.csv --curve runs/area-rl.png"),
        {"minutes": 20.0, "lr": 3e-05, "entropy_coef": 0.0, "init_std": 0.15, "critic_warmup": 10, "threads": 1}),
    "docs: MAPPO example": (
        ("--out models/mappo.pt --num-envs 128 --minutes 15 --lr 3e-4 --init-std 0.5 --entropy 1e-3 "
         "--validation-episodes 128 --expert-level --log runs/mappo.csv --curve runs/mappo.png"),
        {"num_envs": 128, "minutes": 15.0, "validation_seeds": (2000000, 128)}),
    "docs: run 1, paper": (
        (f"--init policies/checkpoints/paper-k2-dagger.pt --gain 30 --out runs/rl/r1-paper/paper-k2-rl.pt {COMMON} "
         "--minutes 22 --lr 3e-5"),
        {"iterations": 100000, "minutes": 22.0, "lr": 3e-05, "entropy_coef": 0.0, "init_std": 0.15,
         "critic_warmup": 10, "threads": 1}),
    "docs: run 1, area": (
        (f"--init policies/checkpoints/paper-k2-area-dagger.pt --out runs/rl/r1-area/paper-k2-area-rl.pt {COMMON} "
         "--minutes 22 --lr 3e-5"),
        {"iterations": 100000, "minutes": 22.0, "lr": 3e-05, "entropy_coef": 0.0, "init_std": 0.15,
         "critic_warmup": 10, "threads": 1}),
    "docs: run 2, paper": (
        (f"--init runs/rl/r1-paper/paper-k2-rl.pt --gain 1 --out runs/rl/r2-paper/paper-k2-rl.pt {COMMON} --minutes 20 "
         "--lr 1e-4 --actor-full-batch --lmbda 0.8 --first-seed 1300000"),
        {"iterations": 100000, "minutes": 20.0, "actor_full_batch": True, "lr": 0.0001, "lmbda": 0.8,
         "entropy_coef": 0.0, "init_std": 0.15, "critic_warmup": 10, "first_seed": 1300000, "threads": 1}),
    "docs: run 2, area": (
        (f"--init policies/checkpoints/paper-k2-area-dagger.pt --out runs/rl/r2-area/paper-k2-area-rl.pt {COMMON} "
         "--minutes 20 --lr 3e-5 --bc-coef 1.0 --bc-decay 0.5"),
        {"iterations": 100000, "minutes": 20.0, "lr": 3e-05, "entropy_coef": 0.0, "init_std": 0.15,
         "critic_warmup": 10, "bc_coef": 1.0, "threads": 1}),
    "docs: run 3, paper": (
        ("--init policies/checkpoints/paper-k2-dagger.pt --gain 30 --out runs/rl/r3-paper/paper-k2-rl.pt "
         "--num-envs 256 --minutes 20 --iterations 100000 --lr 1e-4 --critic-lr 1e-3 --critic-warmup 10 "
         "--init-std 0.3 --entropy 0 --eval-every 5 --validation-episodes 256 --threads 1 --first-seed 1500000 "
         "--log runs/rl/r3-paper/log.csv --curve runs/rl/r3-paper/curve.png"),
        RUN_3),
    "docs: run 9, paper": (
        ("--init policies/checkpoints/paper-k2-rl.pt --gain 1 --out runs/rl/r9-paper/paper-k2-rl.pt --num-envs 256 "
         "--minutes 60 --iterations 100000 --lr 3e-5 --critic-lr 1e-3 --critic-warmup 10 --init-std 0.15 --entropy 0 "
         "--eval-every 10 --validation-episodes 1024 --threads 1 --first-seed 1900000 --log runs/rl/r9-paper/log.csv "
         "--curve runs/rl/r9-paper/curve.png"),
        CHECKPOINTS["paper-k2-rl"]),
    "docs: MAPPO": (
        ("--out runs/rl/mappo/mappo-k2.pt --k-hops 2 --num-envs 128 --minutes 15 --iterations 100000 --lr 3e-4 "
         "--critic-lr 1e-3 --init-std 0.5 --entropy 1e-3 --eval-every 5 --validation-episodes 128 --expert-level "
         "--first-seed 1500000 --threads 1 --log runs/rl/mappo/log.csv --curve runs/rl/mappo/curve.png"),
        {"num_envs": 128, "iterations": 100000, "minutes": 15.0, "first_seed": 1500000,
         "validation_seeds": (2000000, 128), "threads": 1}),
    "tests/imitation/test_rl.py": (
        ("--out m.pt --max-cycles 8 --num-envs 4 --iterations 6 --minibatch 16 --epochs 2 --validation-episodes 4 "
         "--eval-every 2 --threads 1 --log m.csv"),
        {"num_envs": 4, "iterations": 6, "epochs": 2, "minibatch": 16, "validation_seeds": (2000000, 4),
         "eval_every": 2, "threads": 1}),
    "defaults": ("--out m.pt", {}),
    "every old option": (
        ("--out m.pt --num-envs 3 --iterations 7 --minutes 0.5 --epochs 2 --minibatch 33 --actor-full-batch --lr 2e-4 "
         "--critic-lr 5e-4 --gamma 0.99 --lmbda 0.9 --clip 0.1 --entropy 0.01 --init-std 0.2 --reward-mode coverage "
         "--reward-scale 0.5 --critic-warmup 3 --bc-coef 0.25 --bc-decay 0.75 --first-seed 1234567 "
         "--validation-first-seed 2000100 --validation-episodes 16 --eval-every 3 --seed 9 --threads 2"),
        {"num_envs": 3, "iterations": 7, "minutes": 0.5, "epochs": 2, "minibatch": 33, "actor_full_batch": True,
         "lr": 0.0002, "critic_lr": 0.0005, "gamma": 0.99, "lmbda": 0.9, "clip_epsilon": 0.1, "entropy_coef": 0.01,
         "init_std": 0.2, "reward_mode": "coverage", "reward_scale": 0.5, "critic_warmup": 3, "bc_coef": 0.25,
         "bc_decay": 0.75, "first_seed": 1234567, "validation_seeds": (2000100, 16), "eval_every": 3, "seed": 9,
         "threads": 2}),
}


def _parse(argv: list[str], folder: Path, monkeypatch) -> argparse.Namespace:
    """`argv` (after ``rl``) parsed in `folder`, where each --init file is made (empty: the parser only
    checks that it is a file)."""
    monkeypatch.chdir(folder)
    for flag, value in itertools.pairwise(argv):
        if flag == "--init":
            (folder / value).parent.mkdir(parents=True, exist_ok=True)
            (folder / value).touch()
    return _parser().parse_args(["rl", *argv])


def _rl_commands() -> dict[str, str]:
    """The command of each shipped checkpoint trained by ``python -m imitation rl``."""
    commands = {}
    for path in sorted((ROOT / "policies" / "checkpoints").glob("*.pt")):
        command = load_checkpoint(path)[1].get("command", "")
        if command.startswith("python -m imitation rl "):
            commands[path.stem] = command
    return commands


def test_every_shipped_rl_checkpoint_command_parses_to_its_old_config(tmp_path, monkeypatch):
    commands = _rl_commands()
    assert set(commands) == set(CHECKPOINTS), "a shipped RL checkpoint's command is not checked here"
    for name, command in commands.items():
        argv = shlex.split(command)[4:]
        config = dataclasses.asdict(_rl_config(_parse(argv, tmp_path, monkeypatch)))
        assert config == {**OLD_DEFAULTS, **ADDED_DEFAULTS, **CHECKPOINTS[name]}, name
        # The run's own record of its config agrees ("iterations" there counts the validation rows).
        training = load_checkpoint(ROOT / "policies" / "checkpoints" / f"{name}.pt")[1]["training"]
        recorded = {key: tuple(value) if isinstance(value, list) else value for key, value in training.items()
                    if key in config and key != "iterations"}
        assert recorded == {key: config[key] for key in recorded}, name


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_recorded_commands_parse_to_the_old_config(name, tmp_path, monkeypatch):
    line, changes = RECORDED[name]
    args = _parse(shlex.split(line), tmp_path, monkeypatch)
    assert dataclasses.asdict(_rl_config(args)) == {**OLD_DEFAULTS, **ADDED_DEFAULTS, **changes}
    if "--init" not in line:  # from scratch: the old parser's GNNConfig(k_hops=2) and env config
        architecture, env_config = _rl_from_scratch(args)
        assert architecture == GNNConfig(k_hops=2, area_offsets=False)
        assert env_config == (CoverageConfig(max_cycles=8) if "--max-cycles 8" in line else CoverageConfig())


def test_old_spellings_are_aliases_of_the_field_options(tmp_path, monkeypatch):
    old = _rl_config(_parse(["--out", "m.pt", "--clip", "0.3", "--entropy", "0.02"], tmp_path, monkeypatch))
    new = _rl_config(_parse(["--out", "m.pt", "--clip-epsilon", "0.3", "--entropy-coef", "0.02"], tmp_path,
                            monkeypatch))
    assert old == new == RLConfig(clip_epsilon=0.3, entropy_coef=0.02)
    # Fields the old parser had no option for are options now, with RLConfig's defaults.
    args = _parse(["--out", "m.pt", "--critic-coef", "0.5", "--max-grad-norm", "2", "--critic-hidden", "64",
                   "--state-every", "3", "--no-actor-full-batch", "--credit", "robot"], tmp_path, monkeypatch)
    assert _rl_config(args) == RLConfig(critic_coef=0.5, max_grad_norm=2.0, critic_hidden=64, state_every=3,
                                        credit="robot")


def test_every_default_and_help_comes_from_rlconfig(tmp_path, monkeypatch, capsys):
    fields = [field for field in dataclasses.fields(RLConfig) if field.name != "validation_seeds"]
    args = _parse(["--out", "m.pt"], tmp_path, monkeypatch)
    # No default in the parser: an option not given is None, and RLConfig fills it in.
    assert all(getattr(args, field.name) is None for field in fields)
    assert args.validation_first_seed is None and args.validation_episodes is None
    with pytest.raises(SystemExit) as exit_:
        _parser().parse_args(["rl", "--help"])
    assert exit_.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for title in ("from scratch (without --init)", "budget and batches (RLConfig fields)", "PPO (RLConfig fields)",
                  "seeds, validation, state file, threads (RLConfig fields)", "logs:"):
        assert title in text
    assert "other (RLConfig fields)" not in text  # every field is in a group of RL_GROUPS
    for field in fields:
        assert f"--{field.name.replace('_', '-')}" in text
        assert f"(default: {field.default!r})" in text
    assert "--clip-epsilon CLIP_EPSILON, --clip CLIP_EPSILON" in text
    assert "--entropy-coef ENTROPY_COEF, --entropy ENTROPY_COEF" in text
    assert "Weight of the entropy bonus" in text and "(default: 2000000)" in text and "(default: 256)" in text


@pytest.mark.parametrize("argv, option", [
    (["--num-envs", "0"], "--num-envs"), (["--lr", "nan"], "--lr"), (["--gamma", "1.5"], "--gamma"),
    (["--gamma", "0"], "--gamma"), (["--clip", "0"], "--clip-epsilon/--clip"),
    (["--entropy", "-1"], "--entropy-coef/--entropy"), (["--reward-mode", "x"], "--reward-mode"),
    (["--bc-decay", "0"], "--bc-decay"), (["--threads", "0"], "--threads"), (["--seed", "-1"], "--seed"),
    (["--minutes", "0"], "--minutes"), (["--iterations", "x"], "--iterations"),
    (["--validation-episodes", "0"], "--validation-episodes"), (["--k-hops", "-1"], "--k-hops"),
    (["--max-cycles", "0"], "--max-cycles"), (["--critic-hidden", "0"], "--critic-hidden"),
    (["--credit", "x"], "--credit"),
])
def test_a_bad_value_is_argparses_error_naming_the_option(argv, option, tmp_path, monkeypatch, capsys):
    with pytest.raises(SystemExit) as exit_:
        _parse(["--out", "m.pt", *argv], tmp_path, monkeypatch)
    assert exit_.value.code == 2
    assert f"error: argument {option}: " in capsys.readouterr().err


def test_a_refused_combination_is_one_error_line(tmp_path, monkeypatch, capsys):
    (tmp_path / "init.pt").touch()
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        main(["rl", "--init", "init.pt", "--out", "m.pt", "--max-cycles", "8"])
    assert exit_.value.code == 1
    assert capsys.readouterr().err.startswith("error: --max-cycles is for a run from scratch")


def test_field_metadata_gives_aliases_types_and_choices():
    from coverage_env.cli import positive_int

    @dataclasses.dataclass
    class Config:
        count: int = dataclasses.field(default=3, metadata={"type": positive_int, "aliases": ("--n",)})
        """How many."""
        mode: str = dataclasses.field(default="a", metadata={"choices": ("a", "b")})
        """Which."""
        rate: float = 0.5
        """How fast."""

        def __post_init__(self) -> None:
            if not 0 < self.rate <= 1:
                raise ValueError(f"Config.rate={self.rate!r}: must be in (0, 1]")

    parser = argparse.ArgumentParser()
    group = add_dataclass_arguments(parser, Config, title="config")
    assert group.title == "config" and len(group._group_actions) == 3
    assert dataclass_from_arguments(Config, parser.parse_args(["--n", "4", "--mode", "b"])) == Config(4, "b")
    assert dataclass_from_arguments(Config, parser.parse_args(["--count", "5"])) == Config(count=5)
    for bad in (["--n", "0"], ["--mode", "c"], ["--rate", "2"]):  # the type, the choices, the dataclass's check
        with pytest.raises(SystemExit):
            parser.parse_args(bad)
    assert "How many. (default: 3)" in " ".join(parser.format_help().split())
