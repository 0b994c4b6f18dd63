"""Scoring models against ground truth: metrics, probes of real pairs, timing benchmarks."""
