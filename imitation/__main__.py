"""`python -m imitation {generate,train,dagger,gain,rl}`: expert data, behaviour cloning, DAgger,
the choice of a trained model's action gain, and PPO (docs/rl.md).

Examples::

    python -m imitation generate --out data/paper --episodes 2000
    python -m imitation generate --out data/paper --episodes 2000 --ray          # local Ray instance
    python -m imitation generate --out data/paper --episodes 2000 --ray auto     # existing cluster
    python -m imitation train --data data/paper --k-hops 2 --epochs 30 --out models/k2.pt
    python -m imitation dagger --data data/paper --init models/k2.pt --rounds 3 \\
        --episodes-per-round 500 --out models/k2-dagger.pt
    python -m imitation gain --checkpoint models/k2-dagger.pt --gains 1 2 3 5 7 10 --write

    # CoverageControl's task (coverage_env/CoverageControl-v0), labelled by ClairvoyantCVT as LPAC
    # is, one state in 10, with the map observations; a GNN with map perception on it:
    python -m imitation generate --task coveragecontrol --obs-mode maps --expert ClairvoyantCVT \
        --sample-every 10 --episodes 200 --shard-size 10 --out data/coveragecontrol
    python -m imitation train --data data/coveragecontrol --architecture coveragecontrol \
        --batch-size 32 --out models/cc.pt

Config fields of the environment (`--n-robots`, `--sensing-radius`, ...) default to the paper
config (`--task paper`) or to CoverageControl's (`--task coveragecontrol`,
`CoverageConfig.coveragecontrol()`); `generate` stores them in the dataset's manifest, and
`train`/`dagger` read them back, with the expert and the sampling of the data.

Before any work or write, every command checks what it is asked to do against the records it
reads (`imitation.provenance`: the datasets' env config and expert, the checkpoint's env config,
architecture and settings, the state file of `rl --resume`) and the seeds it will draw
(`coverage_env.seeds.check_seed_use`), and refuses a mismatch with one line naming it.

Every run that writes holds the writer lock (`imitation.dataset.writer_lock`) of its output folder
(`generate`: the dataset folder; `train`, `dagger`, `rl`, `gain --write`: the checkpoint's folder,
and `dagger` also the rollouts' folder): a second run writing there is refused while the first is alive.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import shlex
import sys
from contextlib import ExitStack, nullcontext

from coverage_env.cli import (
    add_dataclass_arguments,
    dataclass_from_arguments,
    existing_file,
    existing_folder,
    field_docstrings,
    nonnegative_int,
    one_line_errors,
    output_file,
    output_folder,
    positive_float,
    positive_int,
)
from coverage_env.config import CoverageConfig
from coverage_env.coveragecontrol import coveragecontrol_fields
from coverage_env.files import FolderInUse, writer_lock
from coverage_env.seeds import check_seed_use
from imitation.dagger import DaggerConfig, dagger
from imitation.device import add_device_argument, device_description, resolve_device
from imitation.dataset import GenerateConfig, generate, load, read_manifests, with_area_offsets
from imitation.gain import GainConfig, select_action_gain
from imitation.provenance import (
    check_architecture_options,
    check_env_config,
    checkpoint_env_config,
    checkpoint_metadata,
    data_record,
    data_seeds,
    learned_seeds,
    policy_settings,
)
from imitation.rl import RLConfig, read_state, rl_metadata, run_record, train_ppo
from imitation.train import TrainConfig, TrainingDiverged, train_bc
from policies.gnn import RESERVED_METADATA, GNNConfig, load_checkpoint, save_checkpoint
from policies.gnn.config import COVERAGECONTROL as GNN_COVERAGECONTROL


#: The env configs `--task` starts from: CoverageConfig field values over its defaults.
TASKS = {"paper": dict, "coveragecontrol": coveragecontrol_fields}
#: The architectures `--architecture` starts from: GNNConfig field values over its defaults.
ARCHITECTURES = {"paper": dict, "coveragecontrol": lambda: dict(GNN_COVERAGECONTROL)}


def _env_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", choices=sorted(TASKS), default="paper",
                        help="the config the fields below change: the paper's (default) or CoverageControl's "
                             "(CoverageConfig.coveragecontrol())")
    add_dataclass_arguments(parser, CoverageConfig, title="environment (CoverageConfig fields; default: the --task config)")


def _env_config(args: argparse.Namespace) -> CoverageConfig:
    return dataclass_from_arguments(CoverageConfig, args, defaults=TASKS[args.task]())


def _train_arguments(parser: argparse.ArgumentParser) -> None:
    add_dataclass_arguments(parser, TrainConfig, title="training (TrainConfig fields)")
    add_device_argument(parser)
    group = parser.add_argument_group("training logs")
    group.add_argument("--log", type=output_file(".csv"), default=None, help="CSV log of every epoch")
    group.add_argument("--tensorboard", type=output_folder, default=None, help="TensorBoard log folder (optional)")


def _train_config(args: argparse.Namespace) -> TrainConfig:
    return dataclass_from_arguments(TrainConfig, args)


def _parser() -> argparse.ArgumentParser:
    """The command line; every argument's type checks its value (see `coverage_env.cli`)."""
    parser = argparse.ArgumentParser(prog="python -m imitation", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)

    gen = commands.add_parser("generate", help="expert rollouts into a sharded dataset (resumable)")
    gen.add_argument("--out", type=output_folder, required=True)
    gen.add_argument("--episodes", type=positive_int, required=True)
    gen.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                     help="run on Ray: no ADDRESS starts a local instance, else ray.init(address=ADDRESS)")
    add_dataclass_arguments(gen, GenerateConfig, title="generation (GenerateConfig fields)")
    _env_arguments(gen)

    train = commands.add_parser("train", help="behaviour cloning")
    train.add_argument("--data", type=existing_folder, nargs="+", required=True)
    train.add_argument("--out", type=output_file(".pt"), required=True, help="checkpoint path (.pt)")
    train.add_argument("--architecture", choices=sorted(ARCHITECTURES), default="paper",
                       help="the architecture the fields below change: the paper's (default) or the one for "
                            "CoverageControl's task (GNNConfig.coveragecontrol(): map perception)")
    add_dataclass_arguments(train, GNNConfig, title="architecture (GNNConfig fields; default: the --architecture one)")
    train.add_argument("--relative-edges", action="store_true",
                       help="record edge weights relative to the data's communication range (edge_radius = its "
                            "comm_radius): deployed on an env of range R, the model's C becomes C * comm_radius / R")
    _train_arguments(train)

    dag = commands.add_parser("dagger", help="DAgger rounds starting from a checkpoint")
    dag.add_argument("--data", type=existing_folder, nargs="+", required=True,
                     help="expert datasets to aggregate with")
    dag.add_argument("--init", type=existing_file, required=True, help="checkpoint to start from")
    dag.add_argument("--out", type=output_file(".pt"), required=True, help="checkpoint path (.pt)")
    dag.add_argument("--rollouts", type=output_folder, default=None, help="where to keep the relabelled rollouts")
    add_dataclass_arguments(dag, DaggerConfig, title="DAgger (DaggerConfig fields)")
    _train_arguments(dag)

    gain = commands.add_parser("gain", help="choose a checkpoint's action gain on held-out episodes")
    gain.add_argument("--checkpoint", type=existing_file, required=True)
    gain.add_argument("--gains", type=positive_float, nargs="+", required=True, help="candidate gains")
    add_dataclass_arguments(gain, GainConfig, title="sweep (GainConfig fields)")
    gain.add_argument("--write", action="store_true", help="store the best gain in the checkpoint's metadata")
    add_device_argument(gain)
    _rl_arguments(commands.add_parser("rl", help="PPO: MAPPO from scratch, or fine-tuning of a checkpoint"))
    return parser


