"""Pieces shared by the algorithms of sb3-fed and usable with stock SB3 algorithms."""

from sb3_fed.common.hybrid_policy import (
    BoxHybridDistribution,
    HybridActorCriticPolicy,
    HybridTorchDistribution,
    check_flat_hybrid_action_space,
)

__all__ = [
    "BoxHybridDistribution",
    "HybridActorCriticPolicy",
    "HybridTorchDistribution",
    "check_flat_hybrid_action_space",
]
