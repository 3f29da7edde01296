"""Byzantine-robust aggregation rules from the distributed-learning literature.

Each rule replaces the mean of Alg. 1 line 13 and tolerates up to f Byzantine nodes (gradients
that may be anything) among N, as stated by :meth:`~sb3_fed.aggregation.AggregationStrategy.max_faulty`:

- :class:`CoordinateMedian`: median of every coordinate (Yin et al., 2018), f < N / 2.
- :class:`TrimmedMean`: mean of every coordinate without its k largest and k smallest values
  (Yin et al., 2018), f <= k < N / 2.
- :class:`GeometricMedian`: argmin_z sum_n ||z - mu_n|| by Weiszfeld's iteration (RFA, Pillutla
  et al., 2022), f < N / 2.
- :class:`Krum` and :class:`MultiKrum` (Blanchard et al., 2017): the gradient(s) closest to
  their N - f - 2 nearest neighbours, N >= 2f + 3.
- :class:`CenteredClipping` (Karimireddy et al., 2021): the mean of the gradients, each clipped to
  a radius around a robust centre, f < N / 2; it bounds every node's pull instead of choosing
  nodes, so honest nodes that differ (heterogeneous hotspots) keep their weight.

FedPG-BR's filter is in :mod:`sb3_fed.fedpg_br_filter`. See ``docs/modules/byzantine.md``.
"""

from __future__ import annotations

import numpy as np
import torch as th

from sb3_fed.aggregation_base import (
    AggregationStrategy,
    check_gradients,
    check_int,
    check_positive,
    exact_distances,
)


