"""The learned leaderboard, end to end, by one command: ``make leaderboard``.

    python -m tools.leaderboard_run [--root runs/leaderboard] [--steps 1000] [--lanes 2]
        [--only NAME ...] [--write-doc] [--dry-run]

Every step is a ``pz`` command (printed before it runs) and is resumable: a
finished step is skipped on a rerun, an interrupted training resumes from its
last checkpoint.

1. **Data** (:data:`DATA`): ``pz generate`` with fixed seeds at 64 x 64 px into
   ``ROOT/data/train`` (all three categories; garments at 300 vertices) and
   ``ROOT/data/heldout`` (other seeds: no training episode is held out).
2. **Split**: ``pz bench split ROOT/data/heldout --split all`` pins the held-out
   scenes and their 512 benchmark points into ``ROOT/split.json``.
3. **Training** (:data:`ENTRIES`), under one :class:`Protocol` (:data:`PROTOCOL`):
   every learned entry trains on the same episodes (split ``all`` of the training
   folder, pinned by its fingerprint in ``ROOT/protocol.json``), with the paper's
   horizon H = 10, for the same budget in samples seen: ``steps`` optimizer steps
   of batch 16 (default 1000), the whole warm-up and cosine schedule; a run whose
   config deviates is refused (:func:`check_protocol`). A budget of samples, not of
   wall time, gives the same models on any machine and under any load; the wall
   time of each run is measured and reported beside it.
   ``ROOT/runs/NAME/plan.json`` records the plan and the protocol and marks a
   finished run.
4. **Scoring**: ``pz bench run --split-file ROOT/split.json --workers 2`` for
   every learned entry (checkpoints named in ``ROOT/entries.toml``, read through
   ``POINTZERO_ENTRY_CONFIG``) and every analytic one.
5. **Table**: ``pz bench table`` over the results, a training table (steps,
   samples, wall time, rate, parameters, final loss) and the ordering against the paper's,
   written to ``ROOT/leaderboard.md`` and (``--write-doc``) into
   docs/leaderboard.md; ``pz bench leaderboard`` builds ``ROOT/site/index.html``.

Models see the loader's batches (``pz_dataset.torch``) with the same
normalization and augmentations; the budget, not the model, differs from the
paper (days on 8 GPUs there, minutes on two CPU cores here).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

log = logging.getLogger("tools.leaderboard_run")

REPO = Path(__file__).resolve().parent.parent
#: optimizer steps per learned entry (batch 16): the board's budget
STEPS = 1000
#: batch size of every learned entry
BATCH = 16
#: benchmark points per held-out scene (the 64 x 64 px episodes track a few hundred)
NUM_POINTS = 512
#: samples per scene (deterministic entries are scored once)
SAMPLES = 10
#: scoring processes (this machine's cores)
WORKERS = 2

_IMAGE = ["--set", "observer.camera.height=64", "--set", "observer.camera.width=64",
          "--set", "observer.gates.min_points=120", "--episodes-per-shard", "32"]
_GARMENT = ["--set", "garment.target_vertices=300"]


@dataclass(frozen=True)
class DataStep:
    """One ``pz generate`` command of the recipe."""

    out: str  # "train" or "heldout"
    generator: str
    num_episodes: int
    seed: int
    options: tuple[str, ...] = ()

    def argv(self, root: Path) -> list[str]:
        return ["generate", self.generator, "--out", str(root / "data" / self.out),
                "--num-episodes", str(self.num_episodes), "--seed", str(self.seed),
                *self.options, *_IMAGE, "--no-progress"]


#: the fixed training set (all three categories) and the held-out one (other seeds)
DATA: tuple[DataStep, ...] = (
    DataStep("train", "articulated", 200, 500),
    DataStep("train", "rigid", 80, 501),
    DataStep("train", "cloth", 60, 502, ("--subtype", "all", *_GARMENT)),
    DataStep("heldout", "articulated", 24, 600),
    DataStep("heldout", "rigid", 12, 601),
    DataStep("heldout", "cloth", 12, 602, ("--subtype", "all", *_GARMENT)),
)

#: the paper's horizon H: frames per sample, frame 0 included (Sec. "Baselines": every
#: method "with a prediction horizon of H = 10"; T = 10 frames, frames 2..T predicted)
HORIZON = 10


@dataclass(frozen=True)
class Protocol:
    """The board's one protocol: every learned entry's training run is derived from it
    (:meth:`overrides`), :func:`check_configs` refuses a run that deviates, and the
    board writes it (:meth:`as_dict`) into ``ROOT/protocol.json``, every run's
    ``plan.json`` and the leaderboard's text.

    - the episodes: the whole training folder (``split``: ``"all"``, every episode
      whatever split ``pz generate`` gave it; the held-out scenes are another folder,
      of other seeds), pinned by the folder's dataset fingerprint
      (:func:`episodes_fingerprint`, recorded when the board runs);
    - the horizon: ``horizon`` frames per sample (the paper's H = 10). PointZero
      predicts the H - 1 future frames at once (``model.num_frames = H``); every
      baseline trains its differentiable rollout over the whole horizon, H - 1 steps
      from frame 0 (``rollout.num_frames = H``, ``rollout.steps = H - 1``), the steps
      it rolls out at scoring. No entry is held below H by memory at the board's size;
      the GPU figures of docs/performance.md (PTv3 at 16 x 2048 points: 9.6 GiB at
      5 steps) leave room for 9 on an 80 GB card;
    - the budget: ``steps`` optimizer steps of ``batch_size`` samples for every entry
      (``budget`` samples seen), ``num_points`` points a sample, the same loader
      (frame, augmentations, category mix, one epoch = the dataset's length), the
      whole warm-up and cosine schedule, no time limit;
    - scoring: ``samples`` samples a scene (S; deterministic entries are scored once),
      the held-out split's ``num_points`` points.
    """

    split: str = "all"
    horizon: int = HORIZON
    steps: int = STEPS
    batch_size: int = BATCH
    num_points: int = NUM_POINTS
    samples: int = SAMPLES
    #: the coordinates every model sees (pz_train.config.DataConfig.frame)
    frame: str = "camera"

    def __post_init__(self) -> None:
        from pz_dataset.config import ConfigError

        for name in ("horizon", "steps", "batch_size", "num_points", "samples"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"protocol: {name} must be an integer >= 1, got {value!r}")
        if self.horizon < 2:
            raise ConfigError(f"protocol: horizon must be >= 2 frames, got {self.horizon}")

    @property
    def budget(self) -> int:
        """Training samples seen by every entry: steps x batch."""
        return self.steps * self.batch_size

    @property
    def rollout_steps(self) -> int:
        """The steps a rolled-out baseline trains: the whole horizon from frame 0."""
        return self.horizon - 1

    def overrides(self, task: str) -> list[str]:
        """The ``key=value`` overrides that put a run of ``task`` (a config's ``task``
        key) on the protocol; they come last, so that no entry's own setting wins."""
        if task == "pointzero":
            horizon = [f"model.num_frames={self.horizon}"]
        else:
            horizon = [f"rollout.num_frames={self.horizon}",
                       f"rollout.steps={self.rollout_steps}"]
        return [f"data.split={json.dumps(self.split)}", f"data.num_points={self.num_points}",
                f"data.frame={json.dumps(self.frame)}", "data.samples_per_epoch=null",
                "data.num_workers=1", f"batch_size={self.batch_size}", f"steps={self.steps}",
                "time_limit_s=0", *horizon]

    def as_dict(self) -> dict[str, Any]:
        return {"split": self.split, "horizon": self.horizon,
                "rollout_steps": self.rollout_steps, "steps": self.steps,
                "batch_size": self.batch_size, "budget_samples": self.budget,
                "num_points": self.num_points, "samples": self.samples, "frame": self.frame}

    def sentence(self) -> str:
        """The protocol in one paragraph (the board's text)."""
        return (f"Protocol (`tools.leaderboard_run.Protocol`): every learned entry trains on "
                f"split `{self.split}` of the training folder (every episode of it), "
                f"{self.steps} steps of batch {self.batch_size} = {self.budget:,} samples of "
                f"{self.num_points} points, in the `{self.frame}` frame, with the horizon "
                f"H = {self.horizon} (PointZero predicts the {self.rollout_steps} future "
                f"frames at once; every baseline trains its {self.rollout_steps}-step rollout "
                f"from frame 0, as it rolls out at scoring); scored with S = {self.samples} "
                f"samples a scene (deterministic entries once).")


#: the published board's protocol
PROTOCOL = Protocol()


@dataclass(frozen=True)
class Entry:
    """A learned entry of the board: its name (``pointzero.models``), the config
    ``pz train`` takes (repository-relative) and the overrides of the board."""

    name: str
    config: str
    sets: tuple[str, ...] = ()
    #: rough relative cost of a training step, to start the longest runs first when
    #: trainings share the cores (PGND, GBND, PTv3: samples/s of a 10-step run at one
    #: thread on this machine, 2026-12-16; PointZero: estimated; ParticleFormer: its
    #: board run of 2026-12-20, about twice PTv3's time a step)
    cost: float = 1.0

    @property
    def task(self) -> str:
        """The ``task`` key of the entry's config file (default ``pointzero``)."""
        from pz_dataset.config import read_config_file
        from pz_train.config import DEFAULT_TASK

        return str(read_config_file(REPO / self.config).get("task", DEFAULT_TASK))

    def overrides(self, steps: int, num_points: int = NUM_POINTS,
                  log_every: int = 20, protocol: Protocol = PROTOCOL) -> list[str]:
        """The ``key=value`` overrides of the entry's board run: its own settings, then
        ``protocol``'s (with ``steps`` and ``num_points`` of this board)."""
        p = replace(protocol, steps=steps, num_points=num_points)
        return [f"log_every={log_every}", *self.sets, f"checkpoint_every={max(1, steps // 4)}",
                *p.overrides(self.task)]

    def train_argv(self, root: Path, steps: int, num_points: int = NUM_POINTS,
                   log_every: int = 20, protocol: Protocol = PROTOCOL) -> list[str]:
        sets = self.overrides(steps, num_points, log_every, protocol)
        return ["train", str(root / "data" / "train"), "--config", str(REPO / self.config),
                "--out", str(root / "runs" / self.name),
                "--no-progress", *[x for s in sets for x in ("--set", s)]]


ENTRIES: tuple[Entry, ...] = (
    # PointZero tiny, regression, scratch image encoder at 112 px
    Entry("pointzero-reg", "reference_model/configs/short_gpu.toml",
          ('model.size="tiny"', "optim.lr=1e-3", "optim.warmup_steps=100"), cost=0.4),
    # the same network and budget with the flow-matching objective, scored with S samples
    Entry("pointzero-fm", "reference_model/configs/short_gpu.toml",
          ('model.size="tiny"', 'objective.kind="fm"', "optim.lr=1e-3",
           "optim.warmup_steps=100"), cost=0.4),
    Entry("particleformer", "baselines/configs/particleformer.toml", ("optim.warmup_steps=100",),
          cost=7.0),
    Entry("pgnd", "baselines/configs/pgnd.toml", ("optim.warmup_steps=100",), cost=3.4),
    Entry("gbnd", "baselines/configs/gbnd.toml", ("optim.warmup_steps=100",), cost=1.0),
    Entry("ptv3", "baselines/configs/ptv3.toml", ("optim.warmup_steps=100",), cost=3.5),
)
ANALYTIC = ("static", "nearest-track", "rigid-fit")


def entry_configs(entries: tuple[Entry, ...], protocol: Protocol = PROTOCOL, *,
                  data: Path | None = None) -> dict[str, Any]:
    """Each entry's run config as the board's ``pz train`` builds it (its file and
    :meth:`Entry.overrides` under ``protocol``; ``data``: the training folder), by
    name. Nothing is trained."""
    from pz_train.task import load_run_config

    out = {}
    for e in entries:
        sets = e.overrides(protocol.steps, protocol.num_points, protocol=protocol)
        if data is not None:
            sets.append(f"data.path={json.dumps(str(data))}")
        out[e.name] = load_run_config(file=REPO / e.config, overrides=sets)
    return out


def protocol_problems(configs: dict[str, Any], protocol: Protocol = PROTOCOL) -> list[str]:
    """What in the run configs ``configs`` (by entry name) deviates from ``protocol``:
    the split, the budget (steps, batch), the points, the frame, the horizon (PointZero's
    ``model.num_frames``; a baseline's rollout frames and trained steps), and any
    difference between the entries' ``data`` sections (the loader's worker count
    and the folder aside); one line per problem, naming the entry and the key."""
    import dataclasses

    problems = []
    want = {"data.split": protocol.split, "data.num_points": protocol.num_points,
            "data.frame": protocol.frame, "steps": protocol.steps,
            "batch_size": protocol.batch_size, "time_limit_s": 0}
    for name, cfg in configs.items():
        found = {"data.split": cfg.data.split, "data.num_points": cfg.data.num_points,
                 "data.frame": cfg.data.frame, "steps": cfg.steps,
                 "batch_size": cfg.batch_size, "time_limit_s": cfg.time_limit_s}
        if cfg.task == "pointzero":
            want_h = {"model.num_frames": protocol.horizon}
            found_h = {"model.num_frames": cfg.model.num_frames}
        else:
            want_h = {"rollout.num_frames": protocol.horizon,
                      "rollout.steps (trained)": protocol.rollout_steps}
            found_h = {"rollout.num_frames": cfg.rollout.num_frames,
                       "rollout.steps (trained)": cfg.rollout.train_steps}
        for key, value in {**want, **want_h}.items():
            got = {**found, **found_h}[key]
            if got != value:
                problems.append(f"{name}: {key} is {got!r}, the protocol's is {value!r}")
    loaders = {name: {k: v for k, v in dataclasses.asdict(cfg.data).items()
                      if k not in ("num_workers", "path")} for name, cfg in configs.items()}
    if loaders:
        first, ref = next(iter(loaders.items()))
        for name, d in loaders.items():
            for key in sorted(set(ref) | set(d)):
                if d.get(key) != ref.get(key):
                    problems.append(f"{name}: data.{key} is {d.get(key)!r}, {first}'s is "
                                    f"{ref.get(key)!r}")
    return problems


def check_protocol(entries: tuple[Entry, ...], protocol: Protocol = PROTOCOL, *,
                   data: Path | None = None) -> dict[str, Any]:
    """:func:`entry_configs`, refused when :func:`protocol_problems` finds any.

    Raises:
        pz_dataset.config.ConfigError: every deviation, one per line.
    """
    from pz_dataset.config import ConfigError

    configs = entry_configs(entries, protocol, data=data)
    problems = protocol_problems(configs, protocol)
    if problems:
        raise ConfigError("the board's entries deviate from its protocol "
                          "(tools.leaderboard_run.Protocol):\n  " + "\n  ".join(problems))
    return configs


def episodes_fingerprint(folder: Path, split: str = "all") -> tuple[str, int]:
    """The dataset fingerprint (:func:`pz_dataset.io.metadata.fingerprint`) and the
    number of the episodes of ``folder`` that ``split`` trains on."""
    from pz_dataset import open_dataset
    from pz_dataset.io.metadata import fingerprint

    ds = open_dataset(str(folder), split=None if split == "all" else split)
    return fingerprint(ds.entries), len(ds.entries)

#: the paper's synthetic table orders the methods the same way on every category
#: (best first; "~" marks a tie the paper reports as about equal)
PAPER_ORDER = ("pointzero", "ptv3 ~ pgnd", "gbnd ~ particleformer")


@dataclass
class Board:
    """One leaderboard run under ``root``; the defaults are the published board's,
    the fields let a test run a tiny one end to end."""

    root: Path
    steps: int = STEPS
    dry_run: bool = False
    data_steps: tuple[DataStep, ...] = DATA
    num_points: int = NUM_POINTS
    samples: int = SAMPLES
    workers: int = WORKERS
    #: trainings run side by side (each gets cores / lanes torch threads)
    lanes: int = 1
    log_every: int = 20
    pz: list[str] = field(default_factory=lambda: [sys.executable, "-m", "pz_dataset.cli"])

    @property
    def protocol(self) -> Protocol:
        """:data:`PROTOCOL` with this board's steps, points and samples."""
        return replace(PROTOCOL, steps=self.steps, num_points=self.num_points,
                       samples=self.samples)

    @property
    def train_dir(self) -> Path:
        return self.root / "data" / "train"

    @property
    def protocol_file(self) -> Path:
        return self.root / "protocol.json"

    def protocol_record(self) -> dict[str, Any]:
        """The protocol and the episodes it trains on (the training folder's fingerprint
        and count under the protocol's split), as ``ROOT/protocol.json`` holds it; the
        episodes are None before the data exist (a dry run)."""
        rec: dict[str, Any] = {**self.protocol.as_dict(), "episodes": None,
                               "episodes_fingerprint": None}
        if (self.train_dir / "info.json").is_file():
            fp, n = episodes_fingerprint(self.train_dir, self.protocol.split)
            rec.update(episodes=n, episodes_fingerprint=fp)
        return rec

    # -- running pz -----------------------------------------------------------------
    def run(self, argv: list[str], *, env: dict[str, str] | None = None,
            log_file: Path | None = None) -> None:
        cmd = [*self.pz, *argv]
        print("$ pz " + shlex.join(argv), flush=True)
        if self.dry_run:
            return
        full_env = {**os.environ, **(env or {})}
        if log_file is None:
            subprocess.run(cmd, check=True, env=full_env, cwd=REPO)
            return
        log_file.parent.mkdir(parents=True, exist_ok=True)
        with open(log_file, "ab") as f:
            subprocess.run(cmd, check=True, env=full_env, cwd=REPO, stdout=f,
                           stderr=subprocess.STDOUT)

    # -- 1. data ----------------------------------------------------------------------
    def data(self) -> None:
        for step in self.data_steps:  # pz generate resumes: episodes already written are skipped
            self.run(step.argv(self.root))
        if not self.dry_run:
            _write_json(self.protocol_file, self.protocol_record())

    # -- 2. split ---------------------------------------------------------------------
    @property
    def split_file(self) -> Path:
        return self.root / "split.json"

    def split(self) -> None:
        if self.split_file.is_file():
            return
        self.run(["bench", "split", str(self.root / "data" / "heldout"), "--split", "all",
                  "--name", "pointzero-board-heldout", "--num-points", str(self.num_points),
                  "--samples", str(self.samples),
                  "--out", str(self.split_file)])

    # -- 3. training ------------------------------------------------------------------
    def run_dir(self, e: Entry) -> Path:
        return self.root / "runs" / e.name

    def plan(self, e: Entry) -> dict[str, Any]:
        """``e``'s run: the steps it trains (kept, so that a rerun with another
        ``--steps`` does not mix two budgets in one folder)."""
        from pz_dataset.config import ConfigError

        path = self.run_dir(e) / "plan.json"
        record = self.protocol_record()
        if path.is_file():
            plan = json.loads(path.read_text())
            if plan["steps"] != self.steps:
                raise ValueError(f"{path}: this run trains {plan['steps']} steps, not "
                                 f"{self.steps}; use another --root or remove the run")
            old = (plan.get("protocol") or {}).get("episodes_fingerprint")
            new = record["episodes_fingerprint"]
            if old and new and old != new:
                raise ConfigError(f"{path}: this run trains on the episodes {old[:19]}..., "
                                  f"but {self.train_dir} now holds {new[:19]}...; use "
                                  "another --root or remove the run")
            return plan
        plan = {"steps": self.steps, "batch_size": self.protocol.batch_size,
                "protocol": record}
        if not self.dry_run:
            _write_json(path, plan)
        return plan

    def train_all(self, entries: tuple[Entry, ...]) -> None:
        """Train ``entries`` in ``self.lanes`` parallel runs (each with its share of the
        cores as torch threads), the longest first; each run's log is its own file."""
        from concurrent.futures import ThreadPoolExecutor

        from tqdm import tqdm

        check_protocol(entries, self.protocol, data=self.train_dir)
        threads = max(1, (os.cpu_count() or 1) // self.lanes)
        order = sorted(entries, key=lambda e: -e.cost)
        with ThreadPoolExecutor(self.lanes) as pool, \
                tqdm(total=len(order), desc="training", unit="entry", file=sys.stderr) as bar:
            futures = [pool.submit(self.train, e, threads) for e in order]
            for fut in futures:
                fut.result()
                bar.update(1)

    def train(self, e: Entry, threads: int | None = None) -> None:
        """Train ``e`` to its plan; a finished run (``done`` in its plan) is skipped, an
        interrupted one resumes from its latest checkpoint (``pz train``'s default)."""
        plan = self.plan(e)
        if plan.get("done"):
            log.info("%s: trained (%d steps planned)", e.name, plan["steps"])
            return
        t = time.perf_counter()
        env = {} if threads is None else {"OMP_NUM_THREADS": str(threads)}
        self.run(e.train_argv(self.root, plan["steps"], self.num_points, self.log_every,
                              self.protocol),
                 log_file=self.run_dir(e) / "stdout.log", env=env)
        if not self.dry_run:
            plan["train_wall_s"] = plan.get("train_wall_s", 0.0) + time.perf_counter() - t
            plan["done"] = True
            _write_json(self.run_dir(e) / "plan.json", plan)

    # -- 4. scoring -------------------------------------------------------------------
    @property
    def entries_toml(self) -> Path:
        return self.root / "entries.toml"

    def write_entries(self, entries: tuple[Entry, ...]) -> None:
        lines = [f'[{e.name}]\ncheckpoint = "{self.run_dir(e)}"\ndevice = "cpu"\n'
                 for e in entries]
        _write_text(self.entries_toml, "\n".join(lines))

    def score(self, name: str, *, after: Path | None = None) -> None:
        out = self.root / "results" / f"{name}.json"
        if out.is_file() and (after is None or out.stat().st_mtime > after.stat().st_mtime):
            return
        self.run(["bench", "run", str(self.root / "data" / "heldout"), "--model", name,
                  "--split-file", str(self.split_file), "--samples", str(self.samples),
                  "--workers", str(self.workers), "--out", str(out), "--no-progress"],
                 env={"POINTZERO_ENTRY_CONFIG": str(self.entries_toml), "PZ_DEVICE": "cpu"})

    # -- 5. tables ----------------------------------------------------------------------
    def report(self, entries: tuple[Entry, ...]) -> str:
        from benchmarks.tables import markdown_table

        results, rows = [], []
        for name in [e.name for e in entries] + list(ANALYTIC):
            path = self.root / "results" / f"{name}.json"
            if path.is_file():
                results.append(json.loads(path.read_text()))
        for e in entries:
            plan_path = self.run_dir(e) / "plan.json"
            info = latest_checkpoint_info(self.run_dir(e))
            res = next((r for r in results if r["model"] == e.name), None)
            if info is None or res is None or not plan_path.is_file():
                continue
            plan = json.loads(plan_path.read_text())
            loss = (info.get("metrics") or {}).get("loss")
            wall = plan.get("train_wall_s", 0.0)
            done = int(info.get("step", 0))
            rows.append([f"`{e.name}`", f"{done} of {plan['steps']}",
                         f"{done * plan['batch_size']:,}", f"{wall / 60:.1f} min",
                         f"{done * plan['batch_size'] / max(wall, 1e-9):.0f}",
                         f"{res['card'].get('parameters', 0):,}",
                         "-" if loss is None else f"{loss:.4g}", f"`{e.config}`"])
        from tools.perf.report import machine, table

        train_table = table(["entry", "steps", "samples", "wall time", "samples/s",
                             "parameters", "final loss", "config"], rows)
        n = results[0]["num_scenes"] if results else 0
        rec = self.protocol_record()
        episodes = ("" if rec["episodes_fingerprint"] is None else
                    f" The training episodes: {rec['episodes']} (dataset fingerprint "
                    f"`{rec['episodes_fingerprint']}`; `{self.protocol_file.name}` of the "
                    f"run).")
        text = (f"Run {time.strftime('%Y-%m-%d')} on {machine()} by `python -m "
                f"tools.leaderboard_run --steps {self.steps}`.\n\n"
                f"{self.protocol.sentence()}{episodes}\n\n"
                f"Scores: mean over {self.samples} samples (deterministic entries scored "
                f"once), {n} held-out scenes, {self.num_points} points each.\n\n"
                f"{markdown_table(results) if results else '(no results yet)'}\n\n"
                f"Training, every learned entry on the same data for the same "
                f"{self.steps} steps of batch {self.protocol.batch_size} x {self.num_points} "
                f"points, one loader "
                f"worker (wall time on this machine, which other jobs shared):\n\n{train_table}\n\n"
                f"{ordering_sentence(results)} The paper's "
                f"synthetic table: {' < '.join(PAPER_ORDER)} on every category.")
        _write_text(self.root / "leaderboard.md", text + "\n")
        return text

    # -- everything ---------------------------------------------------------------------
    def run_all(self, entries: tuple[Entry, ...] = ENTRIES, *, write_docs: bool = False,
                doc: Path | None = None) -> None:
        """Every step in order, with a progress bar; finished steps are skipped."""
        from tqdm import tqdm

        self.root.mkdir(parents=True, exist_ok=True)
        stages = ["data", "split", "train", "score", "report"]
        with tqdm(stages, desc="leaderboard", unit="step", file=sys.stderr) as bar:
            for stage in bar:
                bar.set_postfix_str(stage)
                if stage == "data":
                    self.data()
                elif stage == "split":
                    self.split()
                elif stage == "train":
                    self.train_all(entries)
                elif stage == "score":
                    self.write_entries(entries)
                    for e in entries:
                        ckpt = self.run_dir(e) / "checkpoints" / "latest"
                        self.score(e.name, after=ckpt if ckpt.is_file() else None)
                    for name in ANALYTIC:
                        self.score(name)
                elif not self.dry_run:
                    text = self.report(entries)
                    print(text)
                    if write_docs:
                        print("wrote", write_doc(text, *(() if doc is None else (doc,))))
        if not self.dry_run:
            self.run(["bench", "leaderboard", str(self.root / "results"), "--out",
                      str(self.root / "site")])


def _write_text(path: Path, text: str) -> None:
    """Write a file atomically (:meth:`pz_dataset.io.layout.Location.write_text_atomic`)."""
    from pz_dataset.io.layout import Location

    Location(str(path.parent)).write_text_atomic(text, path.name)


def _write_json(path: Path, obj: Any) -> None:
    _write_text(path, json.dumps(obj, indent=1))


def latest_checkpoint_info(run_dir: Path) -> dict[str, Any] | None:
    latest = run_dir / "checkpoints" / "latest"
    if not latest.is_file():
        return None
    cfg = run_dir / "checkpoints" / latest.read_text().strip() / "config.json"
    return json.loads(cfg.read_text()) if cfg.is_file() else None


def ordering(results: list[dict[str, Any]]) -> list[str]:
    """Entry names by overall mean EMD, best first."""
    scored = [(r["summary"]["mean"]["emd"]["overall"], r["model"]) for r in results]
    return [name for _, name in sorted(scored)]


def ordering_sentence(results: list[dict[str, Any]]) -> str:
    """The overall mean EMD ordering as a sentence: with every file's scenes, each
    entry with its shared rank and its mean's 95 % interval [cm]
    (``benchmarks.tables.table_data``: paired bootstrap over the scenes); without,
    the strict order of the means."""
    from benchmarks.tables import table_data

    if not results:
        return "Overall EMD ordering here: no results yet."
    data = table_data(results, "mean", [("overall", "emd")], rank_by=("overall", "emd"))
    if not data.shared:
        return f"Overall EMD ordering here (best first): {' < '.join(ordering(results))}."
    parts = [f"{results[i]['model']} {data.ranks[i]} ({data.values[i][0]:.2f} "
             f"[{data.intervals[i][0][0]:.2f}, {data.intervals[i][0][1]:.2f}])"
             for i in data.order]
    return ("Overall EMD ordering here (best first; entry, rank, mean [95 % interval] in cm; "
            "an entry shares the rank of the best-placed entry whose paired difference "
            f"interval with it holds 0): {', '.join(parts)}.")


def write_doc(text: str, doc: Path = REPO / "docs" / "leaderboard.md") -> Path:
    """Replace the generated block of docs/leaderboard.md."""
    begin, end = "<!-- leaderboard:begin -->", "<!-- leaderboard:end -->"
    old = doc.read_text() if doc.is_file() else f"# Leaderboard\n\n{begin}\n{end}\n"
    if begin not in old or end not in old:
        raise ValueError(f"{doc}: no {begin} ... {end} block to replace")
    head, rest = old.split(begin, 1)
    new = f"{head}{begin}\n{text}\n{end}{rest.split(end, 1)[1]}"
    _write_text(doc, new)
    return doc


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", type=Path, default=REPO / "runs" / "leaderboard")
    p.add_argument("--steps", type=int, default=STEPS,
                   help=f"training steps of batch {BATCH} per learned entry (default {STEPS})")
    p.add_argument("--only", action="append", default=[], metavar="NAME",
                   help="learned entries to train and score (default: all)")
    p.add_argument("--lanes", type=int, default=2,
                   help="trainings side by side (default 2: one per core here)")
    p.add_argument("--write-doc", action="store_true", help="write docs/leaderboard.md")
    p.add_argument("--dry-run", action="store_true", help="print the commands only")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    known = {e.name: e for e in ENTRIES}
    bad = [n for n in args.only if n not in known]
    if bad:
        p.error(f"unknown entries {bad}; known: {sorted(known)}")
    entries = tuple(known[n] for n in args.only) if args.only else ENTRIES
    if args.steps < 1:
        p.error(f"--steps must be >= 1, got {args.steps}")
    if args.lanes < 1:
        p.error(f"--lanes must be >= 1, got {args.lanes}")
    board = Board(args.root.resolve(), args.steps, dry_run=args.dry_run, lanes=args.lanes)
    log.info("the board: data, %d trainings of %d steps each in %d lanes, scoring; "
             "resumable", len(entries), args.steps, args.lanes)
    board.run_all(entries, write_docs=args.write_doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
