"""pdfbench: motion planning and control of partially differentially flat systems."""

from . import models
from .beta import plan_beta, plan_beta_batch
from .ocp import plan_ocp
from .plan import Plan
from .planners import PLANNERS

__all__ = ["models", "plan_beta", "plan_beta_batch", "plan_ocp", "Plan", "PLANNERS"]
__version__ = "0.1.0"