class CoordinateMedian(AggregationStrategy):
    """
    Coordinate-wise median: mu[d] = median_n mu_n[d] (Yin et al., 2018, "Byzantine-robust
    distributed learning: towards optimal statistical rates", https://arxiv.org/abs/1803.01498).

    For an even N the median is the mean of the two middle values (numpy's convention; torch's
    ``median`` would return the lower one). Breakdown point 1/2: f < N / 2 Byzantine nodes cannot
    move a coordinate outside the range of the honest values. Cost O(N log N D).
    """

    name = "median"

    def max_faulty(self, n_nodes: int) -> int | None:
        return (n_nodes - 1) // 2

    def __call__(self, gradients: th.Tensor) -> th.Tensor:
        check_gradients(gradients, self.name)
        self.selected = None
        n_nodes = gradients.shape[0]
        middle = gradients.sort(dim=0).values[(n_nodes - 1) // 2 : n_nodes // 2 + 1]
        return middle.mean(dim=0)


class TrimmedMean(AggregationStrategy):
    """
    Coordinate-wise trimmed mean (Yin et al., 2018): for every coordinate, drop the k largest and
    the k smallest of the N values and average the N - 2k others.

    Tolerates f <= k Byzantine nodes (each coordinate of the result lies within the honest values'
    range). Cost O(N log N D).

    :param trim: k as a count of nodes per side (int >= 0), or as a fraction of N per side (float in
        [0, 0.5), k = floor(trim N)). Needs 2k < N.
    """

    name = "trimmed_mean"

    def __init__(self, trim: int | float = 0.3):
        super().__init__()
        if isinstance(trim, bool) or not isinstance(trim, int | float | np.integer | np.floating):
            raise ValueError(f"trim must be an int >= 0 or a float in [0, 0.5), got {trim!r}")
        if isinstance(trim, int | np.integer):
            check_int(trim, "trim", 0)
        elif not 0.0 <= trim < 0.5:
            raise ValueError(f"trim must be an int >= 0 or a float in [0, 0.5), got {trim!r}")
        self.trim = trim

    def n_trimmed(self, n_nodes: int) -> int:
        """
        :param n_nodes: N.
        :return: k, the values dropped on each side.
        """
        if isinstance(self.trim, int | np.integer):
            k = int(self.trim)
        else:
            k = int(np.floor(self.trim * n_nodes))
        if 2 * k >= n_nodes:
            raise ValueError(
                f"trim must leave a value: 2 * k < N, got k={k} (trim={self.trim!r}) with N={n_nodes}"
            )
        return k

    def setup(self, n_nodes: int) -> None:
        self.n_trimmed(n_nodes)

    def max_faulty(self, n_nodes: int) -> int | None:
        return self.n_trimmed(n_nodes)

    def __call__(self, gradients: th.Tensor) -> th.Tensor:
        check_gradients(gradients, self.name)
        self.selected = None
        n_nodes = gradients.shape[0]
        k = self.n_trimmed(n_nodes)
        return gradients.sort(dim=0).values[k : n_nodes - k].mean(dim=0)

    def __repr__(self) -> str:
        return f"TrimmedMean(trim={self.trim!r})"


class _FromTheMedian(AggregationStrategy):
    # A rule iterated from the coordinate-wise median: f < N / 2, as the median's breakdown point.

    def max_faulty(self, n_nodes: int) -> int | None:
        return (n_nodes - 1) // 2

    def _start(self, gradients: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        check_gradients(gradients, self.name)
        self.selected = None
        points = gradients.detach().double()
        return points, CoordinateMedian()(points)


class GeometricMedian(_FromTheMedian):
    """
    Geometric median z* = argmin_z sum_n ||z - mu_n||_2 by Weiszfeld's iteration, smoothed as in
    RFA (Pillutla, Kakade and Harchaoui, 2022, https://arxiv.org/abs/1912.13445):

    z_{t+1} = sum_n w_n mu_n / sum_n w_n,  w_n = 1 / max(||z_t - mu_n||, eps),

    from z_0 = the coordinate-wise median, until ||z_{t+1} - z_t|| <= tol * (1 + ||z_t||) or
    ``max_iter`` iterations. Breakdown point 1/2 (f < N / 2); unlike the coordinate-wise rules it
    is rotation invariant. Cost O(N D) per iteration.

    :param max_iter: Most Weiszfeld iterations.
    :param tol: Relative stopping tolerance.
    :param eps: Smoothing of the weights (keeps them finite when z_t hits a gradient).
    """

    name = "geometric_median"

    def __init__(self, max_iter: int = 100, tol: float = 1e-6, eps: float = 1e-8):
        super().__init__()
        self.max_iter = check_int(max_iter, "max_iter", 1)
        self.tol = check_positive(tol, "tol")
        self.eps = check_positive(eps, "eps")
        self.n_iterations = 0

    def __call__(self, gradients: th.Tensor) -> th.Tensor:
        points, z = self._start(gradients)
        self.n_iterations = 0
        for _ in range(self.max_iter):
            self.n_iterations += 1
            weights = 1.0 / (points - z).norm(dim=1).clamp_min(self.eps)
            z_next = (weights[:, None] * points).sum(dim=0) / weights.sum()
            step = float((z_next - z).norm())
            z = z_next
            if step <= self.tol * (1.0 + float(z.norm())):
                break
        return z.to(gradients.dtype)

    def __repr__(self) -> str:
        return f"GeometricMedian(max_iter={self.max_iter}, tol={self.tol}, eps={self.eps})"


class MultiKrum(AggregationStrategy):
    """
    Multi-Krum (Blanchard et al., 2017, "Machine learning with adversaries: Byzantine tolerant
    gradient descent", NeurIPS; El Mhamdi et al., 2018): score(n) = sum of the squared distances
    from mu_n to its N - f - 2 nearest other gradients; mu = mean of the m lowest-scoring gradients
    (ties: lower node index first).

    Needs N >= 2f + 3. With m = 1 it is Krum; the default m = N - f averages as many gradients as
    there are honest nodes. Cost O(N^2 D).

    :param n_byzantine: f, the Byzantine nodes to tolerate; None: the most Krum allows,
        floor((N - 3) / 2).
    :param n_selected: m in [1, N - f]; None: N - f.
    """

    name = "multi_krum"

    def __init__(self, n_byzantine: int | None = None, n_selected: int | None = None):
        super().__init__()
        self.n_byzantine = None if n_byzantine is None else check_int(n_byzantine, "n_byzantine", 0)
        self.n_selected = None if n_selected is None else check_int(n_selected, "n_selected", 1)

    def _f(self, n_nodes: int) -> int:
        f = (n_nodes - 3) // 2 if self.n_byzantine is None else self.n_byzantine
        if n_nodes < 2 * f + 3 or f < 0:
            raise ValueError(
                f"{self.name} needs n_nodes >= 2 * n_byzantine + 3, got n_nodes={n_nodes}, "
                f"n_byzantine={f if self.n_byzantine is not None else 'auto'}"
            )
        return f

    def _m(self, n_nodes: int, f: int) -> int:
        m = n_nodes - f if self.n_selected is None else self.n_selected
        if not 1 <= m <= n_nodes - f:
            raise ValueError(f"n_selected must be in [1, N - f] = [1, {n_nodes - f}], got {m}")
        return m

    def setup(self, n_nodes: int) -> None:
        self._m(n_nodes, self._f(n_nodes))

    def max_faulty(self, n_nodes: int) -> int | None:
        return self._f(n_nodes)

    def scores(self, gradients: th.Tensor) -> th.Tensor:
        """
        :param gradients: Shape (N, D).
        :return: The Krum score of every node, shape (N,), float64.
        """
        n_nodes = gradients.shape[0]
        f = self._f(n_nodes)
        squared = exact_distances(gradients) ** 2
        squared.fill_diagonal_(float("inf"))  # a gradient is not its own neighbour
        nearest = squared.sort(dim=1).values[:, : n_nodes - f - 2]
        return nearest.sum(dim=1)

    def __call__(self, gradients: th.Tensor) -> th.Tensor:
        check_gradients(gradients, self.name)
        n_nodes = gradients.shape[0]
        m = self._m(n_nodes, self._f(n_nodes))
        # stable sort: equal scores keep the lower node index first
        chosen = th.sort(self.scores(gradients), stable=True).indices[:m]
        selected = np.zeros(n_nodes, dtype=bool)
        selected[chosen.cpu().numpy()] = True
        self.selected = selected
        return gradients[chosen].mean(dim=0)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_byzantine={self.n_byzantine!r}, n_selected={self.n_selected!r})"


class Krum(MultiKrum):
    """
    Krum (Blanchard et al., 2017): mu = the single gradient of lowest score (see :class:`MultiKrum`).

    :param n_byzantine: f; None: floor((N - 3) / 2).
    """

    name = "krum"

    def __init__(self, n_byzantine: int | None = None):
        super().__init__(n_byzantine=n_byzantine, n_selected=1)

    def __repr__(self) -> str:
        return f"Krum(n_byzantine={self.n_byzantine!r})"


class CenteredClipping(_FromTheMedian):
    """
    Centered clipping (Karimireddy, He and Jaggi, 2021, "Learning from history for Byzantine robust
    optimization", ICML, https://arxiv.org/abs/2012.10333), iterated ``n_iter`` times:

    v_{l+1} = v_l + (1/N) sum_n (mu_n - v_l) min(1, tau / ||mu_n - v_l||),

    from v_0 = the coordinate-wise median. The paper starts from the previous round's aggregate,
    with momentum on the workers; FedPG's nodes send plain gradients at a new theta every epoch, so
    the centre is the round's own robust one. Each node moves v by at most tau / N per iteration,
    however far it lies: a Byzantine node biases the result no more than an honest node at distance
    tau does, and honest nodes far from the others are clipped, not dropped. With tau = inf one
    iteration is the mean. Tolerates f < N / 2 (the median start). Cost O(N D) per iteration.

    :param tau: The clipping radius (> 0; inf gives the mean), or ``"auto"``: ``tau_scale`` times the median over the
        nodes of ||mu_n - v_0||, the typical distance from the centre while f < N / 2 (our
        addition: the gradients' scale changes over a run and between tasks).
    :param n_iter: L, the clipping iterations (the paper uses 1-3).
    :param tau_scale: The multiple of the typical distance with ``tau="auto"``.
    """

    name = "centered_clip"

    def __init__(self, tau: float | str = "auto", n_iter: int = 3, tau_scale: float = 1.0):
        super().__init__()
        if tau != "auto":
            number = not isinstance(tau, bool) and isinstance(tau, int | float | np.integer | np.floating)
            if not number or not float(tau) > 0:  # inf is allowed (the mean), NaN is not
                raise ValueError(f"tau must be a number > 0 (inf: the mean) or 'auto', got {tau!r}")
            tau = float(tau)
        self.tau = tau
        self.n_iter = check_int(n_iter, "n_iter", 1)
        self.tau_scale = check_positive(tau_scale, "tau_scale")
        self.last_tau = float("nan")
        self.clipped: np.ndarray | None = None

    def __call__(self, gradients: th.Tensor) -> th.Tensor:
        points, v = self._start(gradients)
        if self.tau == "auto":
            tau = self.tau_scale * float((points - v).norm(dim=1).median())
        else:
            tau = float(self.tau)
        self.last_tau = tau
        for _ in range(self.n_iter):
            offsets = points - v
            norms = offsets.norm(dim=1)
            # a node at the centre (norm 0) has nothing to clip
            scale = (tau / norms.clamp_min(1e-300)).clamp(max=1.0) if tau > 0 else th.zeros_like(norms)
            v = v + (offsets * scale[:, None]).mean(dim=0)
        self.clipped = (scale < 1.0).cpu().numpy()
        return v.to(gradients.dtype)

    def __repr__(self) -> str:
        return f"CenteredClipping(tau={self.tau!r}, n_iter={self.n_iter}, tau_scale={self.tau_scale})"
