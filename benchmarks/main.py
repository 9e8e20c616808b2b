"""`python -m benchmarks main`: the README's main job.

Evaluates the shipped K = 2 GNNs (`GNNPolicy.pretrained("paper-k2")`, behaviour cloning,
``"paper-k2-dagger"``, ``"paper-k2-rl"`` (PPO from it, gain 1), and ``"paper-k2-area"``,
``"paper-k2-area-dagger"``, ``"paper-k2-area-rl"``, which also take the area offsets p - g beyond
the paper's input; each with its selected action gain), Lloyd's algorithm and the clairvoyant expert on
the paper config from identical starts; prints the table and, per GNN, the share of episodes it beats Lloyd in and the
fraction of the Lloyd -> expert gap in final J it closes (of the means and of the medians), each
with a 95 % confidence interval from a paired bootstrap over the episodes; writes the results
(`comparison.json` among them), the figures and a picture of one episode of each controller.

To choose between models (e.g. an RL run's checkpoint against the shipped one), ``--controllers``
keeps some of the shipped GNNs (Lloyd and the expert always run), ``--checkpoint NAME=PATH`` adds
a checkpoint of the paper config as controller NAME (with its recorded action gain), and
``--versus NAME`` adds to every other learned controller the paired difference of its mean final J
and NAME's, with its 95 % interval. Choose on validation seeds (`coverage_env.seeds.VALIDATION`),
and report the chosen model on held-out ones. ``--no-communication`` adds, after each learned
controller, the same weights with every edge removed at test time (``GNNPolicy(...,
communication=False)``: exp2's ablation, here on the main job's episodes and with its intervals).
"""

from __future__ import annotations

import argparse
import shlex
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.stats import bootstrap

from benchmarks.baselines import write_results
from benchmarks.evaluate import evaluate
from coverage_env.cli import nonnegative_int, output_folder, positive_int
from coverage_env.config import CoverageConfig
from coverage_env.env import CoverageEnv
from coverage_env.files import write_json_atomic
from coverage_env.seeds import TEST, check_seed_use
from policies import ExpertPolicy, LloydPolicy


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trials", type=positive_int, default=100, help="episodes per controller")
    parser.add_argument("--first-seed", type=nonnegative_int, default=TEST.first, help="seed of the first episode")
    parser.add_argument("--out", type=output_folder, default=Path("runs/main"), help="output folder")
    parser.add_argument("--controllers", nargs="+", metavar="NAME", choices=CHECKPOINTS,
                        help="the shipped GNNs to evaluate (all when not given); Lloyd and the expert always run")
    parser.add_argument("--checkpoint", action="append", default=[], type=_named_checkpoint, metavar="NAME=PATH",
                        help="also evaluate this checkpoint as controller NAME (repeatable; split at the last '=')")
    parser.add_argument("--versus", metavar="NAME",
                        help="add each learned controller's paired difference in mean final J to controller NAME's")
    parser.add_argument("--no-communication", action="store_true",
                        help="also evaluate each learned controller with its edges removed (row 'NAME, no communication')")


def _named_checkpoint(text: str) -> tuple[str, Path]:
    name, separator, path = text.rpartition("=")  # names may hold "=" ("GNN (K=2, ...)"), paths rarely do
    if not separator or not name or not path:
        raise argparse.ArgumentTypeError(f"expected NAME=PATH, got {text!r}")
    if name in CHECKPOINTS or name in ("Lloyd", "Expert"):
        raise argparse.ArgumentTypeError(f"{name!r} is already a controller of the main job; choose another name")
    if not Path(path).is_file():
        raise argparse.ArgumentTypeError(f"no checkpoint file {path!r}")
    return name, Path(path)


#: The shipped K = 2 GNNs of the main job (behaviour cloning, DAgger and PPO fine-tuning, each
#: without and with area offsets): row name -> checkpoint name.
CHECKPOINTS = {
    "GNN (K=2)": "paper-k2",
    "GNN (K=2, DAgger)": "paper-k2-dagger",
    "GNN (K=2, area offsets)": "paper-k2-area",
    "GNN (K=2, area offsets, DAgger)": "paper-k2-area-dagger",
    "GNN (K=2, RL)": "paper-k2-rl",
    "GNN (K=2, area offsets, RL)": "paper-k2-area-rl",
}


def without_communication(name: str) -> str:
    """The row name of controller `name` with communication ablated: "GNN (K=2, RL)" ->
    "GNN (K=2, RL, no communication)", as exp2 names it; "mine" -> "mine (no communication)"."""
    return f"{name[:-1]}, no communication)" if name.endswith(")") and "(" in name else f"{name} (no communication)"


