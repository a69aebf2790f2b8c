"""Robust local accuracy optimisation (thesis §6.1.2, §6.2.4) and A-Optim (Algorithm 6.1)."""
