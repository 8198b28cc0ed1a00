"""The GPU kit (tools/gpu): travel size, data packing, run.sh's dry mode, collect."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from tools.gpu import recipe, travel
from tools.gpu.build import build, pack_data, sha256
from tools.gpu.kit import main as kit_main
from tools.gpu.layout import REPO, KitLayout
from tools.gpu.results import CollectError, collect, read_steps, unpack
from tools.perf import report

RUN_SH = REPO / "tools" / "gpu" / "run.sh"


# ------------------------------------------------------------------ travel size


def _git(root: Path, *args: str) -> None:
    subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True)


@pytest.fixture
def checkout(tmp_path) -> Path:
    """A git checkout: 3 tracked files in 2 nested folders, one untracked file, an
    ignored folder and an ignored file, a link, a tracked file deleted locally."""
    root = tmp_path / "repo"
    (root / "d1" / "d2").mkdir(parents=True)
    (root / "a.txt").write_bytes(b"x" * 10)
    (root / "d1" / "b.txt").write_bytes(b"x" * 20)
    (root / "d1" / "d2" / "c.bin").write_bytes(b"x" * 5000)
    (root / "gone.txt").write_bytes(b"x" * 7)
    (root / ".gitignore").write_text("/ign/\n*.log\n")
    _git(root, "init", "-q")
    _git(root, "add", ".")
    _git(root, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    (root / "gone.txt").unlink()
    (root / "u.txt").write_bytes(b"x" * 3)
    (root / "z.log").write_bytes(b"x" * 999)
    (root / "ign" / "sub").mkdir(parents=True)
    (root / "ign" / "sub" / "w.bin").write_bytes(b"x" * 100)
    (root / "ign" / "top.bin").write_bytes(b"x" * 50)
    (root / "ign" / "link").symlink_to(root / "d1")
    return root


def test_travel_counts_files_folders_and_links(checkout):
    rep = travel.measure(checkout, [])
    # a.txt, d1/b.txt, d1/d2/c.bin, .gitignore (tracked), u.txt (untracked); gone.txt,
    # z.log and ign/ stay behind
    assert (rep.tree.files, rep.tree.dirs, rep.tree.links) == (5, 2, 0)
    gitignore = len("/ign/\n*.log\n")
    assert rep.tree.bytes == 10 + 20 + 5000 + 3 + gitignore
    assert rep.tree.charged == rep.tree.bytes + travel.ENTRY_BYTES * 7
    assert rep.carry.entries == 0 and rep.ok

    rep = travel.measure(checkout, ["ign"])
    # ign/, ign/sub/ ; top.bin, sub/w.bin ; the link is counted, not followed
    assert (rep.carry.files, rep.carry.dirs, rep.carry.links) == (2, 2, 1)
    assert rep.carry.bytes == 150
    assert rep.total.entries == 7 + 5 and rep.total.bytes == rep.tree.bytes + 150
    assert rep.total.largest[0] == (5000, "d1/d2/c.bin")

    # a nested carry path brings its parent folders; a file carries itself
    rep = travel.measure(checkout, ["ign/sub", "z.log"])
    assert (rep.carry.files, rep.carry.dirs) == (2, 2) and rep.carry.bytes == 1099


def test_travel_refuses_over_the_limit_and_bad_carry(checkout, monkeypatch, capsys):
    rep = travel.measure(checkout, ["ign"])
    monkeypatch.setattr(travel, "LIMIT_BYTES", rep.total.charged - 1)
    assert not travel.measure(checkout, ["ign"]).ok
    assert kit_main(["check", "--root", str(checkout), "--carry", "ign"]) == 1
    assert "REFUSED" in capsys.readouterr().out
    monkeypatch.setattr(travel, "LIMIT_BYTES", rep.total.charged)
    assert kit_main(["check", "--root", str(checkout), "--carry", "ign"]) == 0
    bad = travel.measure(checkout, ["nothere", *[f"p{i}" for i in range(8)]])
    assert not bad.ok
    assert any("at most 8" in p for p in bad.problems)
    assert any("'nothere' does not exist" in p for p in bad.problems)


def test_travel_counts_many_small_files_as_entries(checkout):
    many = checkout / "ign" / "many"
    many.mkdir()
    for i in range(300):
        (many / f"f{i}").write_bytes(b"x")
    rep = travel.measure(checkout, ["ign/many"])
    # 300 one-byte files charge 300 entries, far more than their bytes
    assert rep.carry.files == 300 and rep.carry.bytes == 300
    assert rep.carry.charged == 300 + travel.ENTRY_BYTES * (300 + 2)


# ------------------------------------------------------------------ the recipe


def test_recipe_is_the_one_in_the_reference_model_docs():
    text = (REPO / "docs" / "reference_model.md").read_text()
    block = text.split("The data of the\nruns there", 1)[1].split("```bash", 1)[1]
    block = block.split("```", 1)[0].replace("\\\n", " ")
    opts = re.search(r'S="([^"]*)"', block).group(1).split()
    assert tuple(opts) == recipe.EPISODE_OPTIONS
    steps = re.findall(r"pz generate (\S+) --out (\S+) --num-episodes (\d+) --seed (\d+) \$S",
                       block)
    assert [recipe.GenerateStep(o, g, int(n), int(s)) for g, o, n, s in steps] == \
        list(recipe.SHORT_RUN_DATA)
    note = recipe.data_note()
    assert "380 training episodes" in note and "32 held-out ones" in note
    assert "articulated 140 + 130, seeds 100 and 102" in note


def test_wheels_cover_what_the_gpu_image_lacks():
    from tools.gpu.build import runtime_closure, wheel_pins

    closure = runtime_closure()
    pins = wheel_pins()
    assert {"zarr", "numcodecs", "donfig", "google-crc32c"} <= set(pins)
    assert set(pins) == set(closure) - recipe.DEVICE_IMAGE
    assert "torch" not in pins and "numpy" not in pins
    assert all(pins[n] == closure[n] for n in pins)


# ------------------------------------------------------------------ data packing


def test_pack_data_is_reproducible_and_complete(loader_dir, tmp_path):
    from pz_dataset.io.layout import LOCK_FILE

    assert (loader_dir / LOCK_FILE).exists()  # the writer's lock file: it stays out
    a = pack_data({"train": loader_dir, "eval": loader_dir}, tmp_path / "a.tgz")
    b = pack_data({"train": loader_dir, "eval": loader_dir}, tmp_path / "b.tgz")
    assert sha256(tmp_path / "a.tgz") == sha256(tmp_path / "b.tgz") and a == b
    assert a["episodes"] == {"train": 5, "eval": 5}
    with tarfile.open(tmp_path / "a.tgz") as tar:
        names = tar.getnames()
        assert all(m.mtime == 0 and m.uid == 0 for m in tar.getmembers())
    assert names[0] == "eval" and "train/info.json" in names
    assert not any(n.endswith(LOCK_FILE) for n in names)
    files = sum(1 for p in loader_dir.rglob("*") if p.is_file() and p.name != LOCK_FILE)
    assert a["files"] == 2 * files
    # what comes out opens as the same datasets
    out = tmp_path / "x"
    with tarfile.open(tmp_path / "a.tgz") as tar:
        tar.extractall(out, filter="data")
    from pz_dataset.io.reader import open_dataset

    assert len(open_dataset(str(out / "train"))) == 5


# ------------------------------------------------------------------ run.sh, dry


def _dry_env(kit: Path, base: Path, **extra: str) -> dict[str, str]:
    """run.sh's environment for a dry run of ``kit`` with scratch and results under base."""
    return {**os.environ, "PZ_GPU_KIT_DRY": "1", "PYTHON": sys.executable,
            "PZ_GPU_KIT": str(kit), "PZ_GPU_TMP": str(base / "tmp"), "OUT": str(base / "out"),
            **extra}