def main(argv: list[str] | None = None) -> None:
    """Run the command line `argv` (default: ``sys.argv[1:]``). Bad arguments exit with argparse's
    one-line error (status 2); a refused dataset, checkpoint or setting (`ValueError`, such as
    `DatasetError`), an output folder another writer holds (`FolderInUse`) or a training run that
    diverged (`TrainingDiverged`) exits with one line ``error: ...`` (status 1)."""
    argv = sys.argv[1:] if argv is None else argv
    args = _parser().parse_args(argv)
    command = "python -m imitation " + shlex.join(argv)
    with one_line_errors(ValueError, FolderInUse, TrainingDiverged):
        COMMANDS[args.command](args, command)


def _generate(args: argparse.Namespace, command: str) -> None:
    config = dataclass_from_arguments(GenerateConfig, args)
    check_seed_use({"dataset": range(config.first_seed, config.first_seed + args.episodes)})
    manifest = generate(args.out, _env_config(args), args.episodes, config.shard_size, config.first_seed,
                        expert=config.expert_record(), workers=config.workers, ray_address=args.ray or None,
                        use_ray=args.ray is not None, sample_every=config.sample_every)
    print(f"{manifest['episodes']} episodes in {args.out}")


def _edge_radius(args: argparse.Namespace, env_config: CoverageConfig) -> float | None:
    """The edge radius `train` records: the data's comm_radius with --relative-edges, else none."""
    if not args.relative_edges:
        return None
    if not math.isfinite(env_config.comm_radius):
        raise ValueError("--relative-edges needs a finite communication range; the data's comm_radius is inf")
    return float(env_config.comm_radius)


