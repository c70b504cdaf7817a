"""Example pdfbench plugin: rest-to-rest polynomial planners ``poly1`` .. ``poly8``."""

from .poly import basis, phi, plan_poly, poly1, poly2, poly3, poly5, poly8

__all__ = ["plan_poly", "basis", "phi", "poly1", "poly2", "poly3", "poly5", "poly8"]
