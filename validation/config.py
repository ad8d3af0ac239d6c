"""Configuration of validation (grows with the validation issue)."""
from __future__ import annotations

from hdtsim.core.config import StrictModel


class ValidationConfig(StrictModel):
    """Grading against exact truth."""
