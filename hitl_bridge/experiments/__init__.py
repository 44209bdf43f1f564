"""Experiments: scenarios, metrics, logs, figures and the reproduction of the paper's tables."""
