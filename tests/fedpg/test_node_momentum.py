"""NodeMomentum and FedPG(node_momentum=...): the nodes send momenta, faults act on them, save/load."""

from __future__ import annotations

import pytest
import torch as th
from small_federation import reload_and_continue, small_model

from sb3_fed import FedCallback
from sb3_fed.node_momentum import NodeMomentum, make_node_momentum


class _Recording(NodeMomentum):
    """Keeps each call's gradients (what the nodes computed) and momenta (what they send)."""

    def __init__(self, beta: float):
        super().__init__(beta)
        self.inputs: list[th.Tensor] = []
        self.outputs: list[th.Tensor] = []

    def __call__(self, gradients, nodes):
        out = super().__call__(gradients, nodes)
        self.inputs.append(gradients.clone())
        self.outputs.append(out.clone())
        return out


class _Received(FedCallback):
    def __init__(self):
        super().__init__()
        self.gradients: list[th.Tensor] = []

    def _on_local_gradients(self, data):
        self.gradients.append(data.gradients.clone())


def test_momentum_matches_hand_computed_values_and_skips_absent_nodes():
    momentum = NodeMomentum(beta=0.5)
    momentum.setup(3)
    first = momentum(th.tensor([[2.0, 0.0], [4.0, 4.0]]), [0, 2])
    th.testing.assert_close(first, th.tensor([[2.0, 0.0], [4.0, 4.0]]))  # first message: mu_n itself
    second = momentum(th.tensor([[0.0, 2.0], [6.0, 6.0], [0.0, 0.0]]), [0, 1, 2])
    # node 0: 0.5 (2, 0) + 0.5 (0, 2); node 1 starts now; node 2: 0.5 (4, 4) + 0.5 (0, 0)
    th.testing.assert_close(second, th.tensor([[1.0, 1.0], [6.0, 6.0], [2.0, 2.0]]))
    third = momentum(th.tensor([[3.0, 3.0]]), [1])
    th.testing.assert_close(third, th.tensor([[4.5, 4.5]]))
    th.testing.assert_close(momentum.buffers, th.tensor([[1.0, 1.0], [4.5, 4.5], [2.0, 2.0]]))
    momentum.reset()
    th.testing.assert_close(momentum(th.tensor([[8.0, 8.0]]), [2]), th.tensor([[8.0, 8.0]]))


def test_beta_zero_sends_the_gradient():
    assert make_node_momentum(0.0) is None and make_node_momentum(None) is None
    momentum = NodeMomentum(beta=0.0)
    momentum.setup(2)
    momentum(th.ones(2, 3), [0, 1])
    th.testing.assert_close(momentum(th.full((2, 3), 5.0), [0, 1]), th.full((2, 3), 5.0))


@pytest.mark.parametrize("beta", [1.0, -0.1, 1.5, True, "0.9", float("nan")])
def test_bad_beta_raises_a_clear_error(beta):
    with pytest.raises(ValueError, match=r"node_momentum must be a number in \[0, 1\)"):
        make_node_momentum(beta)
    with pytest.raises(ValueError, match=r"node_momentum must be a number in \[0, 1\)"):
        small_model(node_momentum=beta)


def test_bad_calls_raise_clear_errors():
    momentum = NodeMomentum(0.9)
    with pytest.raises(RuntimeError, match="setup"):
        momentum(th.ones(1, 2), [0])
    momentum.setup(2)
    with pytest.raises(ValueError, match=r"nodes must lie in \[0, 1\]"):
        momentum(th.ones(1, 2), [2])
    with pytest.raises(ValueError, match=r"shape \(2, D\)"):
        momentum(th.ones(1, 2), [0, 1])
    momentum(th.ones(1, 2), [0])
    with pytest.raises(ValueError, match="gradients of size 3"):
        momentum(th.ones(1, 3), [0])
    with pytest.raises(ValueError, match="holds 2 nodes"):
        momentum.setup(5)


def test_fedpg_sends_momenta_and_the_rule_sees_them():
    momentum, received = _Recording(0.5), _Received()
    model = small_model(node_momentum=momentum, aggregation="median")
    model.learn(total_traces=60, callback=received)
    assert len(momentum.inputs) >= 3
    th.testing.assert_close(momentum.outputs[0], momentum.inputs[0])
    for c in range(1, len(momentum.inputs)):
        expected = 0.5 * momentum.outputs[c - 1] + 0.5 * momentum.inputs[c]
        th.testing.assert_close(momentum.outputs[c], expected, rtol=1e-6, atol=1e-7)
        th.testing.assert_close(received.gradients[c], momentum.outputs[c])
    # the raw gradients move around their momentum, which moves less from epoch to epoch
    raw_steps = sum(float((b - a).norm()) for a, b in zip(momentum.inputs, momentum.inputs[1:]))
    sent_steps = sum(float((b - a).norm()) for a, b in zip(momentum.outputs, momentum.outputs[1:]))
    assert sent_steps < raw_steps


def test_faults_act_on_the_momenta():
    momentum, received = _Recording(0.9), _Received()
    small_model(node_momentum=momentum, faults={2: "sign_flip"}, aggregation="median").learn(
        total_traces=60, callback=received
    )
    for sent, computed in zip(received.gradients, momentum.outputs):
        th.testing.assert_close(sent[2], -2.5 * computed[2])
        th.testing.assert_close(sent[[0, 1, 3, 4]], computed[[0, 1, 3, 4]])
    # "a little is enough" is computed from the honest nodes' momenta
    momentum, received = _Recording(0.9), _Received()
    small_model(node_momentum=momentum, faults={0: "little_is_enough"}, aggregation="centered_clip").learn(
        total_traces=60, callback=received
    )
    for sent, computed in zip(received.gradients[1:], momentum.outputs[1:]):
        honest = computed[1:]
        th.testing.assert_close(sent[0], honest.mean(dim=0) - honest.std(dim=0), rtol=1e-5, atol=1e-7)


def test_momentum_changes_the_run_and_beta_zero_does_not():
    plain, zero, heavy = small_model(), small_model(node_momentum=0.0), small_model(node_momentum=0.9)
    for model in (plain, zero, heavy):
        model.learn(total_traces=60)
    assert zero.node_momentum_strategy is None
    same = [th.equal(a, b) for a, b in zip(plain.policy.parameters(), zero.policy.parameters())]
    assert all(same)
    assert not all(th.equal(a, b) for a, b in zip(plain.policy.parameters(), heavy.policy.parameters()))


def test_save_load_keeps_the_buffers_and_continues_exactly():
    model = small_model(node_momentum=0.9, faults={1: "sign_flip"}, aggregation="centered_clip")
    model.learn(total_traces=40)
    loaded = reload_and_continue(model, 40)
    assert loaded.node_momentum_strategy.beta == 0.9
    assert loaded.node_momentum_strategy.started.all()
    th.testing.assert_close(loaded.node_momentum_strategy.buffers, model.node_momentum_strategy.buffers)
