"""Benchmark scripts (``python -m benchmarks.<name>``): they print and save figures.

Tests assert behaviour; these measure it. Every script saves its figures as
JSON under ``benchmarks/results/`` and prints a table; ``make bench`` runs
them all, ``make soak`` the long soak.
"""
