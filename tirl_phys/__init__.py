"""tirl_phys: TIRL multi-robot path planning on a fast grid world, with a MuJoCo sim-to-real layer."""

from .errors import InputError, ScenarioError
from .plan import Plan
from .scenario import Scenario

__version__ = "0.1.0"

__all__ = ["InputError", "Plan", "Scenario", "ScenarioError", "__version__"]
