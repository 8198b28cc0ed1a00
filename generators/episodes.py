"""The one path from a generator to an Episode: simulate -> observe -> gates -> meta.

:func:`make_episode` makes the episode of one seed, :func:`make_episodes` those of
several seeds (together, when the generator is a
:class:`~generators.contract.BatchGenerator`). Both return the wall-clock timings
of the steps beside each episode (:class:`Made`); the episode itself holds no
timing, so that it is a pure function of the config and the seed.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from generators.common import episode_meta, package_versions
from generators.contract import BatchGenerator, Generator, PreparedBatches, Simulated
from pz_dataset.device import device_type
from pz_dataset.episode import Episode
from pz_dataset.errors import Rejected
from pz_dataset.observe.observer import observe

log = logging.getLogger(__name__)

__all__ = ["EpisodeGenerator", "Made", "PreparedEpisodes", "SimulatedEpisode",
           "finish_episode", "finish_simulated", "make_episode", "make_episodes", "on_device",
           "prepare_episodes", "simulate_episodes", "simulate_prepared", "with_auto_worlds"]


@dataclass(frozen=True)
class Made:
    """An episode and the wall-clock seconds of its steps (``simulate_s`` or the
    generator's own parts, then the observer's ``render_s``, ``track_s``, ...)."""

    episode: Episode
    timings: dict[str, float]


def finish_episode(generator: Generator, config: Any, sim: Simulated,
                   rng: np.random.Generator, *, seed: int, episode_id: str,
                   device: str = "cpu") -> Made:
    """Observe ``sim.scene`` with ``rng`` (the episode's generator, after the
    simulation's draws), run ``sim.gates`` on the observation, write the meta.

    Raises:
        Rejected: from the observer's gates or from ``sim.gates``.
    """
    obs = observe(sim.scene, sim.observer or config.observer, rng, device=device)
    stats = {**obs.stats, **sim.stats}
    for gate in sim.gates:
        stats.update(gate.check(obs.arrays))
    meta = episode_meta(generator, config, seed=seed, episode_id=episode_id,
                        subtype=sim.subtype, physics=sim.scene.physics, stats=stats,
                        versions=package_versions(*generator.packages))
    if device_type(device) != "cpu":  # (absent: the CPU, so CPU episodes keep their bytes)
        meta["device"] = device_type(device)
    return Made(Episode.from_arrays(meta, **obs.arrays), {**sim.timings, **obs.timings})


def make_episode(generator: Generator, config: Any, *, seed: int, episode_id: str,
                 device: str = "cpu") -> Made:
    """The episode of ``seed``: every random draw comes from
    ``numpy.random.default_rng(seed)``, the simulation's first, then the observer's.
    ``device`` (a Warp device, :func:`pz_dataset.device.resolve_device`) is where the
    observer renders and, through :func:`on_device`, where the generator simulates.

    Raises:
        ValueError: the config is invalid.
        Rejected: the scene fails a quality gate.
    """
    config = on_device(generator, config, device)
    config.validate()
    rng = np.random.default_rng(seed)
    sim = generator.simulate(config, rng)
    return finish_episode(generator, config, sim, rng, seed=seed, episode_id=episode_id,
                          device=device)


def make_episodes(generator: Generator, config: Any, seeds: list[int],
                  episode_ids: list[str], *, device: str = "cpu") -> list[Made | Rejected]:
    """The episodes of ``seeds``, or the :class:`Rejected` of each, in order. A
    :class:`~generators.contract.BatchGenerator` simulates them together (its
    results equal :func:`make_episode`'s up to the solver's floating-point
    tolerance); any other generator one by one."""
    if len(seeds) != len(episode_ids):
        raise ValueError(f"{len(seeds)} seeds but {len(episode_ids)} episode ids")
    if not isinstance(generator, BatchGenerator):
        return [_made_or_rejected(generator, config, s, e, device)
                for s, e in zip(seeds, episode_ids, strict=True)]
    sims = simulate_episodes(generator, config, seeds, device=device)
    return [finish_simulated(generator, config, sim, seed=s, episode_id=e, device=device)
            for sim, s, e in zip(sims, seeds, episode_ids, strict=True)]


@dataclass(frozen=True)
class SimulatedEpisode:
    """A simulated scene and the episode's random generator after the simulation's
    draws (what :func:`finish_episode` observes it with)."""

    sim: Simulated
    rng: np.random.Generator


def simulate_episodes(generator: BatchGenerator, config: Any, seeds: list[int], *,
                      device: str = "cpu") -> list[SimulatedEpisode | Rejected]:
    """The first half of :func:`make_episodes` for a batch generator: simulate the
    episodes of ``seeds`` together, one world each (the half that runs on the GPU
    simulator; :func:`finish_simulated` is the other)."""
    config = on_device(generator, config, device)
    config.validate()
    rngs = [np.random.default_rng(s) for s in seeds]
    sims = generator.simulate_batch(config, rngs)
    return [s if isinstance(s, Rejected) else SimulatedEpisode(s, rng)
            for s, rng in zip(sims, rngs, strict=True)]


@dataclass
class PreparedEpisodes:
    """A batch prepared by :func:`prepare_episodes`, for :func:`simulate_prepared`."""

    config: Any
    rngs: list[np.random.Generator]
    prepared: Any


def prepare_episodes(generator: PreparedBatches, config: Any, seeds: list[int], *,
                     device: str = "cpu") -> PreparedEpisodes:
    """The host-side first part of :func:`simulate_episodes` (sampling and building the
    model), which a pipelined schedule runs while another batch simulates."""
    config = on_device(generator, config, device)
    config.validate()
    rngs = [np.random.default_rng(s) for s in seeds]
    return PreparedEpisodes(config, rngs, generator.prepare_batch(config, rngs))


def simulate_prepared(generator: PreparedBatches, batch: PreparedEpisodes
                      ) -> list[SimulatedEpisode | Rejected]:
    """:func:`simulate_episodes` of a batch :func:`prepare_episodes` made: the same
    results as simulating its seeds in one go."""
    sims = generator.run_prepared(batch.config, batch.prepared)
    return [s if isinstance(s, Rejected) else SimulatedEpisode(s, rng)
            for s, rng in zip(sims, batch.rngs, strict=True)]


def finish_simulated(generator: Generator, config: Any, sim: SimulatedEpisode | Rejected,
                     *, seed: int, episode_id: str, device: str = "cpu") -> Made | Rejected:
    """The second half of :func:`make_episodes`: observe a simulated episode and run
    its gates (a :class:`Rejected` passes through, and one raised is returned)."""
    if isinstance(sim, Rejected):
        return sim
    config = on_device(generator, config, device)
    try:
        return finish_episode(generator, config, sim.sim, sim.rng, seed=seed,
                              episode_id=episode_id, device=device)
    except Rejected as rej:
        return rej


def _made_or_rejected(generator: Generator, config: Any, seed: int,
                      episode_id: str, device: str) -> Made | Rejected:
    try:
        return make_episode(generator, config, seed=seed, episode_id=episode_id, device=device)
    except Rejected as rej:
        return rej


def with_auto_worlds(generator: Generator, config: Any, device: str, *, given: bool) -> Any:
    """``config`` with as many worlds per batch as the GPU takes: on a CUDA ``device``, a
    :class:`~generators.contract.BatchGenerator` with an ``auto_worlds(config, device)``
    (cloth: from free GPU memory) simulates that many episodes together, unless
    ``worlds`` was ``given`` (a ``--set worlds=K`` or a config file's). Says the choice
    on stderr (a logging warning, as ``--device auto`` does). The CPU keeps ``config``."""
    pick = getattr(generator, "auto_worlds", None)
    if given or pick is None or device_type(device) == "cpu" \
            or not isinstance(generator, BatchGenerator):
        return config
    worlds = int(pick(config, device))
    if worlds != getattr(config, "worlds", 1):
        log.warning("%s on %s: %d worlds per batch (from free GPU memory; --set worlds=K "
                    "chooses)", generator.name, device, worlds)
        config = dataclasses.replace(config, worlds=worlds)
    return config


def on_device(generator: Generator, config: Any, device: str) -> Any:
    """``config`` as ``generator`` runs it on ``device``: the generator's own
    ``config_on_device`` (cloth moves its Newton solver there), else ``config`` itself
    (a generator whose simulator has no GPU path; its observer still renders there)."""
    move = getattr(generator, "config_on_device", None)
    return config if move is None else move(config, device)


class EpisodeGenerator:
    """Base of the registered generators: :meth:`generate`, for scripts and tests."""

    def generate(self, config: Any, *, seed: int, episode_id: str,
                 device: str = "cpu") -> Episode:
        """:func:`make_episode`'s episode (without the timings)."""
        return make_episode(self, config, seed=seed, episode_id=episode_id,  # type: ignore[arg-type]
                            device=device).episode
