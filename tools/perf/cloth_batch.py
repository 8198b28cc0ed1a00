"""Cloth worlds in one model: simulation time per batch, per episode and per substep
against the number of worlds, with the host's share.

Usage: ``python -m tools.perf.cloth_batch [--worlds 1,2,4] [--device cpu] [--frames 10]
[--set key=value ...] [--graph] [--profile] [--profile-build N]
[--out-json FILE | --from-json FILE ...] [--no-write]``

Each row samples ``worlds`` episodes (seeds 0, 1, ...) and simulates them as the worlds
of one Newton model, as ``ClothGenerator.simulate_batch`` does (``sample_world`` then
``record_worlds``; its gates and scene building are left out, and nothing is rendered or
written). The time splits into the parts ``record_worlds`` measures
(:class:`generators.cloth.recording.PhaseTimes`): *command*, the host building and
uploading the command tables of the grippers and pushers; *launch*, in
``ClothSim.step`` (on a GPU the kernel launches, asynchronous until Warp's queue is
full; on the CPU device the kernels themselves); *sync*, reading frames back and
waiting for the device at each phase's end. Model building and sampling are the rest.
A warm-up batch of one small world compiles the kernels first.

``--profile-build N`` builds the model of N worlds once more after the rows, untimed, under
``cProfile``, and keeps the host functions with the most cumulative time (where model
building goes on the machine that runs it).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from tools.perf.report import machine, table, write_section

NAME = "cloth_batch"
TITLE = "Cloth worlds in one model"


def _config(args: argparse.Namespace, device: str):
    from generators.cloth import ClothConfig
    from pz_dataset.config import load_config

    sets = list(args.set or [])
    if args.frames:
        sets.append(f"num_frames={args.frames}")
    sets += [f"sim.device={device}"]
    if args.graph:
        sets.append("sim.graph_capture=true")
    return load_config(ClothConfig, overrides=sets), sets


def measure(args: argparse.Namespace) -> dict:
    """Time one batch per worlds count; returns the figures as a JSON-ready dict."""
    import newton
    import warp as wp

    from generators.cloth.garments import GarmentConfig
    from generators.cloth.recording import PhaseTimes, record_worlds
    from generators.cloth.sampling import sample_world

    cfg, sets = _config(args, args.device)
    dev = wp.get_device(args.device)
    warm = _config(args, args.device)[0]
    warm.num_frames, warm.settle_s = 2, 0.01
    warm.garment = GarmentConfig(target_vertices=60)
    record_worlds(warm, [sample_world(warm, np.random.default_rng(0))])
    out: dict = {"device": str(dev), "gpu": dev.name if dev.is_cuda else "none (CPU)",
                 "host": machine(), "date": time.strftime("%Y-%m-%d"), "sets": sets,
                 "warp": wp.__version__, "newton": newton.__version__, "rows": []}
    counts = [int(x) for x in args.worlds.split(",")]
    profile = args.profile and dev.is_cuda
    if args.profile and not dev.is_cuda:
        print("--profile: Warp's activity timing needs a CUDA device; not profiled",
              flush=True)
    for n in counts:
        t0 = time.perf_counter()
        worlds = [sample_world(cfg, np.random.default_rng(args.seed + i)) for i in range(n)]
        sample_s = time.perf_counter() - t0
        pt = PhaseTimes()
        if profile and n == max(counts):  # the largest batch, kernel by kernel
            wp.timing_begin(cuda_filter=wp.TIMING_ALL)
        recs, _ = record_worlds(cfg, worlds, times=pt)
        if profile and n == max(counts):
            out["profile"] = {"worlds": n, "substeps": pt.substeps,
                              "activities": kernel_profile(wp.timing_end())}
        wall = time.perf_counter() - t0
        row = {"worlds": n, "batch_s": wall, "substeps": pt.substeps,
               "sample_s": sample_s, "build_s": pt.build_s,
               "command_s": pt.command_s, "launch_s": pt.launch_s, "sync_s": pt.sync_s,
               "particles": int(np.mean([len(w.initial) for w in worlds])),
               "actions": sorted({r.plan.kind for r in recs}),
               "prefold": any(r.prefold is not None for r in recs)}
        out["rows"].append(row)
        print(f"{n} worlds: {wall:.2f} s per batch, {wall / n:.3f} s per episode, "
              f"{1e3 * wall / pt.substeps:.2f} ms per substep, model building "
              f"{pt.build_s:.2f} s, launch {1e3 * pt.launch_s / pt.substeps:.2f} ms and "
              f"command "
              f"{1e6 * pt.command_s / pt.substeps:.1f} us per substep", flush=True)
        if args.out_json:  # after each row, so that a run cut short keeps what it did
            args.out_json.write_text(json.dumps(out, indent=1))
    if args.profile_build:
        out["build_profile"] = build_profile(cfg, args.profile_build, args.seed)
        if args.out_json:
            args.out_json.write_text(json.dumps(out, indent=1))
    return out


def build_profile(cfg, n: int, seed: int, top: int = 25) -> dict:
    """Model building of ``n`` worlds under cProfile, after one unprofiled build of the
    first world: its wall seconds (profiled, so longer than unprofiled) and the ``top``
    functions by cumulative time."""
    import cProfile
    import pstats

    from generators.cloth.recording import build_worlds
    from generators.cloth.sampling import sample_world

    worlds = [sample_world(cfg, np.random.default_rng(seed + i)) for i in range(n)]
    build_worlds(cfg, worlds[:1])  # unprofiled: Newton's lazy imports are no building
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    build_worlds(cfg, worlds)
    prof.disable()
    wall = time.perf_counter() - t0
    st = pstats.Stats(prof).stats  # {(file, line, name): (cc, nc, tt, ct, callers)}
    ranked = sorted(st.items(), key=lambda kv: -kv[1][3])[:top]
    rows = [{"function": f"{Path(k[0]).name}:{k[1]}({k[2]})", "calls": int(v[1]),
             "tottime_s": float(v[2]), "cumtime_s": float(v[3])} for k, v in ranked]
    print(f"model building of {n} worlds under cProfile: {wall:.2f} s", flush=True)
    for r in rows[:12]:
        print(f"  {r['cumtime_s']:8.2f} s cum {r['tottime_s']:8.2f} s own {r['calls']:8d} "
              f"x {r['function']}", flush=True)
    return {"worlds": n, "wall_s": wall, "functions": rows}


def render_build_profile(fig: dict) -> str:
    """The model-building profile's table (empty without one)."""
    prof = fig.get("build_profile")
    if not prof:
        return ""
    rows = [[f"`{r['function']}`", str(r["calls"]), f"{r['tottime_s']:.2f}",
             f"{r['cumtime_s']:.2f}"] for r in prof["functions"]]
    return (f"Model building of {prof['worlds']} worlds on the host under cProfile "
            f"({prof['wall_s']:.2f} s profiled), the functions with the most cumulative "
            "time:\n\n" + table(["function", "calls", "own s", "cumulative s"], rows))


