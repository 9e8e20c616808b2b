"""The paper's experiments (Sec. V): exp1-exp4, qualitative, all (`COMMAND --help` says which).

`python -m benchmarks exp1|exp2|exp3|exp4|qualitative|all [--quick] [--out DIR] [--models DIR]`.

===============  =========================================================================================
command          what it reproduces (Gosrich et al., ICRA 2022)
===============  =========================================================================================
``exp1``         Exp. 1: Lloyd vs the K = 2 GNN vs the clairvoyant expert, N = 10, r = 2: mean and median
                 final J, reward advantage vs time (Fig. 4 left), peaks covered (Fig. 4 right), histogram
                 of the final J (Fig. 5). Paper: Lloyd -65.2, GNN -14.3, expert > -1; peaks 45 % vs 65 %.
``exp2``         Exp. 2: GNNs with K = 0, 1, 2 hops, the K = 2 GNN with communication removed at test time,
                 and Lloyd: J vs time (Fig. 6). Paper: K2 > K1 > K0 ≳ Lloyd; ablated K2 well below K2.
``exp3``         Exp. 3: four GNNs trained with r ∈ {1, 2, 3, 4}, each tested on all four radii: heatmap of
                 the mean final reward advantage over Lloyd in the same test conditions (Fig. 8 left).
                 Paper: at least 12 of 16 cells beat Lloyd, best in the train conditions.
``exp4``         Exp. 4: the same with N ∈ {5, 10, 20, 30} robots (Fig. 8 right). Paper: all 16 beat Lloyd.
``qualitative``  Fig. 7: Lloyd (dashed) vs GNN (solid) paths over the density in the training setting, with
                 N = 20 and m = 3 peaks, in a 20 x 20 square and in the non-convex L-shaped room; and one
                 episode of each controller as a GIF.
``all``          all of the above, in that order, sharing models.
===============  =========================================================================================

Options (every command): ``--out DIR`` (one folder per run; default ``runs/experiments`` or
``runs/experiments-quick``), ``--models DIR`` (model cache, default ``runs/models``), ``--quick``,
``--trials N``, ``--first-seed S`` (evaluation seeds S .. S + N - 1, default 10 000, the seeds of
``benchmarks main``), ``--no-shipped`` (train the N = 10, r = 2 models too instead of using the
shipped checkpoints), ``--train-episodes`` / ``--epochs`` (override the mode's training sizes),
``--workers`` (data-generation processes), ``--no-progress``.

``--tiny`` (hidden from ``--help``; for CI and `tests/benchmarks/test_experiments.py`): 2 trials of 6 steps,
datasets of 4 expert episodes (expert M = 2), 1 epoch; it never uses the shipped checkpoints (their
env config has T = 64), so every model, K = 0, 1, 2 included, is trained into ``--models``. The
numbers it prints mean nothing; it checks that every figure and table is produced.

Sizes of the modes (``TrainingSizes`` of every model that is trained; evaluation seeds are shared
by all controllers, so every comparison is on identical starts and densities):

==========================  ================  ================  =======================
quantity                    full (default)    ``--quick``       ``--tiny``
==========================  ================  ================  =======================
trials per controller/cell  100               20                2
episode length T            64                64                6
expert episodes per model   2000              120               4
expert restarts M (data)    16                8                 2 (20 Lloyd iterations)
BC epochs / batch / lr      40 / 256 / 1e-3   12 / 256 / 1e-3   1 / 32 / 1e-3
qualitative candidates      10                5                 2
models trained (at most)    9                 9                 9
==========================  ================  ================  =======================

Time on a 2-core machine (estimates from measured per-episode and per-sample costs, not from a
whole run): ``all --quick`` about 6 minutes, the full ``all`` about 1.5 to 2 hours when all nine
models must be trained (about 1.3 hours with the shipped K = 0, 1, 2 models), dominated by the
expert datasets of N = 20 and N = 30; ``all --tiny`` takes about 20 seconds.

Which models: exp1, exp2's K = 2, exp3's r = 2 row and exp4's N = 10 row are one and the same model:
the shipped ``paper-k2`` (``GNNPolicy.pretrained``) when its recorded env config is the paper config,
otherwise a K = 2 model trained through ``imitation`` at the mode's sizes and cached; exp2's K = 0
and K = 1 likewise (``paper-k0``, ``paper-k1``). The other six models of exp3/exp4 are always
trained (see `benchmarks.models`). exp1, exp2 and the qualitative figures drive each model with its
own action gain (the shipped models' selected one, 1 for a trained one); exp3 and exp4 drive every
model with gain 1, so that their rows compare like with like. Training datasets use seeds 0 .., the evaluations
``--first-seed`` .., and the runner refuses overlapping ranges. The expert used for evaluation has
M = 16 restarts (`policies.expert.N_RUNS`; 2 in tiny mode). Every GNN has the paper's architecture
(L = 2, λ = 64, MLP 32) and `GNNConfig`'s fixed input scaling, whatever the training N and r.

Resuming: models are cached in ``--models`` keyed by their training config, and every evaluation
(controller x test config x seeds) is cached as JSON under ``OUT/<experiment>/evaluations/``, so a
rerun with the same ``--out`` skips what is done. Outputs, per experiment folder ``OUT/<exp>/``:
PNG figures, ``experiment.json`` (every number of the experiment and the models used), CSVs, and
for exp1/exp2 the standard ``summary.json``, ``final.csv``, ``per_step.csv``, ``episodes.json`` of
`benchmarks.baselines.write_results`; ``OUT/results.md`` puts our numbers next to the paper's and
``OUT/run.json`` records the mode, sizes, models and timings.

Layout: `benchmarks.experiments.modes` (`Mode`, `MODES`), `.context` (`Context`: sizes, seeds,
models, cached evaluations), `.runners` (`exp1` .. `exp4`, `qualitative`, `RUNNERS`), `.report`
(`write_report`), `.cli` (`add_arguments`, `run`); this package re-exports them.
"""

from benchmarks.experiments.cli import add_arguments, context_from_args, run
from benchmarks.experiments.context import Context
from benchmarks.experiments.modes import MODES, Mode
from benchmarks.experiments.report import write_report
from benchmarks.experiments.runners import EXPERIMENTS, RUNNERS, exp1, exp2, exp3, exp4, qualitative

__all__ = ["EXPERIMENTS", "MODES", "RUNNERS", "Context", "Mode", "add_arguments", "context_from_args", "exp1", "exp2",
           "exp3", "exp4", "qualitative", "run", "write_report"]
