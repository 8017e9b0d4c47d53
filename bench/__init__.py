"""Benchmarks behind `coachlab bench ...` (each writes JSON)."""