def kernel_profile(results, top: int = 15) -> list[dict]:
    """Warp's activity timing results summed by name: the ``top`` activities by device
    time, each with its total [ms], count and share of all recorded device time."""
    total: dict[str, list[float]] = {}
    for r in results:
        t = total.setdefault(r.name, [0.0, 0])
        t[0] += float(r.elapsed)
        t[1] += 1
    whole = sum(t[0] for t in total.values()) or 1.0
    ranked = sorted(total.items(), key=lambda kv: -kv[1][0])[:top]
    return [{"name": k, "ms": v[0], "count": int(v[1]), "share": v[0] / whole}
            for k, v in ranked]


def device_ms(prof: dict) -> float:
    """All device time the profile recorded [ms] (its activities are the top ones, each
    with its share of the whole)."""
    top = max(prof["activities"], key=lambda a: a["share"], default=None)
    return top["ms"] / top["share"] if top and top["share"] > 0 else 0.0


def render_profile(fig: dict) -> str:
    """The kernel profile's table (empty without one)."""
    prof = fig.get("profile")
    if not prof:
        return ""
    steps = max(int(prof["substeps"]), 1)
    rows = [[a["name"], f"{a['ms']:.1f}", str(a["count"]), f"{1e3 * a['ms'] / steps:.1f}",
             f"{100 * a['share']:.1f}"] for a in prof["activities"]]
    return (f"Device time by activity in the {prof['worlds']}-world batch (Warp's activity "
            "timing, `wp.timing_begin(TIMING_ALL)`: kernels, copies, graph launches), "
            f"{device_ms(prof) / 1e3:.2f} s in all, {device_ms(prof) / steps:.2f} ms a "
            "substep:\n\n"
            + table(["activity", "ms", "count", "us / substep", "share [%]"], rows))


