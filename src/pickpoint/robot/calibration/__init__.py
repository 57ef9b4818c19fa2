"""Eye-in-hand camera calibration: circle board, intrinsics, hand-eye (seed 002 §2.3)."""
