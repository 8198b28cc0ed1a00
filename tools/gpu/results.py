"""The GPU kit's results: the machine's description, a printed summary, and collecting
a fetched results tarball into docs/performance.md.

A results tarball (``results-<part>.tgz``, written by run.sh) holds::

    steps.tsv            one line per step: name, exit status, seconds, time limit
    env.json             the machine, written by the preflight step
    manifest.json        the kit's manifest (wheels, data checksum and recipe)
    logs/<step>.log      each step's output
    emd_gpu.json         bench: figures of tools.perf.emd_gpu
    perf_<variant>.json  bench: figures of tools.perf.reference_gpu (eager, compile, ...)
    perf_<variant>.profile.txt   torch.profiler tables, where profiled
    short/               short: tools.gpu.short_run's OUT folder (summary.json,
                         table.md, the results JSONs, train.log; no weights)
    baselines.json       baselines: figures of tools.perf.baselines at the board's settings
    baselines_gpu_scale.json  baselines: the same at each entry's GPU-scale config
    baselines_profile.json    baselines: tools.perf.baselines_profile (where a step goes)
"""

from __future__ import annotations

import contextlib
import importlib.metadata as md
import json
import logging
import os
import platform
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from typing import Any

from pz_dataset.errors import RunError

log = logging.getLogger(__name__)

#: steps.tsv exit statuses of a step stopped by its time limit (timeout; timeout -k)
TIMED_OUT = {124, 137}
#: the order of reference_gpu JSONs in the docs table (others follow, sorted)
PERF_ORDER = ("perf_eager.json", "perf_compile.json")
#: the tools.perf.baselines JSONs of the ``baselines`` part, in the docs table's order
BASELINES_JSONS = ("baselines.json", "baselines_gpu_scale.json")
#: the tools.perf.baselines_profile JSON of the ``baselines`` part
PROFILE_JSON = "baselines_profile.json"
#: entry points that the parts resolve through importlib.metadata (group, name)
ENTRY_POINTS = (("pointzero.tasks", "pointzero"), ("pointzero.tasks", "gbnd"),
                ("pointzero.models", "static"), ("pointzero.models", "pointzero-reg"),
                ("pointzero.models", "ptv3"))


