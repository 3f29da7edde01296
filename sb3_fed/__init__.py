"""sb3-fed: federated, personalised policy gradients for Stable-Baselines3.

``FedPG`` (FedPG-AP / -FP / -NP) and the ``IndependentSVRPG`` baseline of the paper
"Adaptive Personalized Federated Reinforcement Learning for RIS-Assisted Aerial Relays in
SAGINs with Fluid Antennas" (Sec. IV), as a Stable-Baselines3 ``OnPolicyAlgorithm``.

The names below are imported on first use (PEP 562), for start-up time: ``sagin-fed --help``
and ``import sb3_fed.experiments.grid`` then do not import torch.
"""

from sb3_fed.lazy_exports import lazy_exports

__version__ = "0.1.0"

_EXPORTS = {
    "AggregationStrategy": "sb3_fed.aggregation",
    "MeanAggregation": "sb3_fed.aggregation",
    "FedCallback": "sb3_fed.callbacks",
    "FedCallbackList": "sb3_fed.callbacks",
    "NonFiniteGradientError": "sb3_fed.estimators",
    "PAPER_TRACE_BUDGET": "sb3_fed.fedpg",
    "FederatedPolicyGradient": "sb3_fed.fedpg",
    "FedPG": "sb3_fed.fedpg",
    "IndependentSVRPG": "sb3_fed.svrpg",
    "AdaptivePersonalization": "sb3_fed.personalization",
    "FixedPersonalization": "sb3_fed.personalization",
    "NoPersonalization": "sb3_fed.personalization",
    "PersonalizationStrategy": "sb3_fed.personalization",
}

__all__ = sorted([*_EXPORTS, "__version__"])


__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
