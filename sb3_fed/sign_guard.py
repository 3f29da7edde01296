"""SignGuard: a norm filter and a sign-statistics filter, then a clipped mean (replaces the mean of Alg. 1 line 13).

"A little is enough" (:class:`sb3_fed.faults.LittleIsEnough`) sends m - z s, the honest mean
shifted by z standard deviations in every coordinate. Each coordinate lies inside the honest
spread, so distances (Krum, centered clipping) and coordinate-wise ranks (median, trimmed mean) do
not give it away. Its signs do: where the nodes disagree (|m| < z s, most coordinates of a policy
gradient) the shifted vector is negative, so its share of positive coordinates is far below an
honest gradient's. Xu et al. (ICDCS 2022, "Byzantine-robust federated learning through
collaborative malicious gradient filtering", https://arxiv.org/abs/2109.05872) filter on that
share. See ``docs/modules/byzantine.md``, "SignGuard".

What it does not stop: an attacker whose signs and norm look honest, e.g. a sign flipper of a
gradient with as many positive as negative coordinates; its norm is clipped to the median norm.
"""

from __future__ import annotations

import numpy as np
import torch as th

from sb3_fed.aggregation_base import AggregationStrategy, check_gradients, check_positive


class SignGuard(AggregationStrategy):
    """
    SignGuard (Xu et al., 2022) on the rows mu_n of one epoch, with M = median_n ||mu_n||_2:

    1. norm filter: S_1 = {n : lower M <= ||mu_n||_2 <= upper M};
    2. sign filter: with the sign statistics x_n = (share of positive, of zero, of negative
       coordinates of mu_n) and x~ their coordinate-wise median over the rows,
       S_2 = {n : ||x_n - x~||_2 <= radius};
    3. mu = mean over S = S_1 ∩ S_2 of mu_n min(1, M / ||mu_n||_2) (S_1 if the intersection is
       empty; it never is with an honest majority).

    Step 2 departs from the paper, which clusters the x_n with mean shift and keeps the largest
    cluster: with an honest majority the median lies inside the honest cluster, and a fixed
    radius needs no bandwidth estimate, which for 5 nodes splits the honest ones apart. The sign
    statistics use every coordinate, not a random subset. It tolerates f < N / 2, the median's
    breakdown point. :attr:`selected` holds the rows kept by the last call, :attr:`last_signs`
    their sign statistics (N, 3).

    :param radius: Largest distance of a row's sign statistics from their median, in shares
        (> 0). The default, 0.05, is about 10 times the honest nodes' spread on the SAGIN
        federation (docs/modules/byzantine.md).
    :param lower: Norm filter's lower bound, a multiple of the median norm (> 0; the paper's 0.1).
    :param upper: Norm filter's upper bound, a multiple of the median norm (> ``lower``; the
        paper's 3.0).
    """

    name = "sign_guard"

    def __init__(self, radius: float = 0.05, lower: float = 0.1, upper: float = 3.0):
        super().__init__()
        self.radius = check_positive(radius, "radius")
        self.lower = check_positive(lower, "lower")
        self.upper = check_positive(upper, "upper")
        if self.upper <= self.lower:
            raise ValueError(f"upper must be > lower ({self.lower}), got {upper!r}")
        self.last_signs: np.ndarray | None = None

    def max_faulty(self, n_nodes: int) -> int | None:
        return (n_nodes - 1) // 2

    @staticmethod
    def sign_statistics(gradients: th.Tensor) -> th.Tensor:
        """
        :param gradients: mu_n, shape (N, D).
        :return: Shape (N, 3), float64: each row's share of positive, zero and negative coordinates.
        """
        grads = gradients.detach()
        positive = (grads > 0).double().mean(dim=1)
        negative = (grads < 0).double().mean(dim=1)
        return th.stack([positive, 1.0 - positive - negative, negative], dim=1)

    def __call__(self, gradients: th.Tensor) -> th.Tensor:
        check_gradients(gradients, self.name)
        norms = gradients.detach().double().norm(dim=1)
        median_norm = norms.quantile(0.5)  # for even N the mean of the two middle norms
        by_norm = (norms >= self.lower * median_norm) & (norms <= self.upper * median_norm)
        signs = self.sign_statistics(gradients)
        by_sign = (signs - signs.quantile(0.5, dim=0)).norm(dim=1) <= self.radius
        kept = by_norm & by_sign
        if not bool(kept.any()):
            kept = by_norm
        scale = th.where(norms > median_norm, median_norm / norms.clamp_min(1e-300), th.ones_like(norms))
        self.selected = kept.cpu().numpy()
        self.last_signs = signs.cpu().numpy()
        rows = kept.nonzero().squeeze(1).to(gradients.device)
        weights = scale[kept].to(dtype=gradients.dtype, device=gradients.device)
        return (gradients[rows] * weights.unsqueeze(1)).mean(dim=0)

    def __repr__(self) -> str:
        return f"SignGuard(radius={self.radius}, lower={self.lower}, upper={self.upper})"
