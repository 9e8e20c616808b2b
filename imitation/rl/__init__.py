"""PPO for the GNN controller on the batched TorchRL env: MAPPO from scratch, or fine-tuning of an
imitation checkpoint (docs/rl.md; the algorithm is `imitation.rl.ppo`'s docstring).

`config` (`RLConfig`), `networks` (the actor and the critic), `ppo` (`train_ppo`), `records`
(state file, logs, learning curve, checkpoint metadata).
"""

from imitation.rl.config import RLConfig
from imitation.rl.networks import GNNActorNet, StateCritic, fold_gain, limit_speed
from imitation.rl.ppo import RLResult, train_ppo
from imitation.rl.records import BUDGET, learning_curve, read_state, rl_metadata, run_record

__all__ = ["BUDGET", "GNNActorNet", "RLConfig", "RLResult", "StateCritic", "fold_gain", "learning_curve",
           "read_state", "rl_metadata", "run_record", "limit_speed", "train_ppo"]
