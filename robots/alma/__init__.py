"""ALMA: ANYmal D + DynaArm."""

from .config import ALMA

__all__ = ["ALMA"]