def controllers(shipped: Sequence[str] = tuple(CHECKPOINTS)) -> dict:
    """Lloyd, the `shipped` GNNs (row names of `CHECKPOINTS`; default all) and the expert."""
    from policies.gnn import GNNPolicy

    return {"Lloyd": LloydPolicy(), **{name: GNNPolicy.pretrained(CHECKPOINTS[name]) for name in shipped},
            "Expert": ExpertPolicy()}


def run(args: argparse.Namespace) -> None:
    from imitation.provenance import used_seeds
    from policies.gnn import GNNPolicy

    config = CoverageConfig()
    seeds = range(args.first_seed, args.first_seed + args.trials)
    names = [name for name, _ in args.checkpoint]
    if len(set(names)) < len(names):
        raise SystemExit(f"--checkpoint names must differ, got {names}")
    kept = [name for name in CHECKPOINTS if not args.controllers or name in args.controllers]
    shipped = controllers(kept)
    learned = {name: shipped[name] for name in kept}
    learned.update({name: GNNPolicy.from_checkpoint(path, expected_config=config) for name, path in args.checkpoint})
    if args.no_communication:
        learned = _with_ablations(learned)
    policies = {"Lloyd": shipped["Lloyd"], **learned, "Expert": shipped["Expert"]}
    if args.versus is not None and args.versus not in policies:
        raise SystemExit(f"--versus {args.versus!r} is not among the controllers: {', '.join(policies)}")
    used = {}
    for name, policy in learned.items():
        used.update(used_seeds(policy.metadata or {}, name))
    try:
        check_seed_use({}, reporting={"evaluation": seeds}, learned=used)
    except ValueError as error:
        raise SystemExit(f"error: {error}") from None
    results = {name: evaluate(policy, config, seeds, progress=name) for name, policy in policies.items()}
    write_results(results, args.out, "Lloyd vs GNN vs expert (N=10, r=2)")
    comparison = compare_to_baselines(results, versus=args.versus)
    for name, row in comparison.items():
        print(f"{name}: beats Lloyd in {_percent(row, 'beats_lloyd', 0)} of episodes; closes "
              f"{_percent(row, 'gap_closed_mean', 1)} of the mean and {_percent(row, 'gap_closed_median', 1)} "
              f"of the median Lloyd -> expert gap (95 % bootstrap intervals)"
              + (f"; mean J minus {args.versus}'s: {_difference(row)}" if "versus" in row else ""))
    write_json_atomic(args.out / "comparison.json", comparison)
    parts = ["python -m benchmarks main", f"--trials {args.trials}", f"--first-seed {args.first_seed}",
             f"--out {args.out}"]
    if args.controllers:
        parts.append(f"--controllers {shlex.join(args.controllers)}")
    parts += [f"--checkpoint {shlex.quote(f'{name}={path}')}" for name, path in args.checkpoint]
    if args.versus:
        parts.append(f"--versus {shlex.quote(args.versus)}")
    if args.no_communication:
        parts.append("--no-communication")
    command = " ".join(parts)
    (args.out / "results.md").write_text(results_markdown(results, comparison, seeds, command))
    picture = args.out / "episode.png"
    draw_episode(policies, config, args.first_seed, picture)
    print(f"wrote {args.out / 'results.md'}, {picture}")


def _with_ablations(learned: dict) -> dict:
    """The GNNs `learned`, each followed by its communication ablation (`GNNPolicy.copy`)."""
    clash = sorted(set(map(without_communication, learned)) & set(learned))
    if clash:
        raise SystemExit(f"--checkpoint names {clash} are --no-communication's rows")
    ablated = {}
    for name, policy in learned.items():
        ablated[name] = policy
        ablated[without_communication(name)] = policy.copy(communication=False)
    return ablated


#: The paper's figures (Sec. V-B, Experiment 1; given in the text, not in a table): mean final J
#: and peaks covered. Its expert's J is only said to be above -1.
PAPER_FIGURES = {"Lloyd": "−65.2, 45 %", "GNN (K=2)": "−14.3, 65 %", "Expert": "> −1"}