def _train(args: argparse.Namespace, command: str) -> None:
    """Behaviour cloning, holding the writer lock of the checkpoint's folder from start to end."""
    manifests = read_manifests(args.data)
    env_config = CoverageConfig.from_json(manifests[0]["config"])
    check_seed_use(data_seeds(args.data, manifests))
    architecture = dataclass_from_arguments(GNNConfig, args, defaults=ARCHITECTURES[args.architecture]())
    config = _train_config(args)
    config.symmetries(env_config)  # an augmentation the world lacks, refused before any work
    policy = {"action_gain": 1.0, "edge_radius": _edge_radius(args, env_config)}
    with writer_lock(args.out.parent):
        data = load(args.data)
        if architecture.area_offsets:
            data = with_area_offsets(data, env_config)
        result = train_bc(data, architecture, config, log_csv=args.log, tensorboard=args.tensorboard,
                          env_config=env_config, device=resolve_device(args.device))
        save_checkpoint(args.out, result.model, checkpoint_metadata(
            env_config, data_record(args.data, manifests), result, config, command, policy))
    print(f"best validation loss {result.best_val_loss:.5f} at epoch {result.best_epoch}; wrote {args.out}")


def _dagger(args: argparse.Namespace, command: str) -> None:
    """DAgger, holding the writer locks of the checkpoint's folder and of the rollouts' folder."""
    rollouts = args.rollouts or args.out.with_suffix(".rollouts")
    manifests = read_manifests(args.data)
    env_config = CoverageConfig.from_json(manifests[0]["config"])
    model, metadata = load_checkpoint(args.init)
    check_env_config(checkpoint_env_config(metadata), env_config, args.init, f"the data {' '.join(map(str, args.data))}")
    settings = policy_settings(metadata, args.init)
    options = dataclass_from_arguments(DaggerConfig, args)
    seeds, validation = options.rollout_seeds(), options.validation_seeds()
    check_seed_use({**data_seeds(args.data, manifests), "dagger rollout": seeds}, {"validation": validation},
                   learned_seeds(metadata, args.init))
    record = data_record(args.data, manifests)
    states = len(range(0, env_config.max_cycles, record["sample_every"]))
    record.update(rollouts=str(rollouts), episodes=record["episodes"] + len(seeds),
                  samples=record["samples"] + len(seeds) * states,
                  seed_ranges=[*record["seed_ranges"], [seeds.start, seeds.stop - 1]])
    config = _train_config(args)
    config.symmetries(env_config)  # an augmentation the world lacks, refused before any work
    with ExitStack() as locks:
        for folder in {path.resolve(): path for path in (args.out.parent, rollouts)}.values():
            locks.enter_context(writer_lock(folder))
        # load() inline: DAgger copies the data into its aggregate, and no second copy stays here.
        result, rounds = dagger(model, load(args.data), env_config, options.rounds, options.episodes_per_round,
                                options.first_seed, rollouts, config, expert=manifests[0].get("expert", {}),
                                beta=options.beta, validation_seeds=validation, log_csv=args.log,
                                tensorboard=args.tensorboard, action_gain=options.action_gain,
                                sample_every=manifests[0].get("sample_every", 1), edge_radius=settings["edge_radius"],
                                device=resolve_device(args.device))
        extra = {"dagger_rounds": rounds, "validation_seeds": [validation.start, len(validation)],
                 "initial_checkpoint": str(args.init),
                 "initial_weights_sha256": metadata["weights_sha256"], "initial_training": metadata.get("training")}
        save_checkpoint(args.out, result.model, checkpoint_metadata(
            env_config, record, result, config, command, {**settings, "action_gain": options.action_gain}, extra))
    print(f"DAgger done ({options.rounds} rounds); best validation loss {result.best_val_loss:.5f}; wrote {args.out}")


def _choose_gain(args: argparse.Namespace, command: str) -> None:
    """`_sweep_gains`; with --write, holding the writer lock of the checkpoint's folder."""
    with writer_lock(args.checkpoint.parent) if args.write else nullcontext():
        _sweep_gains(args, command)