def write_entry_points(into: Path, pyproject: Path | None = None) -> Path:
    """The project's distribution metadata (``METADATA``, ``entry_points.txt`` of every
    entry-point group of pyproject.toml) as a ``.dist-info`` folder in ``into``: on
    PYTHONPATH it lets importlib.metadata find the tasks and entries of a project that
    is not installed. Returns the folder."""
    import tomllib

    from pz_dataset.files import write_text_atomic
    from tools.gpu.layout import REPO

    proj = tomllib.loads((pyproject or REPO / "pyproject.toml").read_text())["project"]
    name, version = proj["name"], proj["version"]
    folder = into / f"{name.replace('-', '_')}-{version}.dist-info"
    folder.mkdir(parents=True, exist_ok=True)
    groups = dict(proj.get("entry-points", {}))
    if proj.get("scripts"):
        groups["console_scripts"] = proj["scripts"]
    text = "".join(f"[{g}]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items()) + "\n"
                   for g, eps in groups.items())
    write_text_atomic(folder / "entry_points.txt", text)
    write_text_atomic(folder / "METADATA",
                      f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
    return folder


# --------------------------------------------------------------------- preflight


#: modules the preflight imports (``modules=None``)
PREFLIGHT_MODULES = ("zarr", "numcodecs", "pz_dataset", "benchmarks.emd_torch",
                     "tools.perf.reference_gpu", "tools.gpu.short_run", "tools.perf.baselines")


def preflight(out: Path, *, wheels: list[str], dry: bool,
              modules: tuple[str, ...] | None = None) -> int:
    """Describe the machine into ``out`` (JSON) and check that the kit's packages and
    the project (``modules``, default :data:`PREFLIGHT_MODULES`) import, and that what
    the wheels require is installed. Returns 1 when something is missing (each problem
    is printed), else 0."""
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    env: dict[str, Any] = {"dry": dry, "python": platform.python_version(),
                           "executable": sys.executable, "platform": platform.platform(),
                           "cpu_count": os.cpu_count(), "packages": {}, "problems": []}
    problems = env["problems"]
    for name in ["torch", "triton", "numpy", "scipy", "numba", *wheels]:
        try:
            env["packages"][name] = md.version(name)
        except md.PackageNotFoundError:
            env["packages"][name] = None
    for name in wheels:
        if env["packages"].get(name) is None:
            problems.append(f"{name} is not installed (the kit's wheel did not install?)")
            continue
        for line in md.requires(name) or []:
            req = Requirement(line)
            if req.marker is not None and not req.marker.evaluate({"extra": ""}):
                continue
            try:
                have = md.version(canonicalize_name(req.name))
            except md.PackageNotFoundError:
                problems.append(f"{name} needs {req}, which is not installed")
                continue
            if req.specifier and not req.specifier.contains(have, prereleases=True):
                problems.append(f"{name} needs {req}, installed {req.name} {have}")
    for module in PREFLIGHT_MODULES if modules is None else modules:
        try:
            __import__(module)
        except Exception as exc:  # report every failing import, not only the first
            problems.append(f"import {module}: {type(exc).__name__}: {exc}")
    eps = md.entry_points()
    for group, name in ENTRY_POINTS:
        if not eps.select(group=group, name=name):
            problems.append(f"entry point {group}:{name} not found (the project's metadata "
                            "is not on PYTHONPATH: kit entrypoints)")
    try:
        import torch

        env["cuda_available"] = torch.cuda.is_available()
        env["torch_cuda"] = torch.version.cuda
        if torch.cuda.is_available():
            props = torch.cuda.get_device_properties(0)
            env["gpu"] = torch.cuda.get_device_name(0)
            env["gpu_memory_gib"] = props.total_memory / 2**30
            env["gpu_capability"] = f"{props.major}.{props.minor}"
            env["gpu_multiprocessors"] = props.multi_processor_count
    except Exception as exc:
        problems.append(f"torch: {type(exc).__name__}: {exc}")
    if shutil.which("nvidia-smi"):  # a read-only query of the card's state
        q = subprocess.run(["nvidia-smi", "--query-gpu=name,driver_version,memory.total,"
                            "clocks.sm,clocks.max.sm,temperature.gpu,power.draw",
                            "--format=csv"], capture_output=True, text=True, timeout=30)
        env["nvidia_smi"] = q.stdout.strip() or q.stderr.strip()
    if not dry and not env.get("cuda_available"):
        problems.append("no CUDA device visible to torch")
    out.write_text(json.dumps(env, indent=1))
    print(f"python {env['python']}, torch {env['packages'].get('torch')}, "
          f"gpu {env.get('gpu', 'none')}, kit packages "
          + ", ".join(f"{n} {env['packages'].get(n)}" for n in wheels))
    for p in problems:
        print(f"preflight problem: {p}")
    return 1 if problems else 0


# ----------------------------------------------------------------------- summary


def read_steps(folder: Path) -> list[dict[str, Any]]:
    """steps.tsv as dicts (name, rc, seconds, limit); rc None for a skipped step."""
    path = folder / "steps.tsv"
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        name, rc, seconds, limit = (line.split("\t") + ["", "", "", ""])[:4]
        rows.append({"name": name, "rc": None if rc == "skipped" else int(rc),
                     "seconds": int(seconds or 0), "limit": int(limit or 0)})
    return rows


def step_status(step: dict[str, Any]) -> str:
    rc = step["rc"]
    if rc is None:
        return "skipped (no time left)"
    if step["name"] == "stage" and rc == 3:
        return "waiting for the next call's pieces"
    if rc in TIMED_OUT:
        return f"TIMED OUT after {step['seconds']} s (limit {step['limit']} s)"
    return "ok" if rc == 0 else f"FAILED (exit {rc})"


def summary(folder: Path) -> str:
    """A short text of a results folder: each step's status and the main figures."""
    lines = [f"results in {folder}"]
    for s in read_steps(folder):
        lines.append(f"  {s['name']:<16} {step_status(s):<40} {s['seconds']:>4} s")
    env = _load(folder / "env.json")
    if env:
        lines.append(f"machine: {env.get('gpu', 'no GPU')}, python {env.get('python')}, "
                     f"torch {env.get('packages', {}).get('torch')}"
                     + (" (DRY RUN)" if env.get("dry") else ""))
    emd = _load(folder / "emd_gpu.json")
    for kind, k in (emd or {}).get("kinds", {}).items():
        ok = sum(c["ok"] for c in k.get("scipy", []))
        lines.append(f"EMD {kind}: {k['emd_per_s']:.0f} EMD/s at N = {emd['n']}, max gap "
                     f"{k['max_gap']:.1e}, scipy {ok}/{len(k.get('scipy', []))}")
    perf = [r for p in perf_jsons(folder) for r in (_load(p) or {}).get("results", [])]
    if perf:
        from tools.perf.reference_gpu import table

        lines.append(table(perf))
    for name in BASELINES_JSONS:
        for r in (_load(folder / name) or {}).get("results", []):
            lines.append(f"{r['entry']} ({r['scale']}): " + (
                f"FAILED {r['error']}" if r.get("error") else
                f"{r['samples_per_s']:.1f} training samples/s, "
                f"{r['scenes_per_s']:.1f} scenes/s"))
    for r in (_load(folder / PROFILE_JSON) or {}).get("results", []):
        lines.append(f"profile {r['entry']} ({r['variant']}): " + (
            f"FAILED {r['error']}" if r.get("error") else
            f"{r['s_per_step'] * 1e3:.0f} ms/step, "
            f"{r.get('launches_per_step') or 0:.0f} launches/step"))
    gen = _load(folder / "gen.json")
    if gen:
        from tools.gpu.gen_run import line

        lines += [line(r) for r in gen.get("steps", [])]
    table_md = folder / "short" / "table.md"
    if table_md.is_file():
        lines.append(table_md.read_text().strip())
        s = _load(folder / "short" / "summary.json") or {}
        lines.append(f"short run: {s.get('step')} steps in "
                     f"{(s.get('train_seconds') or 0) / 60:.1f} min on {s.get('device')}")
    return "\n".join(lines)


def perf_jsons(folder: Path) -> list[Path]:
    found = {p.name: p for p in folder.glob("perf_*.json")}
    first = [found.pop(n) for n in PERF_ORDER if n in found]
    return first + [found[n] for n in sorted(found)]


def _load(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


# ----------------------------------------------------------------------- collect


class CollectError(RunError, RuntimeError):
    """A results tarball that cannot be collected (says which and why)."""


def unpack(tarball: Path, into: Path, name: str | None = None) -> Path:
    """Extract a results tarball into ``into/<name>`` (default: the tarball's name
    without .tgz), replacing an older copy, refusing links, devices and paths outside
    that folder."""
    name = name or tarball.name.removesuffix(".tgz").removesuffix(".tar.gz")
    dest = into / name
    into.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=into))
    try:
        with tarfile.open(tarball, "r:gz") as tar:
            for m in tar.getmembers():
                if not (m.isfile() or m.isdir()):
                    raise CollectError(f"{tarball}: member {m.name!r} is not a plain file "
                                       "or folder")
            tar.extractall(tmp, filter="data")
    except (tarfile.TarError, OSError, EOFError) as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise CollectError(f"{tarball}: not a readable results tarball ({exc})") from exc
    except CollectError:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if not (tmp / "steps.tsv").is_file():
        shutil.rmtree(tmp, ignore_errors=True)
        raise CollectError(f"{tarball}: no steps.tsv inside; not written by "
                           "tools/gpu/run.sh")
    shutil.rmtree(dest, ignore_errors=True)
    os.replace(tmp, dest)
    return dest


