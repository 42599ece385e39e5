"""minebrake environments and simulator.

Importing this package registers the Gymnasium environments (see `envs.registration`).
The simulator lives in `envs.physics` (no Gymnasium import there) and `envs.simulate`.
"""

from . import registration as _registration  # noqa: F401  (registers MineTrainBraking-v2)
