"""Constrained inference without retraining: embed → bisect (Alg. 1) → calibrate (Alg. 2) / hoeffding (Alg. 3)."""