def _sweep_gains(args: argparse.Namespace, command: str) -> None:
    """Sweep the candidate gains of `args.checkpoint`, print the table, and with --write store the best."""
    model, metadata = load_checkpoint(args.checkpoint)
    env_config = checkpoint_env_config(metadata)
    settings = policy_settings(metadata, args.checkpoint)
    seeds = dataclass_from_arguments(GainConfig, args).seeds()
    check_seed_use({}, {"gain selection": range(seeds[0], seeds[-1] + 1)}, learned_seeds(metadata, args.checkpoint))
    device = resolve_device(args.device)
    best, table = select_action_gain(model.to(device), env_config, seeds, args.gains,
                                     edge_radius=settings["edge_radius"])
    model.cpu()
    print(f"{'gain':>8}{'mean J':>10}{'s.e.':>8}{'median J':>10}")
    for row in table:
        print(f"{row['gain']:>8g}{row['mean']:>10.2f}{row['sem']:>8.2f}{row['median']:>10.2f}")
    print(f"best gain {best:g} (highest mean final J over seeds {seeds[0]}-{seeds[-1]})")
    if args.write:
        kept = {key: value for key, value in metadata.items() if key not in RESERVED_METADATA}
        kept["action_gain"] = best
        kept["action_gain_selection"] = {"command": command, "seeds": [seeds[0], seeds[-1]], "sweep": table,
                                         "device": device_description(device)}
        save_checkpoint(args.checkpoint, model, kept)
        print(f"stored action_gain={best:g} in {args.checkpoint}")


#: How `python -m imitation rl --help` groups RLConfig's options (a field none of them names goes
#: to a group "other"; `validation_seeds`, two options, goes to the last).
RL_GROUPS = (
    ("budget and batches", ("num_envs", "iterations", "minutes", "epochs", "minibatch", "actor_full_batch")),
    ("PPO", ("lr", "critic_lr", "gamma", "lmbda", "clip_epsilon", "entropy_coef", "critic_coef", "max_grad_norm",
             "init_std", "reward_mode", "credit", "reward_scale", "critic_hidden", "critic_warmup", "bc_coef",
             "bc_decay")),
    ("seeds, validation, state file, threads", ("first_seed", "eval_every", "seed", "state_every", "threads")),
)


def _rl_arguments(rl: argparse.ArgumentParser) -> None:
    """`python -m imitation rl` (see `imitation.rl` and docs/rl.md): RLConfig's fields as options
    (`coverage_env.cli.add_dataclass_arguments`, defaults and help from RLConfig), in the groups of
    `RL_GROUPS`; `validation_seeds` as two options; and the run's own options."""
    rl.add_argument("--init", type=existing_file, default=None,
                    help="checkpoint to fine-tune (default: a new GNN, MAPPO from scratch)")
    rl.add_argument("--out", type=output_file(".pt"), required=True, help="checkpoint path (.pt)")
    rl.add_argument("--gain", type=positive_float, default=None,
                    help="action gain folded into the initial network (default: the checkpoint's action_gain)")
    rl.add_argument("--resume", action="store_true", help="continue from the state file (<out>.state.pt) if there is one")
    add_device_argument(rl)
    add_dataclass_arguments(rl, GNNConfig, names=["k_hops", "area_offsets"],
                            title="from scratch (without --init): the new GNN (GNNConfig fields)")
    add_dataclass_arguments(rl, CoverageConfig, names=["max_cycles"],
                            title="from scratch (without --init): the env (CoverageConfig fields; a fine-tuned model "
                                  "keeps its env config)")
    fields = [field.name for field in dataclasses.fields(RLConfig)]
    grouped = {name for _, names in RL_GROUPS for name in names}
    rest = [name for name in fields if name not in grouped and name != "validation_seeds"]
    groups = {title: add_dataclass_arguments(rl, RLConfig, names=names, title=f"{title} (RLConfig fields)")
              for title, names in (*RL_GROUPS, ("other", rest)) if names}
    first, count = RLConfig().validation_seeds
    doc = " ".join(field_docstrings(RLConfig)["validation_seeds"].split())
    validation = groups[RL_GROUPS[-1][0]]
    validation.add_argument("--validation-first-seed", type=nonnegative_int, default=None,
                            help=f"first seed of validation_seeds: {doc} (default: {first})")
    validation.add_argument("--validation-episodes", type=positive_int, default=None,
                            help=f"count of validation_seeds (default: {count})")
    validation.add_argument("--expert-level", action="store_true",
                            help="also draw the expert's level on the validation set (runs it once)")
    logs = rl.add_argument_group("logs")
    logs.add_argument("--log", type=output_file(".csv"), default=None, help="CSV log of every iteration")
    logs.add_argument("--tensorboard", type=output_folder, default=None, help="TensorBoard log folder (optional)")
    logs.add_argument("--curve", type=output_file(".png"), default=None, help="learning curve PNG")