def results_markdown(results: dict, comparison: dict, seeds: range, command: str) -> str:
    """The main job's table as Markdown: per controller mean / median final J, peaks covered, and
    for the learned ones the share of episodes beating Lloyd, the gap closed (mean / median) and,
    when `comparison` has them, the paired mean-J differences, with their 95 % intervals, beside
    the paper's figures."""
    versus = next((row["versus"] for row in comparison.values() if "versus" in row), None)
    lines = [f"Paper config, {len(seeds)} episodes (seeds {seeds.start:,}–{seeds.stop - 1:,}); written by `{command}`.",
             "", "| controller | mean J | median J | peaks covered | beats Lloyd | gap closed, mean / median "
             + (f"| mean J − {versus}'s (paired) " if versus else "") + "| paper: mean J, peaks |",
             "|---|---:|---:|---:|---:|---:|" + ("---:|" if versus else "") + "---:|"]
    for name, result in results.items():
        summary = result.summary()
        row = comparison.get(name)
        beats = _percent(row, "beats_lloyd", 0) if row else ""
        gap = f"{_percent(row, 'gap_closed_mean', 1)} / {_percent(row, 'gap_closed_median', 1)}" if row else ""
        difference = f"{_difference(row)} | " if row and "versus" in row else ("| " if versus else "")
        lines.append(f"| {name} | {summary['mean_final_reward']:.2f} | {summary['median_final_reward']:.2f} | "
                     f"{100 * summary['mean_final_peaks_covered']:.1f} % | {beats} | {gap} | {difference}"
                     f"{PAPER_FIGURES.get(name, '')} |")
    return "\n".join(lines) + "\n"


def compare_to_baselines(results: dict, resamples: int = 9999, seed: int = 0, versus: str | None = None) -> dict:
    """Per learned controller: share of episodes beating Lloyd, and the gap to the expert closed;
    with `versus` (a controller's name), also ``mean_difference``: the mean over the episodes of
    its final J minus controller `versus`'s (and ``versus``, that name; not for `versus` itself).

    Every figure ``X`` comes with ``X_ci95``, the 95 % percentile interval of `resamples` paired
    bootstrap resamples of the episodes (`scipy.stats.bootstrap`; the same episodes for the
    controller, Lloyd, the expert and `versus` in each resample, as they share their starts).
    """
    lloyd, expert = results["Lloyd"].final_rewards, results["Expert"].final_rewards
    figures = {"beats_lloyd": _beats_lloyd, "gap_closed_mean": _gap_closed(np.mean),
               "gap_closed_median": _gap_closed(np.median)}
    comparison = {}
    for name, result in results.items():
        if name in ("Lloyd", "Expert"):
            continue
        row = {}
        for figure, statistic in figures.items():
            _add_figure(row, figure, statistic, (result.final_rewards, lloyd, expert), resamples, seed)
        if versus is not None and name != versus:
            row["versus"] = versus
            _add_figure(row, "mean_difference", _mean_difference,
                        (result.final_rewards, results[versus].final_rewards), resamples, seed)
        comparison[name] = row
    return comparison


def _add_figure(row: dict, figure: str, statistic, episodes: tuple, resamples: int, seed: int) -> None:
    row[figure] = float(statistic(*episodes))
    interval = bootstrap(episodes, statistic, n_resamples=resamples, vectorized=True, paired=True, axis=-1,
                         method="percentile", rng=np.random.default_rng(seed)).confidence_interval
    row[f"{figure}_ci95"] = [float(interval.low), float(interval.high)]


def _mean_difference(final: np.ndarray, other: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(final - other, axis=axis)


def _beats_lloyd(final: np.ndarray, lloyd: np.ndarray, expert: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(final > lloyd, axis=axis)


def _gap_closed(centre):
    """(centre(final) - centre(lloyd)) / (centre(expert) - centre(lloyd)) over the episode axis."""

    def statistic(final: np.ndarray, lloyd: np.ndarray, expert: np.ndarray, axis: int = -1) -> np.ndarray:
        base = centre(lloyd, axis=axis)
        return (centre(final, axis=axis) - base) / (centre(expert, axis=axis) - base)

    return statistic


def _difference(row: dict) -> str:
    low, high = row["mean_difference_ci95"]
    return f"{row['mean_difference']:+.2f} [{low:+.2f}, {high:+.2f}]"


def _percent(row: dict, figure: str, decimals: int) -> str:
    low, high = row[f"{figure}_ci95"]
    return f"{100 * row[figure]:.{decimals}f} % [{100 * low:.{decimals}f}, {100 * high:.{decimals}f}]"


def draw_episode(policies: dict, config: CoverageConfig, seed: int, path: Path) -> None:
    """The last frame of one episode (same seed) per controller, one panel each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(policies), 1, figsize=(12, 1.6 * len(policies)), squeeze=False)
    for axis, (name, policy) in zip(axes[:, 0], policies.items()):
        env = CoverageEnv(render_mode="rgb_array", config=config)
        observations, infos = env.reset(seed=seed)
        policy.reset(env)
        while env.agents:
            observations, _, _, _, infos = env.step(policy.act(observations, infos))
        axis.imshow(env.render())
        axis.set_title(f"{name}: final configuration (x down, y to the right; circles: sensing disks)", fontsize=9)
        axis.axis("off")
        env.close()
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
