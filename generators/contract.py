"""What a generator is: its config, what it returns, what it may offer besides.

A generator samples a scene from ``(config, rng)``, simulates it and returns a
:class:`Simulated`: the :class:`~pz_dataset.observe.scene.SceneTrajectory`, the
subtype, the gates to check on the observation, a few stats and its wall-clock
timings. It never observes, never builds an Episode and knows nothing about files:
:func:`generators.episodes.make_episode` does observe -> gates -> meta -> Episode
for every generator, and :mod:`generators.runner` writes what that returns.

A physics gate that needs no observation (NaN, penetration, strain) raises
:class:`Rejected` inside ``simulate``; a gate that needs the observed points (the
moving part must be seen to move) is declared in ``Simulated.gates``
(:mod:`generators.gates`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from pz_dataset.config import DISTRIBUTION, check_values, keys_in
from pz_dataset.errors import Rejected
from pz_dataset.observe.observer import ObserverConfig
from pz_dataset.observe.scene import SceneTrajectory
from pz_dataset.observe.splits import DEFAULT_SPLIT_FRACTIONS
from pz_dataset.schema import Split

__all__ = ["BatchGenerator", "Gate", "Generator", "GeneratorConfig", "Rejected",
           "SheetVariants", "Simulated"]

#: split name -> fraction of the episodes: splits of the schema, fractions summing to 1
SplitFractions = Annotated[dict[str, float], keys_in(s.value for s in Split), DISTRIBUTION]


@dataclass
class GeneratorConfig:
    """The fields every generator's config has, and their checks.

    A generator's config derives from it, adds its own fields and extends
    :meth:`validate` (calling ``super().validate()`` first).
    """

    __test__: ClassVar[bool] = False  # the Test* configs are no pytest test classes

    #: number of stored frames T
    num_frames: int = 10
    #: frame rate of the stored frames [1/s]
    fps: float = 10.0
    #: camera, lighting, quality gates and conditioning (shared by all generators)
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    #: split fractions, assigned from the episode seed
    split_fractions: SplitFractions = field(default_factory=lambda: dict(DEFAULT_SPLIT_FRACTIONS))

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first bad field: the rules of the fields' types
        first (:func:`pz_dataset.config.check_values`, nested configs too), then the
        checks across fields."""
        check_values(self)
        if self.num_frames < 2:
            raise ValueError(f"num_frames must be >= 2, got {self.num_frames}")
        if not self.fps > 0:
            raise ValueError(f"fps must be > 0, got {self.fps}")
        self.observer.validate()


class Gate(Protocol):
    """A check of the observed episode: returns its figures for ``meta["stats"]``.

    Raises:
        Rejected: the observation fails the check (the reason is counted).
    """

    def check(self, arrays: dict[str, np.ndarray]) -> dict[str, Any]: ...


@dataclass(frozen=True)
class Simulated:
    """What a generator's ``simulate`` returns."""

    #: the simulated scene, in world coordinates
    scene: SceneTrajectory
    #: the episode's subtype (``meta["subtype"]``)
    subtype: str
    #: checks of the observation, in order; their figures follow the observer's stats
    gates: tuple[Gate, ...] = ()
    #: figures of the scene for ``meta["stats"]`` (after the observer's, before the gates')
    stats: dict[str, Any] = field(default_factory=dict)
    #: wall-clock seconds of the generator's steps (never stored in the episode)
    timings: dict[str, float] = field(default_factory=dict)
    #: the observer config to observe with, when the generator fits it to the scene
    #: (articulated: the camera distance from the object's size); None = the config's
    observer: ObserverConfig | None = None


class Generator(Protocol):
    """What a registered generator provides.

    ``simulate`` draws every random number from ``rng`` (made by the caller from
    the episode seed, and used afterwards by the observer) and raises
    :class:`Rejected` when the simulated scene fails a physics gate. Its config has
    been validated by the caller.
    """

    name: str
    version: str
    category: str
    config_cls: type
    #: modules whose versions go into ``meta["versions"]`` (pz and numpy always do)
    packages: tuple[str, ...]

    def simulate(self, config: Any, rng: np.random.Generator) -> Simulated: ...


@runtime_checkable
class BatchGenerator(Protocol):
    """A generator that simulates several episodes together (``--set worlds=K``)."""

    def simulate_batch(self, config: Any,
                       rngs: list[np.random.Generator]) -> list[Simulated | Rejected]:
        """One result per rng, in order: what ``simulate`` would return or raise,
        up to the solver's floating-point tolerance."""
        ...


@runtime_checkable
class PreparedBatches(Protocol):
    """A batch generator whose ``simulate_batch`` splits in two: host-side preparation
    (sampling, building the simulator's model) and the simulation itself, so a schedule
    can prepare the next batch while one runs (``simulate_batch(config, rngs)`` is
    ``run_prepared(config, prepare_batch(config, rngs))``)."""

    def prepare_batch(self, config: Any, rngs: list[np.random.Generator]) -> Any:
        """Everything of ``simulate_batch`` before the simulation (draws from ``rngs``
        exactly what ``simulate_batch`` draws before it)."""
        ...

    def run_prepared(self, config: Any, prepared: Any) -> list[Simulated | Rejected]:
        """The rest of ``simulate_batch``, on what :meth:`prepare_batch` returned."""
        ...


@runtime_checkable
class SheetVariants(Protocol):
    """A generator whose contact sheet shows chosen variants (``pz sheet``)."""

    def sheet_variants(self, config: Any) -> list[tuple[str, Any]]:
        """``(label, config)`` of each tile."""
        ...
