"""FedPG: federated policy gradient with adaptive personalisation (paper Sec. IV).

The names below are imported on first use (PEP 562): importing a submodule such as
``sb3_fed.fedpg.policies`` then does not import the algorithm, whose modules import the
modules that import the policies (``sb3_fed.local_learners``), which would be a cycle.
"""

from sb3_fed.lazy_exports import lazy_exports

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


__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
