"""benchmarks: metrics, sample statistics, the scoring harness and the leaderboard.

Modules, lowest first: ``errors`` (``MetricInputError``), ``emd`` and ``emd_torch``
(exact EMD solvers), ``metrics`` (the metric functions and their registry
``METRICS``), ``stats``, ``splits`` (benchmark points, split hashes, pinned split
files), ``protocol`` (the model protocol; entries come from the ``pointzero.models``
entry points), ``harness`` (``pz bench run``), ``untrusted`` and ``submission``
(predictions files), ``tables`` and ``leaderboard``, ``cli`` (``pz bench``). Each
imports only modules before it and ``pz_dataset``. The performance scripts are
tooling, in ``tools/perf`` outside the package.
"""
