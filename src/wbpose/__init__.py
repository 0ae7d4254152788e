"""wbpose: whole-body end-effector pose tracking for legged manipulators (MuJoCo-Warp + rsl_rl)."""

__version__ = "0.1.0"
