"""Speed targets of the learned baselines on a GPU, and the figures they are counted from.

Each baseline's GPU-scale config (``baselines/configs/*_gpu.toml``, ParticleFormer's
``particleformer.toml``) trained at :data:`BEFORE` samples/s on one H100 on 2026-12-23
(``python -m tools.perf.baselines --gpu-scale``, docs/performance.md "Learned entries on a
GPU"), before its GPU profile. :data:`SPEEDUP_TARGET` is the factor asked of it: PTv3 and
PGND ran two orders of magnitude and several times below their originals' speed; GBND and
ParticleFormer were checked for the same kind of waste and have no factor.
``python -m tools.perf.baselines_profile`` prints each run's factor against these figures.
A factor compares two machines' hosts as well as their code when the runs were not on the
same host: the figures of one run (a "before" variant beside "as configured") compare code.
"""

from __future__ import annotations

__all__ = ["BEFORE", "BEFORE_CARD", "BEFORE_DATE", "SPEEDUP_TARGET", "speedup", "target_met"]

#: training samples/s of each GPU-scale config before its profile
BEFORE = {"ptv3": 10.7, "pgnd": 50.9, "gbnd": 369.5, "particleformer": 448.7}
#: where and when :data:`BEFORE` was measured
BEFORE_CARD, BEFORE_DATE = "NVIDIA H100 80GB HBM3", "2026-12-23"
#: the speed-up asked of each baseline over :data:`BEFORE`
SPEEDUP_TARGET = {"ptv3": 10.0, "pgnd": 5.0}


def speedup(entry: str, samples_per_s: float) -> float | None:
    """``samples_per_s`` over the entry's :data:`BEFORE` figure (None: no figure)."""
    before = BEFORE.get(entry)
    return None if before is None else samples_per_s / before


def target_met(entry: str, samples_per_s: float) -> bool | None:
    """Whether ``samples_per_s`` meets the entry's :data:`SPEEDUP_TARGET` (None: none)."""
    target, factor = SPEEDUP_TARGET.get(entry), speedup(entry, samples_per_s)
    return None if target is None or factor is None else factor >= target
