"""pdfbench: motion planning and control of partially differentially flat systems."""

from . import models
from .beta import plan_beta
from .plan import Plan

__all__ = ["models", "plan_beta", "Plan"]
__version__ = "0.1.0"
