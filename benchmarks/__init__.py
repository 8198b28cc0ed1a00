"""benchmarks: metrics, sample statistics, the scoring harness and the leaderboard.

This release holds the performance scripts (``benchmarks/perf``); the metrics and
the harness arrive with the benchmark issue.
"""