def _unique_names(tarballs: list[Path]) -> list[str]:
    """Folder names for the tarballs: their stems, numbered when two share one (two
    ``results-bench.tgz`` of two calls)."""
    stems = [t.name.removesuffix(".tgz").removesuffix(".tar.gz") for t in tarballs]
    names, seen = [], {}
    for stem in stems:
        seen[stem] = seen.get(stem, 0) + 1
        names.append(stem if stems.count(stem) == 1 else f"{stem}-{seen[stem]}")
    return names


@contextlib.contextmanager
def _argv(argv: list[str]):
    saved = sys.argv
    sys.argv = argv
    try:
        yield
    finally:
        sys.argv = saved


def collect(tarballs: list[Path], *, into: Path, doc: Path | None = None,
            allow_dry: bool = False) -> list[str]:
    """Unpack results tarballs and write their docs/performance.md sections with the
    scripts' own writers (``emd_gpu --from-json``, ``reference_gpu --write-doc``,
    ``short_run --write-doc``, ``tools.perf.baselines --from-json``). The reference_gpu JSONs of
    all tarballs make one section (e.g. a second ``bench`` call with ``ONLY=...``), and
    so do the tools.perf.baselines JSONs; of several EMD figures or short
    runs, the last tarball's is written. ``doc`` writes into another file instead of
    the repository's page. Returns the names of the sections written.

    Raises:
        CollectError: a tarball is unreadable, holds a dry run (CPU smoke test) and
            ``allow_dry`` is False, or a writer refused its figures.
    """
    from tools.perf import report

    tarballs = [Path(t) for t in tarballs]
    folders = [unpack(t, into, name) for t, name in zip(tarballs, _unique_names(tarballs),
                                                        strict=True)]
    emd: Path | None = None
    short: Path | None = None
    perf: list[Path] = []
    baselines: list[Path] = []
    profiles: list[Path] = []
    for t, f in zip(tarballs, folders, strict=True):
        env = _load(f / "env.json") or {}
        if env.get("dry") and not allow_dry:
            raise CollectError(f"{t} holds a dry run (CPU smoke test, PZ_GPU_KIT_DRY=1): its "
                               "figures are not the GPU's; pass --allow-dry to write them "
                               "anyway (best with --doc to another file)")
        for s in read_steps(f):
            if s["rc"] != 0:
                log.warning("%s: step %s %s", f.name, s["name"], step_status(s))
        if (f / "emd_gpu.json").is_file():
            emd = f / "emd_gpu.json"
        perf += perf_jsons(f)
        baselines += [f / n for n in BASELINES_JSONS if (f / n).is_file()]
        if (f / PROFILE_JSON).is_file():
            profiles.append(f / PROFILE_JSON)
        if (f / "short" / "summary.json").is_file():
            short = f / "short"
    saved = report.DOC
    if doc is not None:
        report.DOC = Path(doc)
    written = []
    try:
        if emd is not None:
            fig = json.loads(emd.read_text())
            if str(fig.get("device", "")).startswith("cuda"):
                from tools.perf import emd_gpu

                with _argv(["tools.perf.emd_gpu", "--from-json", str(emd)]):
                    emd_gpu.main()
                written.append("emd_gpu")
            else:
                log.warning("%s: EMD figures from %s, not a GPU: section not written", emd,
                            fig.get("device"))
        if perf:
            from tools.perf import reference_gpu

            if reference_gpu.main(["--write-doc", *map(str, perf)]) != 0:
                raise CollectError(f"reference_gpu --write-doc refused {', '.join(map(str, perf))}")
            written.append("reference_gpu")
        if short is not None:
            from tools.gpu import short_run

            if short_run.main(["--write-doc", str(short)]) != 0:
                raise CollectError(f"{short}: short_run --write-doc failed")
            device = (_load(short / "summary.json") or {}).get("device", "CPU")
            written.append("reference_short_run" if device != "CPU"
                           else "reference_short_run_cpu")
        if baselines:
            from tools.perf import baselines as baselines_perf

            if baselines_perf.main(["--from-json", *map(str, baselines)]) != 0:
                raise CollectError("tools.perf.baselines --from-json refused "
                                   f"{', '.join(map(str, baselines))}")
            written.append("baselines_gpu")
        if profiles:
            from tools.perf import baselines_profile

            baselines_profile.main(["--from-json", *map(str, profiles)])
            written.append(baselines_profile.SECTION)
    finally:
        report.DOC = saved
    return written
