"""FedPG: federated policy gradient with adaptive personalisation (paper Sec. IV)."""

from sb3_fed.fedpg.fedpg import PAPER_TRACE_BUDGET, FederatedPolicyGradient, FedPG, IndependentSVRPG
from sb3_fed.fedpg.policies import FedPolicy, HybridMlpPolicy, MlpPolicy

__all__ = [
    "PAPER_TRACE_BUDGET",
    "FedPG",
    "FedPolicy",
    "FederatedPolicyGradient",
    "HybridMlpPolicy",
    "IndependentSVRPG",
    "MlpPolicy",
]
