"""FedPG as a Flower federation (``pip install -e ".[flower]"``; docs/distributed/flower.md).

- :mod:`~sb3_fed.distributed.flower.server_app`: the satellite, ``app = ServerApp()``: join,
  aggregation, adaptive personalisation and the SVRPG master on the virtual env.
- :mod:`~sb3_fed.distributed.flower.client_app`: a UAV node, ``app = ClientApp()``: its own env,
  its personalised layers and optimizer kept in ``context.state``.
- :mod:`~sb3_fed.distributed.flower.simulation`: :func:`run_flower_simulation`, the same apps in one process.
- :mod:`~sb3_fed.distributed.flower.records` and :mod:`~sb3_fed.distributed.flower.config`:
  what travels (Flower records) and the run config.

Importing this package imports ``flwr``; ``import sb3_fed`` never does.
"""

from sb3_fed.distributed.flower.config import (
    DEFAULT_RUN_CONFIG,
    FLOWER_METHODS,
    FlowerSettings,
    run_config_for,
)
from sb3_fed.distributed.flower.server_app import SatelliteFederation, build_federated_model
from sb3_fed.distributed.flower.simulation import FlowerRun, run_flower_simulation

__all__ = [
    "DEFAULT_RUN_CONFIG",
    "FLOWER_METHODS",
    "FlowerRun",
    "FlowerSettings",
    "SatelliteFederation",
    "build_federated_model",
    "run_config_for",
    "run_flower_simulation",
]
