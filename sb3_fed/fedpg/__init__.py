"""FedPG: federated policy gradient with adaptive personalisation (paper Sec. IV).

The names below are imported on first use (PEP 562): importing a submodule such as
``sb3_fed.fedpg.policies`` then does not import the algorithm, whose modules import the
modules that import the policies (``sb3_fed.local_learners``), which would be a cycle.
"""

import importlib
from typing import Any

_EXPORTS = {
    "PAPER_TRACE_BUDGET": "sb3_fed.fedpg.base",
    "FederatedAlgorithm": "sb3_fed.fedpg.base",
    "FederatedPolicyGradient": "sb3_fed.fedpg.fedpg",
    "FedPG": "sb3_fed.fedpg.fedpg",
    "FedPolicy": "sb3_fed.fedpg.policies",
    "HybridMlpPolicy": "sb3_fed.fedpg.policies",
    "MlpPolicy": "sb3_fed.fedpg.policies",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
