"""The cloth generator registered as ``cloth``: sample worlds, record them in one Newton
model, pass the recordings through the gates and hand them on as scenes to observe."""

from __future__ import annotations

import dataclasses

import numpy as np

from generators.cloth.config import ClothConfig
from generators.cloth.equilibrium import equilibrium_figures
from generators.cloth.quality import check_gates
from generators.cloth.recording import BuiltWorlds, ClothRecording, build_worlds, record_worlds
from generators.cloth.sampling import ClothWorld, sample_world
from generators.common import floor_object
from generators.contract import Simulated
from generators.episodes import EpisodeGenerator
from pz_dataset.errors import Rejected
from pz_dataset.observe.appearance import procedural_texture
from pz_dataset.observe.scene import Appearance, MeshObject, SceneTrajectory

__all__ = ["GENERATOR", "MAX_AUTO_WORLDS", "WORLD_BYTES_PER_VERTEX", "ClothGenerator",
           "auto_worlds"]

#: GPU memory one world takes, per garment vertex [bytes], for :func:`auto_worlds`: the
#: Newton model's share, VBD's self-contact lists, the collision pipeline's contacts and
#: the recorded frames (an upper bound, to be replaced by the kit's measurement)
WORLD_BYTES_PER_VERTEX = 16 * 1024
#: the most worlds :func:`auto_worlds` picks (past it, throughput stops growing)
MAX_AUTO_WORLDS = 256


def auto_worlds(free_bytes: int, vertices: int, *, share: float = 0.5) -> int:
    """Worlds per batch for ``free_bytes`` of free GPU memory and garments of
    ``vertices`` vertices: the largest power of two whose worlds fit in ``share`` of
    it (a power of two, so that small changes in free memory keep the same batches),
    between 1 and :data:`MAX_AUTO_WORLDS`."""
    fit = int(share * max(free_bytes, 0) // (WORLD_BYTES_PER_VERTEX * max(vertices, 1)))
    if fit < 1:
        return 1
    return min(MAX_AUTO_WORLDS, 1 << (fit.bit_length() - 1))



class ClothGenerator(EpisodeGenerator):
    """Generator object registered as ``cloth``."""

    __test__ = False
    name = "cloth"
    version = "1.0.0"
    category = "deformable"
    config_cls = ClothConfig
    packages = ("newton", "warp", "scipy")

    def config_on_device(self, config: ClothConfig, device: str) -> ClothConfig:
        """``config`` with Newton's solver on ``device`` (a Warp device). The CPU leaves
        ``config`` as it is, so ``--set sim.device=cuda:0`` still moves only the
        simulation."""
        if device == "cpu" or config.sim.device == device:
            return config
        return dataclasses.replace(config, sim=dataclasses.replace(config.sim, device=device))

    def auto_worlds(self, config: ClothConfig, device: str) -> int:
        """Worlds per batch on the CUDA ``device`` (:func:`auto_worlds` of its free memory
        as Warp reports it)."""
        import warp as wp

        return auto_worlds(int(wp.get_device(device).free_memory),
                           int(config.garment.target_vertices))

    def simulate(self, config: ClothConfig, rng: np.random.Generator) -> Simulated:
        """One episode: :meth:`simulate_batch` with one world."""
        result = self.simulate_batch(config, [rng])[0]
        if isinstance(result, Rejected):
            raise result
        return result

    def simulate_batch(self, config: ClothConfig,
                       rngs: list[np.random.Generator]) -> list[Simulated | Rejected]:
        """Simulate one episode per rng together, one world each, in one Newton model.
        Returns the Simulated or the Rejected of each, in order; the timings are the
        batch's divided by its size."""
        return self.run_prepared(config, self.prepare_batch(config, rngs))

    def prepare_batch(self, config: ClothConfig, rngs: list[np.random.Generator]
                      ) -> BuiltWorlds:
        """The first part of :meth:`simulate_batch`: sample the worlds and build their
        Newton model (host work a pipelined schedule does while another batch runs)."""
        return build_worlds(config, [sample_world(config, rng) for rng in rngs])

    def run_prepared(self, config: ClothConfig, built: BuiltWorlds
                     ) -> list[Simulated | Rejected]:
        """The rest of :meth:`simulate_batch`: simulate a built batch and gate it."""
        worlds = built.worlds
        recordings, timings = record_worlds(config, built)
        built.sim = None  # the model's device memory goes as soon as it is recorded
        timings = {k: v / len(worlds) for k, v in timings.items()}
        out: list[Simulated | Rejected] = []
        for w, rec in zip(worlds, recordings, strict=True):
            try:
                out.append(simulated(config, w, rec, timings))
            except Rejected as r:
                out.append(r)
        return out

    def sheet_variants(self, config: ClothConfig) -> list[tuple[str, ClothConfig]]:
        """One contact-sheet tile per garment kind and action (``pz sheet cloth``)."""
        return [(f"{kind} {action}", dataclasses.replace(config, subtypes=(kind,),
                                                         actions=(action,)))
                for kind in config.subtypes for action in config.actions]


def simulated(config: ClothConfig, w: ClothWorld, rec: ClothRecording,
              timings: dict) -> Simulated:
    """A recorded world past the physics gates, as a scene to observe (raises
    :class:`Rejected` from the first gate that fails)."""
    import newton
    import warp

    frames = rec.frames
    quality = check_gates(config, w.garment, rec)
    rng, g, plan = w.rng, w.garment, rec.plan
    times = np.arange(config.num_frames) / config.fps
    if plan.kind == "push":
        cond = plan.grasp_points(times)
    else:
        # the grasped points: on the commanded path while held, then on the cloth
        cond = frames[:, plan.grasp_vertices]
    front = procedural_texture(rng)
    back = procedural_texture(rng) if rng.random() < 0.5 else None
    cloth = MeshObject(g.kind, g.faces, frames, None, instance=1,
                       appearance=Appearance(texture=front, uv=g.uv, back_texture=back))
    objects = [cloth, floor_object(config.table_half_m, config.num_frames, rng,
                                   tiles=(2.0, 8.0))]
    center = 0.5 * (frames[0].mean(axis=0) + frames[-1].mean(axis=0))
    center[2] = 0.05
    physics = {**w.physics, **({"prefold": True} if rec.prefold is not None else {}),
               "action_params": _jsonable(plan.params),
               "num_grasps": len(plan.grasp_vertices),
               "grasp_vertices": plan.grasp_vertices.tolist(),
               "held_particles": [len(h) for h in plan.held],
               "action_duration_s": plan.duration_s,
               "release_s": None if np.isinf(plan.release_s) else plan.release_s,
               "pusher": None if plan.pusher is None else
               {"radius_m": plan.pusher.radius_m, "half_length_m": plan.pusher.half_length_m},
               "quality": quality,
               **({"equilibrium": equilibrium_figures(config, rec.equilibrium)}
                  if rec.equilibrium else {})}
    scene = SceneTrajectory(
        config.fps, objects, actuators=plan.actuators(times), cond_paths=cond,
        center=center, physics=physics,
        simulator={"name": f"newton ({config.sim.solver})", "version": newton.__version__,
                   "warp": warp.__version__, "substep_s": config.sim.substep_s,
                   "iterations": config.sim.iterations,
                   "self_contact": config.sim.self_contact, "device": config.sim.device})
    return Simulated(scene, w.kind, stats={"action": plan.kind}, timings=timings)


def _jsonable(d: dict) -> dict:
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}


GENERATOR = ClothGenerator()
