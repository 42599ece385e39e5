"""Braking controllers with one interface (SB3's ``predict``): baselines and loaded models.

`load_policy(spec, env=None)` turns a baseline name (``fixed:<Nm>[+magnet]``,
``best-fixed[+magnet]``, ``slip``, ``oracle``) or a saved model path into a Policy.
"""

from .base import BasePolicy, Policy
from .baselines import BestFixed, FixedTorque, Oracle, SlipController, best_fixed_torque, feasible
from .loading import load_policy

__all__ = ["BasePolicy", "Policy", "BestFixed", "FixedTorque", "Oracle", "SlipController",
           "best_fixed_torque", "feasible", "load_policy"]