@pytest.fixture(scope="module")
def dry_runs(loader_dir, tmp_path_factory):
    """A kit packing the small loader dataset (no wheels), and the three parts run by
    run.sh's dry mode on this CPU: {"kit": layout, "bench": tgz, "short": tgz,
    "baselines": tgz, ...}."""
    base = tmp_path_factory.mktemp("gpukit")
    layout = KitLayout(base / "kit")
    manifest = build(layout, wheels=False, data_dirs={"train": loader_dir, "eval": loader_dir},
                     note="the test loader dataset")
    out = base / "out"
    env = _dry_env(layout.carry, base)
    runs = {"kit": layout, "manifest": manifest, "out": out}
    for part in ("bench", "short", "baselines"):
        proc = subprocess.run(["bash", str(RUN_SH), part], env=env, capture_output=True,
                              text=True, timeout=900)
        runs[f"{part}_log"] = proc.stdout + proc.stderr
        assert proc.returncode == 0, runs[f"{part}_log"][-4000:]
        runs[part] = out / f"results-{part}.tgz"
    return runs


def _members(tgz: Path) -> set[str]:
    with tarfile.open(tgz) as tar:
        return {m.name.removeprefix("./") for m in tar.getmembers() if m.isfile()}


def test_dry_bench_writes_one_tarball_with_every_step(dry_runs):
    names = _members(dry_runs["bench"])
    assert {"steps.tsv", "env.json", "manifest.json", "summary.txt", "emd_gpu.json",
            "perf_eager.json", "perf_eager.profile.txt", "perf_adamw_foreach.json",
            "perf_sdpa_math.json", "logs/preflight.log", "logs/perf_eager.log",
            "logs/emd_gpu.log"} <= names
    assert sorted(p.name for p in dry_runs["out"].iterdir()) == [
        "results-baselines.tgz", "results-bench.tgz", "results-short.tgz"]
    folder = unpack(dry_runs["bench"], dry_runs["out"].parent / "unpacked")
    steps = {s["name"]: s for s in read_steps(folder)}
    assert list(steps) == ["verify", "entrypoints", "preflight", "perf_eager", "emd_gpu",
                           "perf_adamw_foreach", "perf_sdpa_math"]
    assert all(s["rc"] == 0 and 0 < s["limit"] <= 200 for s in steps.values())
    env = json.loads((folder / "env.json").read_text())
    assert env["dry"] is True and env["problems"] == []
    perf = json.loads((folder / "perf_eager.json").read_text())["results"][0]
    assert [s["samples"] for s in perf["sampling"]] == [1, 2]
    assert "aten::" in perf["train"]["profile"]
    assert "perf_eager" in dry_runs["bench_log"].split("summary")[-1]


