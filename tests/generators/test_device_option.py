"""``pz generate --device`` (issue 30, items 1 and 5) on a machine without a GPU: the
option's checks, ``auto`` falling back to the CPU with the CPU's episodes, cloth's
solver device, and the Ray task options of a GPU run."""

from __future__ import annotations

import json
import logging
import os

import pytest

from generators.parallel import ray_task_options
from pz_dataset.cli import main as pz
from pz_dataset.device import cuda_device_count
from pz_dataset.errors import UsageError

needs_no_gpu = pytest.mark.skipif(cuda_device_count() > 0, reason="this machine has a GPU")

SMALL = ["--set", "num_frames=4", "--set", "observer.camera.height=32",
         "--set", "observer.camera.width=32", "--set", "observer.gates.min_points=20"]


def _checksums(folder) -> dict[str, str]:
    rows = [json.loads(line) for line in (folder / "manifest.jsonl").read_text().splitlines()]
    return {r["episode_id"]: r["checksum"] for r in rows if "episode_id" in r}  # (after the header)


@needs_no_gpu
def test_a_gpu_that_is_not_there_is_a_usage_error(tmp_path, caplog):
    out = tmp_path / "d"
    caplog.set_level(logging.ERROR)
    assert pz(["generate", "test-scene", "--out", str(out), "--device", "cuda:1",
               "--num-episodes", "1", "--no-progress", *SMALL]) == 2
    assert "--device cuda:1: 0 CUDA devices visible" in caplog.text
    assert not out.exists()


