"""The batched generation loop with and without overlap (the next batch simulated in a
thread while the last is observed and written): the same episodes, reproducibly, with
rejected attempts retried (real cloth, small meshes, on the CPU)."""

from __future__ import annotations

import logging

import numpy as np
import pytest

pytest.importorskip("newton")

from generators.cloth import GENERATOR, ClothConfig  # noqa: E402
from generators.cloth.garments import GarmentConfig  # noqa: E402
from generators.loops import GenerationReport, make_indices  # noqa: E402
from pz_dataset.episode import Episode  # noqa: E402
from pz_dataset.validate import check_episode  # noqa: E402


class ListSink:
    """An EpisodeSink that keeps episodes in memory, in the order written."""

    def __init__(self, have: tuple[str, ...] = ()):
        self.episodes: list[Episode] = []
        self.rejections: dict[str, dict[str, int]] = {}
        self.have = set(have)

    def has(self, episode_id: str) -> bool:
        return episode_id in self.have

    def write(self, episode: Episode, *, rejections=None):
        self.episodes.append(episode)
        self.rejections[episode.meta["episode_id"]] = dict(rejections or {})


def _config() -> ClothConfig:
    cfg = ClothConfig(num_frames=4, settle_s=0.25, prefold_probability=0.0, worlds=2,
                      subtypes=("towel",))
    cfg.garment = GarmentConfig(target_vertices=100)
    # a gate some of these seeds fail, after the simulation: retries take both paths
    cfg.observer.gates.min_flow_px = 3.0
    return cfg


def _run(overlap: bool, have: tuple[str, ...] = (), fill_ahead: bool = False
         ) -> tuple[ListSink, GenerationReport]:
    sink, report = ListSink(have), GenerationReport()
    make_indices(GENERATOR, _config(), sink, report, indices=list(range(5)), seed=3,
                 max_attempts=6, progress=False, overlap=overlap, fill_ahead=fill_ahead)
    return sink, report


def _by_id(sink: ListSink) -> dict[str, Episode]:
    return {e.meta["episode_id"]: e for e in sink.episodes}


class _Notes(logging.Handler):
    def __init__(self):
        super().__init__(logging.INFO)
        self.lines: list[str] = []

    def emit(self, record):
        self.lines.append(record.getMessage())


@pytest.fixture(scope="module")
def runs():
    notes = _Notes()
    logger = logging.getLogger("generators.loops")
    level = logger.level
    logger.addHandler(notes)
    logger.setLevel(logging.INFO)
    try:
        out = {"plain": _run(False), "overlap": _run(True), "again": _run(True)}
        out["notes_before_fill"] = list(notes.lines)
        out["fill"] = _run(True, fill_ahead=True)
    finally:
        logger.removeHandler(notes)
        logger.setLevel(level)
    out["notes"] = notes.lines
    return out


def test_short_batches_filled_ahead_make_the_plain_schedules_episodes(runs):
    """fill_ahead: the overlapped schedule fills its last, short batches with later
    attempts of the open episodes; the episodes, their seeds and every rejection count
    stay the plain schedule's (each episode its lowest accepted attempt). Off by
    default: the runs without it fill nothing."""
    assert not any("ahead of need" in line for line in runs["notes_before_fill"])
    ahead = [line for line in runs["notes"] if "ahead of need" in line]
    assert len(ahead) == 1, runs["notes"]
    assert int(ahead[0].split(": ")[1].split()[0]) > 0  # some attempts ran ahead
    (plain, rp), (fill, rf) = runs["plain"], runs["fill"]
    assert rp.as_dict() == rf.as_dict()
    p, f = _by_id(plain), _by_id(fill)
    assert sorted(p) == sorted(f)
    for eid in p:
        assert p[eid].meta["seed"] == f[eid].meta["seed"], eid
        assert plain.rejections[eid] == fill.rejections[eid], eid


def test_fill_ahead_needs_one_process(tmp_path):
    from generators.runner import generate_dataset

    with pytest.raises(ValueError, match="fill_ahead runs in one process"):
        generate_dataset(GENERATOR, _config(), str(tmp_path / "d"), num_episodes=2, seed=0,
                         workers=2, fill_ahead=True)
    assert not (tmp_path / "d").exists()


def test_overlap_is_reproducible_and_retries_rejections(runs):
    (a, ra), (b, rb) = runs["overlap"], runs["again"]
    assert ra.as_dict() == rb.as_dict()
    assert [e.meta["episode_id"] for e in a.episodes] == [e.meta["episode_id"]
                                                         for e in b.episodes]
    for x, y in zip(a.episodes, b.episodes, strict=True):
        for name, arr in x.arrays().items():
            np.testing.assert_array_equal(arr, y.arrays()[name], err_msg=name)
    assert ra.written == 5 and ra.failed == 0
    assert sum(ra.rejections.values()) > 0, "the gate rejected nothing: retries untested"
    for e in a.episodes:
        assert not check_episode(e), e.meta["episode_id"]