def test_dry_short_runs_the_short_run_from_the_packed_data(dry_runs):
    names = _members(dry_runs["short"])
    assert {"steps.tsv", "env.json", "short/summary.json", "short/table.md",
            "short/train.log", "short/checkpoint_config.json", "short/pointzero-reg.json",
            "short/static.json", "logs/unpack.log", "logs/short_run.log"} <= names
    assert not any(n.endswith(".safetensors") for n in names)  # no weights come back
    folder = unpack(dry_runs["short"], dry_runs["out"].parent / "unpacked")
    summary = json.loads((folder / "short" / "summary.json").read_text())
    assert summary["step"] == 3 and summary["eval_scenes"] == 5
    assert summary["data_note"] == "the test loader dataset"
    assert [s["name"] for s in read_steps(folder)] == ["verify", "entrypoints", "preflight",
                                                       "unpack", "short_run"]


def test_dry_baselines_times_the_learned_entries_from_the_packed_data(dry_runs):
    names = _members(dry_runs["baselines"])
    assert {"steps.tsv", "env.json", "baselines.json", "baselines_gpu_scale.json",
            "logs/baselines.log", "logs/baselines_gpu_scale.log"} <= names
    folder = unpack(dry_runs["baselines"], dry_runs["out"].parent / "unpacked")
    steps = read_steps(folder)
    # the short part ran before on the same scratch folder: its unpacked data are reused
    assert "data already unpacked" in dry_runs["baselines_log"]
    assert [s["name"] for s in steps] == ["verify", "entrypoints", "preflight", "baselines",
                                          "baselines_gpu_scale", "baselines_profile"]
    assert all(s["rc"] == 0 for s in steps)
    prof = json.loads((folder / "baselines_profile.json").read_text())["results"]
    assert [(r["entry"], r["variant"]) for r in prof] == [("ptv3", "as configured"),
                                                         ("ptv3", "offsets+cudnn")]
    assert prof[1]["sets"] == ['model.sparse_conv="offsets"', 'model.sdpa="auto"']
    for r in prof:
        assert "error" not in r and r["s_per_step"] > 0 and r["top_host"]
        assert set(r["labels_ms_per_step"]) == {"pz.ptv3.tables", "pz.ptv3.cpe",
                                                "pz.ptv3.attention", "pz.ptv3.mlp"}
    # one matrix product per occupied kernel offset: far more operators a step
    assert prof[1]["aten_ops_per_step"] > 1.5 * prof[0]["aten_ops_per_step"]
    board = json.loads((folder / "baselines.json").read_text())
    assert board["data"] == "the test loader dataset" and board["env"]["device_type"] == "cpu"
    assert [(r["entry"], r["scale"]) for r in board["results"]] == [
        ("gbnd", "board"), ("pointzero-reg", "board")]
    gpu = json.loads((folder / "baselines_gpu_scale.json").read_text())["results"]
    assert [(r["entry"], r["scale"], r["config"]) for r in gpu] == [
        ("gbnd", "gpu", "baselines/configs/gbnd_gpu.toml")]
    for r in board["results"] + gpu:
        assert "error" not in r and r["samples_per_s"] > 0 and r["scenes_per_s"] > 0
    assert gpu[0]["parameters"] == 2_907_651  # hidden 512 (docs/baselines.md)
    assert "gbnd (gpu):" in dry_runs["baselines_log"].split("summary")[-1]