def render(fig: dict) -> str:
    """The Markdown body of the section for figures from :func:`measure`."""
    rows = []
    for r in fig["rows"]:
        n, wall, steps = r["worlds"], r["batch_s"], r["substeps"]
        sim = r["command_s"] + r["launch_s"] + r["sync_s"]
        build = f"{r['build_s']:.2f}" if "build_s" in r else "-"
        rows.append([str(n), str(r["particles"]), str(steps), f"{wall:.2f}", f"{wall / n:.3f}",
                     f"{wall - sim:.2f}", build,
                     f"{1e3 * wall / steps:.2f}", f"{1e6 * r['command_s'] / steps:.1f}",
                     f"{1e3 * r['launch_s'] / steps:.2f}", f"{r['sync_s']:.2f}",
                     f"{100 * r['command_s'] / sim:.2f}",
                     f"{100 * (r['command_s'] + r['launch_s']) / sim:.1f}",
                     ", ".join(r["actions"]) + (" (+ pre-fold)" if r["prefold"] else "")])
    text = table(["worlds", "particles / world", "substeps", "s / batch", "s / episode",
                  "outside the substeps [s]", "model building [s]", "ms / substep",
                  "command [us / substep]", "launch [ms / substep]",
                  "sync [s]", "command share [%]", "command + launch share [%]", "actions"],
                 rows)
    sets = ", ".join(f"`{s}`" for s in fig["sets"]) or "none"
    cpu = not fig["device"].startswith("cuda")
    note = ("On the CPU device the kernels run inside the launches, so *launch* is the "
            "simulation itself and *command* is the host-side work per substep."
            if cpu else
            "On a GPU *launch* is the host issuing kernels (it blocks only when Warp's "
            "queue is full) and *sync* the host waiting for the device: a large "
            "command + launch share means the host bounds the batch.")
    where = "the CPU device" if cpu else f"{fig['gpu']} (device {fig['device']})"
    graph = "sim.graph_capture=true" in fig["sets"]
    return (f"`tools/perf/cloth_batch.py` on {where}, graph replay "
            f"{'on' if graph else 'off'} (Warp "
            f"{fig['warp']}, Newton {fig['newton']}): one batch per row, worlds from seeds "
            f"0, 1, ..., simulated as the worlds of one model (sampling, model building, "
            f"settling, any pre-fold and the recorded action; no gates, rendering or "
            f"writing), after a warm-up batch. Config: the cloth defaults with {sets}. "
            f"Shares are of command + launch + sync; *outside the substeps* is the rest of "
            f"the batch: sampling the worlds and building the model (*model building*: "
            f"`ClothSim`, timed in runs since 2026-12-24's sparse contact filters). {note}"
            + (f" {fig['note']}" if fig.get("note") else "") + f"\n\n{text}"
            + (f"\n\n{render_profile(fig)}" if fig.get("profile") else "")
            + (f"\n\n{render_build_profile(fig)}" if fig.get("build_profile") else ""))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", default="1,2,4", help="comma-separated worlds counts")
    ap.add_argument("--device", default="cpu", help="Warp device (cpu, cuda, cuda:0)")
    ap.add_argument("--frames", type=int, default=0, help="num_frames (0: the default)")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="cloth config override (repeatable), e.g. settle_s=0.1")
    ap.add_argument("--graph", action="store_true", help="sim.graph_capture on")
    ap.add_argument("--seed", type=int, default=0, help="first world's seed")
    ap.add_argument("--profile", action="store_true",
                    help="on CUDA: device time by kernel in the largest batch (Warp's "
                         "activity timing)")
    ap.add_argument("--profile-build", type=int, default=0, metavar="N",
                    help="after the rows: model building of N worlds under cProfile")
    ap.add_argument("--out-json", type=Path, help="also write the figures here")
    ap.add_argument("--from-json", type=Path, nargs="+",
                    help="write the section from these figures (one table per file, e.g. "
                         "without and with --graph), measuring nothing")
    ap.add_argument("--no-write", action="store_true", help="leave docs/performance.md alone")
    args = ap.parse_args()
    figs = ([json.loads(f.read_text()) for f in args.from_json] if args.from_json
            else [measure(args)])
    body = "\n\n".join(render(f) for f in figs)
    print(body)
    if args.no_write:
        return
    if args.from_json or figs[0]["device"].startswith("cuda"):
        # saved or GPU figures: the header names the machines that measured them (each
        # table names its own), not this one's calibration
        on = [f["host"] if f["device"] == "cpu" else f"{f['gpu']} (host {f['host']})"
              for f in figs]
        path = write_section(NAME, TITLE, body, command="python -m tools.perf.cloth_batch",
                             measured_on="; ".join(dict.fromkeys(on)),
                             date=", ".join(sorted({f["date"] for f in figs})))
    else:
        path = write_section(NAME, TITLE, body)
    print("wrote", path)


if __name__ == "__main__":
    main()
