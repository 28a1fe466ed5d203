"""Experiments: scenarios, the closed loop, metrics, benchmarks and the CLI.

Run ``python -m study --help``.
"""
