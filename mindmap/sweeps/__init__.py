"""Sweeps: a sweep definition planned into run configs, staged training, reuse of finished rows, launchers."""