def _rl_config(args: argparse.Namespace) -> RLConfig:
    """The `RLConfig` of `python -m imitation rl`'s arguments: the values given, else RLConfig's
    defaults. A value RLConfig refuses (a rule tying two fields) raises its `ValueError`."""
    first, count = RLConfig().validation_seeds
    validation_seeds = (first if args.validation_first_seed is None else args.validation_first_seed,
                        count if args.validation_episodes is None else args.validation_episodes)
    return dataclass_from_arguments(RLConfig, args, defaults={"validation_seeds": validation_seeds})


def _rl_from_scratch(args: argparse.Namespace) -> tuple[GNNConfig, CoverageConfig]:
    """The new GNN's architecture and the env config of `python -m imitation rl` without --init."""
    return (dataclass_from_arguments(GNNConfig, args, names=["k_hops", "area_offsets"]),
            dataclass_from_arguments(CoverageConfig, args, names=["max_cycles"]))


def _run_rl(args: argparse.Namespace, command: str) -> None:
    """PPO, holding the writer lock of the checkpoint's folder; the state file is <out>.state.pt.
    Everything the run is asked to do is checked first (`_rl_setup`)."""
    config = _rl_config(args)
    model, metadata, env_config, gain, edge_radius = _rl_setup(args, config)
    with writer_lock(args.out.parent):
        levels = None
        if args.expert_level:
            from imitation.train import final_reward
            from policies import ExpertPolicy

            first, count = config.validation_seeds
            levels = {"Expert": final_reward(ExpertPolicy(), env_config, range(first, first + count))}
        result = train_ppo(model, env_config, config, initial_gain=gain, log_csv=args.log, tensorboard=args.tensorboard,
                           state_path=args.out.with_suffix(".state.pt"), resume=args.resume, curve_png=args.curve,
                           levels=levels, edge_radius=edge_radius, device=resolve_device(args.device))
        save_checkpoint(args.out, result.model,
                        rl_metadata(env_config, result, config, command, str(args.init) if args.init else None,
                                    metadata, gain, edge_radius))
    print(f"best validation mean final J {result.best_validation:.2f} at iteration {result.best_iteration} "
          f"({result.env_steps} env steps, {result.seconds:.0f} s); wrote {args.out}")


def _rl_setup(args: argparse.Namespace, config: RLConfig) -> tuple:
    """(initial model, its checkpoint's metadata or None, env config, initial gain, edge radius) of
    `python -m imitation rl`, once its options, its seeds (the training episodes of the whole budget
    and the validation set) and, with --resume, its state file are checked (`ValueError`)."""
    from policies.gnn import CoverageGNN

    metadata, learned = None, {}
    if args.init is not None:
        if args.max_cycles is not None:
            raise ValueError("--max-cycles is for a run from scratch; a fine-tuned model keeps its env config")
        model, metadata = load_checkpoint(args.init)
        check_architecture_options({"k_hops": args.k_hops, "area_offsets": args.area_offsets}, model.config, args.init)
        env_config = checkpoint_env_config(metadata)
        settings = policy_settings(metadata, args.init)
        gain = settings["action_gain"] if args.gain is None else args.gain
        edge_radius = settings["edge_radius"]
        learned = learned_seeds(metadata, args.init)
    else:
        import torch

        architecture, env_config = _rl_from_scratch(args)
        torch.manual_seed(config.seed)
        model = CoverageGNN(architecture)
        gain = 1.0 if args.gain is None else args.gain
        edge_radius = None
    first, count = config.validation_seeds
    training = config.training_seeds(config.num_envs * config.iterations)
    check_seed_use({f"rl training ({i})": seeds for i, seeds in enumerate(training)},
                   {"validation": range(first, first + count)}, learned)
    record = run_record(model, env_config, config, gain, edge_radius)
    state = args.out.with_suffix(".state.pt")
    if args.resume and state.is_file():
        read_state(state, record)
    return model, metadata, env_config, gain, edge_radius


COMMANDS = {"generate": _generate, "train": _train, "dagger": _dagger, "gain": _choose_gain, "rl": _run_rl}


if __name__ == "__main__":
    main()