def test_entry_point_metadata_matches_the_installed_project(tmp_path):
    """What run.sh puts on PYTHONPATH of a GPU machine (the project is not installed
    there) names the same tasks and entries as the installed project."""
    import importlib.metadata as md

    from tools.gpu.results import ENTRY_POINTS, write_entry_points

    folder = write_entry_points(tmp_path)
    made = md.PathDistribution(folder)
    installed = md.distribution("pointzero-toolkit")
    assert made.metadata["Name"] == "pointzero-toolkit"
    for group in ("pointzero.tasks", "pointzero.models", "pz.commands"):
        assert {(e.name, e.value) for e in made.entry_points.select(group=group)} == \
            {(e.name, e.value) for e in installed.entry_points.select(group=group)}, group
    for group, name in ENTRY_POINTS:
        assert made.entry_points.select(group=group, name=name)


def test_run_sh_refuses_a_broken_kit(dry_runs, tmp_path):
    kit = tmp_path / "carry"
    shutil.copytree(dry_runs["kit"].carry, kit)
    with open(kit / "data.tgz", "r+b") as f:  # one flipped byte
        f.seek(100)
        byte = f.read(1)
        f.seek(100)
        f.write(bytes([byte[0] ^ 0xFF]))
    env = _dry_env(kit, tmp_path)
    proc = subprocess.run(["bash", str(RUN_SH), "short"], env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 1
    assert "do not match SHA256SUMS" in proc.stdout
    folder = unpack(tmp_path / "out" / "results-short.tgz", tmp_path / "u")
    assert [s["name"] for s in read_steps(folder)] == ["verify"]
    assert subprocess.run(["bash", str(RUN_SH), "nothing"], capture_output=True).returncode == 2


def test_run_sh_only_runs_the_named_steps(dry_runs, tmp_path):
    env = _dry_env(dry_runs["kit"].carry, tmp_path, ONLY="perf_sdpa_math")
    proc = subprocess.run(["bash", str(RUN_SH), "bench"], env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:]
    folder = unpack(tmp_path / "out" / "results-bench.tgz", tmp_path / "u")
    assert [s["name"] for s in read_steps(folder)] == ["verify", "entrypoints", "preflight",
                                                       "perf_sdpa_math"]
    assert "perf_eager: not in ONLY" in proc.stdout


def test_kit_build_skips_what_is_up_to_date(dry_runs, loader_dir):
    layout = dry_runs["kit"]
    before = sha256(layout.data), layout.data.stat().st_mtime_ns
    manifest = build(layout, wheels=False, data_dirs={"train": loader_dir, "eval": loader_dir},
                     note="the test loader dataset")
    assert (sha256(layout.data), layout.data.stat().st_mtime_ns) == before
    assert manifest["data"]["sha256"] == dry_runs["manifest"]["data"]["sha256"]
    sums = layout.sums.read_text().split()
    assert sums == [before[0], "data.tgz"]
    assert layout.note.read_text().strip() == "the test loader dataset"


# ------------------------------------------------------------------ collect


def test_collect_refuses_a_dry_run_unless_asked(dry_runs, tmp_path):
    with pytest.raises(CollectError, match="dry run"):
        collect([dry_runs["bench"]], into=tmp_path / "r", doc=tmp_path / "p.md")
    assert not (tmp_path / "p.md").exists()


def test_collect_writes_the_sections_of_a_dry_run(dry_runs, tmp_path):
    doc = tmp_path / "performance.md"
    assert kit_main(["collect", str(dry_runs["bench"]), str(dry_runs["short"]),
                     str(dry_runs["baselines"]),
                     "--into", str(tmp_path / "r"), "--doc", str(doc), "--allow-dry"]) == 0
    text = doc.read_text()
    assert "<!-- perf:reference_gpu:begin -->" in text
    assert "(a CPU check, not a GPU)" in text
    assert "| tiny | 0.3M | eager, AdamW foreach |" in text
    assert "| tiny | 0.3M | eager, AdamW foreach, SDPA math |" in text
    assert "## Reference model: a short CPU training run" in text
    assert "Data: the test loader dataset." in text
    assert "perf:emd_gpu" not in text  # CPU figures: emd_gpu writes no section
    gpu = text.split("<!-- perf:baselines_gpu:begin -->")[1].split("<!-- perf:")[0]
    assert "## Learned entries on a GPU" in gpu and "(a CPU check, not a GPU)" in gpu
    assert "| `gbnd` | board |" in gpu and "| `gbnd` | GPU-scale (`gbnd_gpu.toml`) |" in gpu
    assert "Data: the test loader dataset; not the leaderboard's data" in gpu
    prof = text.split("<!-- perf:baselines_profile:begin -->")[1].split("<!-- perf:")[0]
    assert "## Learned entries: where a training step goes" in prof
    assert "| `ptv3` | as configured |" in prof and "| `ptv3` | offsets+cudnn |" in prof
    assert (tmp_path / "r" / "results-short" / "short" / "table.md").is_file()
    assert report.DOC != doc  # the page is the repository's again


def test_collect_merges_two_calls_of_one_part(dry_runs, tmp_path):
    """Two bench calls (a second one with ONLY=..., say) come back as two
    results-bench.tgz: both are kept, and their perf rows make one section."""
    tgzs = []
    for call in ("a", "b"):
        (tmp_path / call).mkdir()
        tgzs.append(shutil.copy(dry_runs["bench"], tmp_path / call / "results-bench.tgz"))
    doc = tmp_path / "performance.md"
    assert collect(tgzs, into=tmp_path / "r", doc=doc, allow_dry=True) == ["reference_gpu"]
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["results-bench-1",
                                                                  "results-bench-2"]
    rows = [ln for ln in doc.read_text().splitlines() if ln.startswith("| tiny |")]
    assert len(rows) == 6


def test_collect_names_the_gpu_and_the_date(dry_runs, tmp_path):
    """Results as a GPU writes them (device fields of a CUDA run) give the GPU sections,
    each naming the card and the run's date."""
    folder = unpack(dry_runs["bench"], tmp_path / "src")
    env = json.loads((folder / "env.json").read_text())
    env["dry"] = False
    (folder / "env.json").write_text(json.dumps(env))
    emd = json.loads((folder / "emd_gpu.json").read_text())
    emd.update(device="cuda", gpu="NVIDIA H100 80GB HBM3", date="2027-01-02")
    (folder / "emd_gpu.json").write_text(json.dumps(emd))
    for p in folder.glob("perf_*.json"):
        d = json.loads(p.read_text())
        d["env"].update(device="NVIDIA H100 80GB HBM3", device_type="cuda")
        d["date"] = "2027-01-02"
        p.write_text(json.dumps(d))
    tgz = tmp_path / "results-bench.tgz"
    with tarfile.open(tgz, "w:gz") as tar:
        tar.add(folder, arcname=".")
    doc = tmp_path / "performance.md"
    assert collect([tgz], into=tmp_path / "r", doc=doc) == ["emd_gpu", "reference_gpu"]
    text = doc.read_text()
    for name in ("emd_gpu", "reference_gpu"):
        section = text.split(f"<!-- perf:{name}:begin -->")[1].split("<!-- perf:")[0]
        assert "Measured 2027-01-02 on NVIDIA H100 80GB HBM3" in section


def test_collect_refuses_links_and_foreign_tarballs(tmp_path):
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "steps.tsv").write_text("verify\t0\t1\t60\n")
    os.symlink("/etc/passwd", tmp_path / "src" / "evil")
    tgz = tmp_path / "results-bench.tgz"
    with tarfile.open(tgz, "w:gz") as tar:
        tar.add(tmp_path / "src", arcname=".")
    with pytest.raises(CollectError, match="not a plain file"):
        unpack(tgz, tmp_path / "r")
    other = tmp_path / "other.tgz"
    with tarfile.open(other, "w:gz") as tar:
        tar.add(tmp_path / "src" / "steps.tsv", arcname="x.tsv")
    with pytest.raises(CollectError, match="no steps.tsv"):
        unpack(other, tmp_path / "r")
    (tmp_path / "junk.tgz").write_bytes(b"not a tarball")
    with pytest.raises(CollectError, match="not a readable"):
        unpack(tmp_path / "junk.tgz", tmp_path / "r")
    assert not list((tmp_path / "r").iterdir())  # nothing half-extracted stays


def test_calls_fit_the_device_tool(capsys):
    assert kit_main(["calls"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    lines = [ln for ln in out if not ln.startswith("gen ")]
    assert [ln.split(":")[0] for ln in lines] == ["bench", "short", "baselines"]
    for ln in lines:
        call = json.loads(ln.split(": ", 1)[1])
        assert len(call["command"]) < 2000 and call["carry"] == [".gpukit/carry"]
        assert call["timeout_s"] == 600
    for ln in out[len(lines):]:  # the gen part's call folders, where they are built
        call = json.loads(ln.split(": ", 1)[1])
        assert call["command"] == "bash tools/gpu/run.sh gen"
        assert call["carry"][0].startswith(".gpukit/gen/call")
