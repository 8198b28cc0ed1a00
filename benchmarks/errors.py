"""The benchmark's error types, below every module that raises them.

:class:`MetricInputError` is raised by the metrics (:mod:`benchmarks.metrics`) and by
the EMD solvers they call (:mod:`benchmarks.emd_torch`); it lives here so that the
solvers need not import the metrics that import them.
"""

from __future__ import annotations

from pz_dataset.errors import FormatError

__all__ = ["MetricInputError"]


class MetricInputError(FormatError, ValueError):
    """The arrays given to a metric cannot be scored; the message says why."""
