"""What the pilots here share: tuned-beyond-paper's FedPG-AP run on a tuning seed, and its validation.

``build(SEED)`` makes the run's federation and model (paper budget, federation and training seed
SEED, one thread); ``report(model, fed, **extra)`` validates every node on 10 fresh environments
(seed 3,000,017), as the studies do, and prints one JSON line: ``extra``, the mean rate, each
node's rate, then ``extra_after``. Not part of the package.
"""

import json
from typing import Any

import torch

from sb3_fed.evaluation import model_policy, validate_federation
from sb3_fed.experiments import hparams as hp
from sb3_fed.experiments.grid import RunSpec
from sb3_fed.experiments.models import build_model, make_run_federation


def build(seed: int) -> tuple[Any, Any]:
    """The federation and the model of tuned-beyond-paper's FedPG-AP entry on tuning seed ``seed``."""
    torch.set_num_threads(1)
    fields = hp.settings_for(hp.load("tuned-beyond-paper"), "paper")["fedpg-ap"]
    spec = RunSpec.from_budget("fedpg-ap", "paper", **fields, seed=seed, federation_seed=seed)
    fed = make_run_federation(spec)
    return fed, build_model(spec, fed)


def report(model: Any, fed: Any, extra: dict[str, Any], extra_after: dict[str, Any] | None = None) -> None:
    """Validate every node (10 fresh environments, seed 3,000,017) and print the JSON line."""
    res = validate_federation(lambda n: model_policy(model, node=n), fed, n_runs=10, seed=3000017)
    line = {**extra, "rate": res["all"].mean_rate}
    line["nodes"] = [round(res[f"node_{n}"].mean_rate) for n in range(fed.n_nodes)]
    print(json.dumps({**line, **(extra_after or {})}))