def test_a_misspelled_device_is_refused_by_the_parser(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        pz(["generate", "test-scene", "--out", str(tmp_path / "d"), "--device", "gpu"])
    assert exc.value.code == 2
    assert "not a device: 'gpu'" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


@needs_no_gpu
def test_auto_without_a_gpu_makes_the_cpu_episodes(tmp_path, caplog, capsys):
    caplog.set_level(logging.WARNING)
    runs = {}
    for device in ("cpu", "auto"):
        out = tmp_path / device
        assert pz(["generate", "test-scene", "--out", str(out), "--device", device,
                   "--num-episodes", "2", "--seed", "4", "--workers", "1", "--no-progress",
                   *SMALL]) == 0
        runs[device] = _checksums(out)
    assert "--device auto: no CUDA device visible, using the CPU" in caplog.text
    assert len(runs["cpu"]) == 2 and runs["auto"] == runs["cpu"]


def test_cloth_moves_its_solver_to_the_device_and_the_cpu_leaves_the_config():
    from generators.cloth import GENERATOR, ClothConfig
    from generators.episodes import on_device

    config = ClothConfig()
    assert on_device(GENERATOR, config, "cpu") is config
    moved = on_device(GENERATOR, config, "cuda:0")
    assert moved.sim.device == "cuda:0" and config.sim.device == "cpu"
    assert moved.garment == config.garment
    from generators.test_scene import GENERATOR as TEST_SCENE
    from generators.test_scene import TestSceneConfig

    ts = TestSceneConfig()
    assert on_device(TEST_SCENE, ts, "cuda:0") is ts  # (no GPU simulator: rendering only)


def test_ray_task_options_ask_for_one_gpu_per_task():
    assert ray_task_options("cpu", {"CPU": 8.0, "GPU": 2.0}) == ({}, 8, "CPUs")
    assert ray_task_options("cuda:0", {"CPU": 8.0, "GPU": 2.0}) == ({"num_gpus": 1}, 2, "GPUs")
    with pytest.raises(UsageError, match="declares no GPU"):
        ray_task_options("cuda:0", {"CPU": 8.0})


def test_a_local_ray_with_a_declared_gpu_gives_each_task_its_gpu():
    """On a local Ray started with one declared GPU, a task with these options is
    given GPU 0 (its ``CUDA_VISIBLE_DEVICES``), which the task then calls cuda:0."""
    ray = pytest.importorskip("ray")
    if ray.is_initialized():
        pytest.skip("a Ray session is already running")
    ray.init(num_cpus=1, num_gpus=1, include_dashboard=False, log_to_driver=False)
    try:
        options, workers, unit = ray_task_options("cuda:0", ray.cluster_resources())
        assert (options, workers, unit) == ({"num_gpus": 1}, 1, "GPUs")

        @ray.remote(**options)
        def seen() -> tuple[list, str | None]:
            return ray.get_gpu_ids(), os.environ.get("CUDA_VISIBLE_DEVICES")

        ids, visible = ray.get(seen.remote())
        assert [int(i) for i in ids] == [0] and visible == "0"
    finally:
        ray.shutdown()


def test_the_mix_dry_run_on_a_gpu_says_its_costs_are_cpu_figures(capsys):
    assert pz(["generate", "mix", "--frames", "2.9M", "--dry-run", "--device", "cuda"]) == 0
    out = capsys.readouterr().out
    assert "--device cuda: no GPU generation costs are measured" in out \
        or "GPU-h" in out  # (the shipped costs file may hold GPU costs: both say so)
    assert pz(["generate", "mix", "--frames", "2.9M", "--dry-run"]) == 0
    assert "no GPU generation costs" not in capsys.readouterr().out


def test_auto_worlds_is_a_power_of_two_that_fits_half_the_free_memory():
    from generators.cloth.generator import MAX_AUTO_WORLDS, WORLD_BYTES_PER_VERTEX, auto_worlds

    per = WORLD_BYTES_PER_VERTEX * 1000  # one world of 1,000 vertices
    assert auto_worlds(0, 1000) == 1
    assert auto_worlds(per, 1000) == 1  # half of it does not fit one world: still one
    assert auto_worlds(2 * per, 1000) == 1
    assert auto_worlds(2 * 12 * per, 1000) == 8  # 12 fit: the power of two below
    assert auto_worlds(2 * 16 * per, 1000) == 16
    assert auto_worlds(2 * 16 * per, 2000) == 8  # larger garments, fewer worlds
    assert auto_worlds(80 * 2 ** 30, 1000) == MAX_AUTO_WORLDS  # an 80 GB card: the cap
    assert auto_worlds(2 * 16 * per, 1000, share=0.25) == 8


def test_worlds_per_batch_are_chosen_on_a_gpu_only_when_not_given(caplog):
    import dataclasses

    from generators.cloth import GENERATOR, ClothConfig
    from generators.cloth.generator import WORLD_BYTES_PER_VERTEX, ClothGenerator
    from generators.episodes import with_auto_worlds
    from generators.test_scene import GENERATOR as TEST_SCENE

    class SixteenWorldsFree(ClothGenerator):
        """The cloth generator on a card with room for 32 worlds (no GPU here)."""

        def auto_worlds(self, config, device):
            from generators.cloth.generator import auto_worlds

            return auto_worlds(32 * WORLD_BYTES_PER_VERTEX * config.garment.target_vertices,
                               config.garment.target_vertices)

    cfg = ClothConfig()
    assert with_auto_worlds(GENERATOR, cfg, "cpu", given=False) is cfg  # the CPU: as it is
    gpu = SixteenWorldsFree()
    assert with_auto_worlds(gpu, cfg, "cuda:0", given=True) is cfg  # --set worlds=K wins
    with caplog.at_level(logging.WARNING):
        chosen = with_auto_worlds(gpu, cfg, "cuda:0", given=False)
    assert chosen.worlds == 16 and cfg.worlds == 1
    assert dataclasses.replace(chosen, worlds=1) == cfg
    assert "16 worlds per batch" in caplog.text and "--set worlds=K" in caplog.text
    ts = TEST_SCENE.config_cls()  # not a batch generator: nothing to choose
    assert with_auto_worlds(TEST_SCENE, ts, "cuda:0", given=False) is ts