def test_overlap_makes_the_plain_schedules_episodes(runs):
    (plain, rp), (over, ro) = runs["plain"], runs["overlap"]
    assert rp.as_dict() == ro.as_dict()
    p, o = _by_id(plain), _by_id(over)
    assert sorted(p) == sorted(o)
    for eid in p:
        # the same seeds; worlds do not interact, but a world need not be bit-identical
        # in another slot of another batch (float32 rounding): it stays close
        assert p[eid].meta["seed"] == o[eid].meta["seed"]
        assert plain.rejections[eid] == over.rejections[eid]
        assert p[eid].meta["physics"]["action"] == o[eid].meta["physics"]["action"]
        for t in (0, -1):
            gap = np.abs(p[eid].tracks[t].mean(axis=0) - o[eid].tracks[t].mean(axis=0))
            assert gap.max() < 0.01, (eid, t, gap)


def test_overlap_skips_what_the_sink_has():
    first = "cloth-s3-000000"
    sink, report = _run(True, have=(first, "cloth-s3-000002", "cloth-s3-000003",
                                    "cloth-s3-000004"))
    assert report.skipped == 4 and report.written == 1
    assert [e.meta["episode_id"] for e in sink.episodes] == ["cloth-s3-000001"]


def test_overlap_refuses_graph_capture():
    import dataclasses

    cfg = _config()
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, graph_capture=True))
    with pytest.raises(ValueError, match="graph_capture"):
        make_indices(GENERATOR, cfg, ListSink(), GenerationReport(), indices=[0], seed=3,
                     max_attempts=1, progress=False, overlap=True)


class _Logged:
    """The cloth generator itself, with each prepared batch's start and end and each
    run's start and end logged (to see the schedule's order)."""

    def __init__(self):
        import threading

        self.events: list[tuple[str, int]] = []
        self._lock = threading.Lock()
        self._n = 0

    def __getattr__(self, name):
        return getattr(GENERATOR, name)

    def _log(self, what, k):
        with self._lock:
            self.events.append((what, k))

    def prepare_batch(self, config, rngs):
        with self._lock:
            k, self._n = self._n, self._n + 1
        self._log("prepare", k)
        built = GENERATOR.prepare_batch(config, rngs)
        self._log("prepared", k)
        return k, built

    def run_prepared(self, config, prepared):
        k, built = prepared
        self._log("run", k)
        out = GENERATOR.run_prepared(config, built)
        self._log("ran", k)
        return out


def test_the_next_batch_is_built_while_one_simulates():
    gen = _Logged()
    sink, report = ListSink(), GenerationReport()
    make_indices(gen, _config(), sink, report, indices=list(range(4)), seed=3,
                 max_attempts=6, progress=False, overlap=True)
    assert report.written == 4
    ev = gen.events
    # batch 1 is built before batch 0's simulation ends, and runs after it
    assert ev.index(("prepare", 1)) < ev.index(("ran", 0)) < ev.index(("run", 1))
    # the same episodes as the generator's own pipelined run
    again = ListSink()
    make_indices(GENERATOR, _config(), again, GenerationReport(), indices=list(range(4)),
                 seed=3, max_attempts=6, progress=False, overlap=True)
    for x, y in zip(sink.episodes, again.episodes, strict=True):
        assert x.meta["episode_id"] == y.meta["episode_id"]
        np.testing.assert_array_equal(x.tracks, y.tracks)


def test_worker_processes_make_the_one_process_batches_episodes(runs, tmp_path):
    """Batched cloth in two worker processes (the GPU path's ``--workers N --set
    worlds=K``: each task's episodes in batches of its own): the episodes, seeds and
    rejection counts of the one-process run."""
    import pz_dataset
    from generators.runner import generate_dataset

    out = tmp_path / "d"
    report = generate_dataset(GENERATOR, _config(), str(out), num_episodes=5, seed=3,
                              episodes_per_shard=3, max_attempts=6, progress=False,
                              workers=2)
    plain, rp = runs["plain"]
    assert report.written == rp.written and report.rejections == rp.rejections
    ds = pz_dataset.open(str(out))
    assert len({e["shard"] for e in ds.entries}) == 3  # tasks of 2, 2 and 1 episodes
    want = _by_id(plain)
    assert sorted(ds.episode_ids) == sorted(want)
    for eid, ep in want.items():
        assert ds[eid].equals(ep), eid
