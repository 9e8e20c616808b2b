"""Controllers for the coverage task, all behind the protocol of `policies.base.Policy`.

* `LloydPolicy`: Lloyd's limited-range law from each robot's observation.
* `ExpertPolicy`: the clairvoyant expert (best of M full-information Lloyd runs, Hungarian
  assignment, speed-limited P-control), through `env.oracle()`.
* `DecentralizedCVT`, `CentralizedCVT`, `ClairvoyantCVT`: CoverageControl's CVT baselines on
  explored maps (`policies.cvt`).
* `GNNPolicy`: the paper's graph neural network controller (`policies.gnn`, needs torch).
"""

from policies.base import Policy
from policies.cvt import CentralizedCVT, ClairvoyantCVT, DecentralizedCVT
from policies.expert import ExpertPlan, ExpertPolicy
from policies.lloyd import LloydPolicy

__all__ = ["CentralizedCVT", "ClairvoyantCVT", "DecentralizedCVT", "ExpertPlan", "ExpertPolicy", "LloydPolicy", "Policy"]


def __getattr__(name: str):
    if name == "GNNPolicy":
        from policies.gnn import GNNPolicy

        return GNNPolicy
    raise AttributeError(f"module 'policies' has no attribute {name!r}")
