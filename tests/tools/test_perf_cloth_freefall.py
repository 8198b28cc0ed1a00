"""tools/perf/cloth_freefall.py: the free fall reaches g t at the default and stalls at
VBD's speed cap with the smaller self-contact reach (real Newton on the CPU)."""

from __future__ import annotations

import pytest

pytest.importorskip("newton")

from generators.cloth.sim import SimSettings  # noqa: E402
from tools.perf.cloth_freefall import CASES, FALL_S, G, measure  # noqa: E402


def test_the_default_falls_freely_and_the_small_reach_stalls_at_its_cap():
    speed, drop, ms = measure({}, {})
    assert speed == pytest.approx(1.0, abs=0.01) and ms > 0
    assert drop == pytest.approx(1.0, abs=0.03)  # implicit Euler: 1 / n over
    lever = dict(next(s for label, s, _ in CASES if "gap 1.2 cm" in label))
    cap = SimSettings(**lever).vbd_speed_cap_mps()
    assert cap < G * FALL_S  # the cap binds within this fall
    speed, _, _ = measure(lever, {})
    assert speed == pytest.approx(cap / (G * FALL_S), rel=0.01)
