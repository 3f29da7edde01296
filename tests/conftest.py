"""Settings shared by the whole test suite."""

from __future__ import annotations

import pytest
import torch as th


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    """One torch thread per test process.

    ``make test`` runs two pytest workers on two cores; more threads per worker oversubscribe
    the machine (a small CartPole run took 48 s instead of 2.2 s with two threads under load).
    Bit-exact comparisons inside a test always run with this same thread count.
    """
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)
