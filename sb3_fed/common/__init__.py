"""Pieces shared by the algorithms of sb3-fed and usable with stock SB3 algorithms.

The policy names are imported on first use (PEP 562), for start-up time: the light modules
``checks``, ``constants`` and ``federation`` then import no torch.
"""

from sb3_fed.lazy_exports import lazy_exports

_EXPORTS = {
    "BoxHybridDistribution": "sb3_fed.common.hybrid_policy",
    "HybridActorCriticPolicy": "sb3_fed.common.hybrid_policy",
    "HybridTorchDistribution": "sb3_fed.common.hybrid_policy",
    "check_flat_hybrid_action_space": "sb3_fed.common.hybrid_policy",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
