"""`python -m imitation {generate,train,dagger,gain}`: expert data, behaviour cloning, DAgger, and
the choice of a trained model's action gain.

Examples::

    python -m imitation generate --out data/paper --episodes 2000
    python -m imitation generate --out data/paper --episodes 2000 --ray          # local Ray instance
    python -m imitation generate --out data/paper --episodes 2000 --ray auto     # existing cluster
    python -m imitation train --data data/paper --k-hops 2 --epochs 30 --out models/k2.pt
    python -m imitation dagger --data data/paper --init models/k2.pt --rounds 3 \\
        --episodes-per-round 500 --out models/k2-dagger.pt
    python -m imitation gain --checkpoint models/k2-dagger.pt --gains 1 2 3 5 7 10 --write

Config fields of the environment (`--n-robots`, `--sensing-radius`, ...) default to the paper
config; `generate` stores them in the dataset's manifest, and `train`/`dagger` read them back.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from coverage_env.config import CoverageConfig
from imitation.dataset import MANIFEST, generate, load, with_area_offsets
from imitation.gain import select_action_gain
from imitation.train import SCHEDULES, TrainConfig, checkpoint_metadata, dagger, train_bc
from policies.gnn import RESERVED_METADATA, GNNConfig, load_checkpoint, save_checkpoint


def _env_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("environment (CoverageConfig fields)")
    group.add_argument("--n-robots", type=int, default=None)
    group.add_argument("--sensing-radius", type=float, default=None)
    group.add_argument("--max-cycles", type=int, default=None)
    group.add_argument("--n-peaks", type=int, default=None)
    group.add_argument("--init-spread", type=float, default=None)


def _env_config(args: argparse.Namespace) -> CoverageConfig:
    fields = {name: getattr(args, name) for name in ("n_robots", "sensing_radius", "max_cycles", "n_peaks", "init_spread")}
    return CoverageConfig.from_kwargs(**{k: v for k, v in fields.items() if v is not None})


def _train_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("training")
    defaults = TrainConfig()
    group.add_argument("--epochs", type=int, default=defaults.epochs)
    group.add_argument("--batch-size", type=int, default=defaults.batch_size)
    group.add_argument("--lr", type=float, default=defaults.lr)
    group.add_argument("--schedule", choices=SCHEDULES, default=defaults.schedule,
                       help="learning-rate schedule: constant, or cosine decay to 0 over the epochs")
    group.add_argument("--val-fraction", type=float, default=defaults.val_fraction)
    group.add_argument("--seed", type=int, default=defaults.seed)
    group.add_argument("--threads", type=int, default=None)
    group.add_argument("--log", type=Path, default=None, help="CSV log of every epoch")
    group.add_argument("--tensorboard", type=Path, default=None, help="TensorBoard log folder (optional)")


def _train_config(args: argparse.Namespace) -> TrainConfig:
    return TrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, schedule=args.schedule,
                       val_fraction=args.val_fraction, seed=args.seed, threads=args.threads)


def _manifests(folders: list[Path]) -> list[dict]:
    return [json.loads((Path(folder) / MANIFEST).read_text()) for folder in folders]


def _dataset_config(manifests: list[dict]) -> CoverageConfig:
    configs = [manifest["config"] for manifest in manifests]
    if any(c != configs[0] for c in configs[1:]):
        raise SystemExit("the dataset folders were generated with different environment configs")
    return CoverageConfig.from_json(configs[0])


def _data_summary(folders: list[Path], manifests: list[dict], data: dict) -> dict:
    ranges = [[m["first_seed"], m["first_seed"] + m["episodes"] - 1] for m in manifests]
    return {"folders": [str(f) for f in folders], "episodes": int(len(data["seeds"])),
            "samples": int(data["features"].shape[0] * data["features"].shape[1]), "seed_ranges": ranges}


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(prog="python -m imitation", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)

    gen = commands.add_parser("generate", help="expert rollouts into a sharded dataset (resumable)")
    gen.add_argument("--out", type=Path, required=True)
    gen.add_argument("--episodes", type=int, required=True)
    gen.add_argument("--shard-size", type=int, default=50)
    gen.add_argument("--first-seed", type=int, default=0)
    gen.add_argument("--workers", type=int, default=None, help="local processes (default: all cores)")
    gen.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                     help="run on Ray: no ADDRESS starts a local instance, else ray.init(address=ADDRESS)")
    gen.add_argument("--expert-runs", type=int, default=16, help="M, random starts of the expert")
    _env_arguments(gen)

    train = commands.add_parser("train", help="behaviour cloning")
    train.add_argument("--data", type=Path, nargs="+", required=True)
    train.add_argument("--out", type=Path, required=True, help="checkpoint path (.pt)")
    train.add_argument("--k-hops", type=int, default=2)
    train.add_argument("--width", type=int, default=64)
    train.add_argument("--layers", type=int, default=2)
    train.add_argument("--edge-scale", type=float, default=GNNConfig().edge_scale)
    train.add_argument("--area-offsets", action="store_true",
                       help="beyond the paper: also feed each robot p - g (see policies.gnn)")
    _train_arguments(train)

    dag = commands.add_parser("dagger", help="DAgger rounds starting from a checkpoint")
    dag.add_argument("--data", type=Path, nargs="+", required=True, help="expert datasets to aggregate with")
    dag.add_argument("--init", type=Path, required=True, help="checkpoint to start from")
    dag.add_argument("--out", type=Path, required=True, help="checkpoint path (.pt)")
    dag.add_argument("--rounds", type=int, default=3)
    dag.add_argument("--episodes-per-round", type=int, default=500)
    dag.add_argument("--first-seed", type=int, default=1_000_000, help="seeds of the rollouts (keep apart from data)")
    dag.add_argument("--rollouts", type=Path, default=None, help="where to keep the relabelled rollouts")
    dag.add_argument("--beta", type=float, default=0.0,
                     help="round i drives with the expert with probability beta^(i+1) (default 0: the GNN alone)")
    dag.add_argument("--validation-episodes", type=int, default=0,
                     help="score every round by mean final J on this many held-out episodes and keep the best")
    dag.add_argument("--validation-first-seed", type=int, default=2_000_000)
    dag.add_argument("--action-gain", type=float, default=1.0,
                     help="gain on the GNN's outputs while it drives and is scored (default 1, the raw outputs: "
                          "with the shipped models' gains in the loop DAgger made them worse); choose the deployed "
                          "gain afterwards with `gain`")
    _train_arguments(dag)

    gain = commands.add_parser("gain", help="choose a checkpoint's action gain on held-out episodes")
    gain.add_argument("--checkpoint", type=Path, required=True)
    gain.add_argument("--gains", type=float, nargs="+", required=True, help="candidate gains")
    gain.add_argument("--episodes", type=int, default=2000)
    gain.add_argument("--first-seed", type=int, default=2_000_000, help="seeds of the held-out episodes")
    gain.add_argument("--write", action="store_true", help="store the best gain in the checkpoint's metadata")

    args = parser.parse_args(argv)
    command = "python -m imitation " + shlex.join(argv)
    if args.command == "generate":
        manifest = generate(args.out, _env_config(args), args.episodes, args.shard_size, args.first_seed,
                            expert={"n_runs": args.expert_runs}, workers=args.workers,
                            ray_address=args.ray or None, use_ray=args.ray is not None)
        print(f"{manifest['episodes']} episodes in {args.out}")
    elif args.command == "train":
        manifests = _manifests(args.data)
        env_config = _dataset_config(manifests)
        data = load(args.data)
        architecture = GNNConfig(k_hops=args.k_hops, width=args.width, layers=args.layers, edge_scale=args.edge_scale,
                                 area_offsets=args.area_offsets)
        if architecture.area_offsets:
            data = with_area_offsets(data, env_config)
        result = train_bc(data, architecture, _train_config(args), log_csv=args.log, tensorboard=args.tensorboard)
        summary = _data_summary(args.data, manifests, data)
        save_checkpoint(args.out, result.model,
                        checkpoint_metadata(env_config, summary, result, _train_config(args), command))
        print(f"best validation loss {result.best_val_loss:.5f} at epoch {result.best_epoch}; wrote {args.out}")
    elif args.command == "gain":
        _choose_gain(args, command)
    else:
        manifests = _manifests(args.data)
        env_config = _dataset_config(manifests)
        data = load(args.data)
        model, metadata = load_checkpoint(args.init)
        rollouts = args.rollouts or args.out.with_suffix(".rollouts")
        validation = range(args.validation_first_seed, args.validation_first_seed + args.validation_episodes)
        result, rounds = dagger(model, data, env_config, args.rounds, args.episodes_per_round, args.first_seed,
                                rollouts, _train_config(args), beta=args.beta, validation_seeds=validation,
                                log_csv=args.log, tensorboard=args.tensorboard, action_gain=args.action_gain)
        extra = {"dagger_rounds": rounds, "initial_checkpoint": str(args.init), "initial_training": metadata.get("training"),
                 "action_gain": args.action_gain}
        summary = _data_summary(args.data, manifests, data)
        save_checkpoint(args.out, result.model,
                        checkpoint_metadata(env_config, summary, result, _train_config(args), command, extra))
        print(f"DAgger done ({args.rounds} rounds); best validation loss {result.best_val_loss:.5f}; wrote {args.out}")


def _choose_gain(args: argparse.Namespace, command: str) -> None:
    """Sweep the candidate gains of `args.checkpoint`, print the table, and with --write store the best."""
    model, metadata = load_checkpoint(args.checkpoint)
    env_config = CoverageConfig.from_json(metadata["env_config"]) if "env_config" in metadata else CoverageConfig()
    seeds = list(range(args.first_seed, args.first_seed + args.episodes))
    best, table = select_action_gain(model, env_config, seeds, args.gains)
    print(f"{'gain':>8}{'mean J':>10}{'s.e.':>8}{'median J':>10}")
    for row in table:
        print(f"{row['gain']:>8g}{row['mean']:>10.2f}{row['sem']:>8.2f}{row['median']:>10.2f}")
    print(f"best gain {best:g} (highest mean final J over seeds {seeds[0]}-{seeds[-1]})")
    if args.write:
        kept = {key: value for key, value in metadata.items() if key not in RESERVED_METADATA}
        kept["action_gain"] = best
        kept["action_gain_selection"] = {"command": command, "seeds": [seeds[0], seeds[-1]], "sweep": table}
        save_checkpoint(args.checkpoint, model, kept)
        print(f"stored action_gain={best:g} in {args.checkpoint}")


if __name__ == "__main__":
    main()
