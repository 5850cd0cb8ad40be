#!/usr/bin/env python3
"""Exec'd UAV processes against the fork server (and bare rclpy processes), in one run.

    .venv/bin/python scripts/bench_fast_start.py                      # S2 and S4, ros2 + zenoh-router, exec + fork
    .venv/bin/python scripts/bench_fast_start.py --scenarios S2 --transports ros2 --no-bare

The loops are ``hetuav_ros.bench.fast_start`` (its docstring says what is measured). Writes
``fast_start.json``, ``fast_start.csv`` and ``fast_start.png`` in --out (default
docs/results/fork-server/) and prints a markdown table and the issue's targets.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hetuav_ros.bench.fast_start import MISSIONS, SPAWNS, run_all, run_dds_costs, targets  # noqa: E402
from hetuav_ros.bench.machine import machine_line  # noqa: E402

COLUMNS = [
    ("discovery (s)", lambda r: r.get("discovery_from_launch_s")),
    ("start-up CPU / UAV, median (s)", lambda r: (r.get("startup_cpu_per_uav_s") or {}).get("median")),
    ("fork server CPU (s)", lambda r: (r.get("fork_server_cpu_s") or {}).get("at_discovery") or None),
    ("RSS / UAV, median (MB)", lambda r: (r.get("uav_rss_mb") or {}).get("median")),
    ("PSS / UAV, median (MB)", lambda r: (r.get("uav_pss_mb") or {}).get("median")),
    ("fork server PSS (MB)", lambda r: (r.get("fork_server_rss_pss_mb") or [None, None])[1] or None),
    ("free -> received p50 (ms)", lambda r: (r.get("latency_free_to_received_ms") or {}).get("median")),
    ("free -> received p99 (ms)", lambda r: (r.get("latency_free_to_received_ms") or {}).get("p99")),
    ("UDP datagrams to discovery (machine)", lambda r: r.get("udp_datagrams_to_discovery")),
    ("mission wall (s)", lambda r: r.get("mission_wall_s")),
    ("complete", lambda r: r.get("mission_complete")),
]


def _fmt(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    return f"{x:.4g}" if isinstance(x, float) else str(x)


def table(rows: list[dict]) -> str:
    out = ["| scenario | run | " + " | ".join(c for c, _ in COLUMNS) + " |",
           "|---|---|" + "---|" * len(COLUMNS)]
    for r in rows:
        run = "bare rclpy" if r["label"] == "bare" else f"{r['label']}, {r['spawn']}"
        out.append(f"| {r['scenario']} ({r['n']}) | {run} | " + " | ".join(_fmt(get(r)) for _, get in COLUMNS) + " |")
    return "\n".join(out)


def thread_table(rows: list[dict]) -> str:
    """Where each UAV process's CPU went by the end of discovery, by thread class (mean per UAV)."""
    out = ["| scenario | run | thread class | CPU s / UAV at discovery | wake-ups / UAV at discovery | "
           "CPU s / UAV at the end | wake-ups / UAV at the end |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        run = "bare rclpy" if r["label"] == "bare" else f"{r['label']}, {r['spawn']}"
        at, end = r.get("threads_at_discovery") or {}, r.get("threads_at_end") or {}
        for k in sorted(set(at) | set(end)):
            a, e = at.get(k, {}), end.get(k, {})
            out.append(f"| {r['scenario']} | {run} | {k} | {_fmt(a.get('cpu_s'))} | {_fmt(a.get('wakeups'))} | "
                       f"{_fmt(e.get('cpu_s'))} | {_fmt(e.get('wakeups'))} |")
    return "\n".join(out)


def dds_table(rows: list[dict]) -> str:
    out = ["| bare processes | discovery (s) | UDP datagrams to discovery | UDP datagrams / s after | "
           "dds.ev CPU / process / s after | dds.ev wake-ups / process / s | dds.udp wake-ups / process / s | "
           "bare_0 CPU s / s (main, dds.*) | the others' CPU s / s each (main, dds.*) |",
           "|---|---|---|---|---|---|---|---|---|"]

    def split(th: dict) -> str:
        main = th.get("main (Python)", {}).get("cpu_s", 0.0)
        dds = sum(v["cpu_s"] for k, v in th.items() if k.startswith("dds."))
        return f"{main:.4f}, {dds:.4f}"

    for r in rows:
        st = r.get("steady") or {}
        th = st.get("threads_per_s") or {}
        ev, udp = th.get("dds.ev (timers)", {}), th.get("dds.udp (receive)", {})
        out.append(f"| {r['n']}, {r['variant']} | {_fmt(r.get('discovery_from_launch_s'))} | "
                   f"{_fmt(r.get('udp_datagrams_to_discovery'))} | {_fmt(st.get('udp_datagrams_per_s'))} | "
                   f"{_fmt(ev.get('cpu_s'))} | {_fmt(ev.get('wakeups'))} | {_fmt(udp.get('wakeups'))} | "
                   f"{split(st.get('bare_0_threads_per_s') or {})} | {split(st.get('others_threads_per_s') or {})} |")
    return "\n".join(out)


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    measures = [("discovery (s)", COLUMNS[0][1]), ("start-up CPU / UAV (s)", COLUMNS[1][1]),
                ("PSS / UAV (MB)", COLUMNS[4][1]), ("p99 free -> received (ms)", COLUMNS[7][1])]
    scenarios = sorted({r["scenario"] for r in rows})
    fig, axes = plt.subplots(len(scenarios), len(measures), figsize=(4 * len(measures), 3.2 * len(scenarios)),
                             squeeze=False)
    for i, sc in enumerate(scenarios):
        sub = [r for r in rows if r["scenario"] == sc]
        names = ["bare" if r["label"] == "bare" else f"{r['label']}\n{r['spawn']}" for r in sub]
        for j, (title, get) in enumerate(measures):
            ax = axes[i][j]
            vals = [get(r) or 0 for r in sub]
            ax.bar(range(len(sub)), vals, color=["#999" if r["label"] == "bare" else
                                                 ("#1f77b4" if r["spawn"] == "exec" else "#ff7f0e") for r in sub])
            ax.set_xticks(range(len(sub)), names, fontsize=7)
            ax.set_title(f"{sc}: {title}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default="S2,S4")
    ap.add_argument("--transports", default="ros2,zenoh-router", help=f"comma-separated, of {', '.join(MISSIONS)}")
    ap.add_argument("--spawns", default="exec,fork", help=f"comma-separated, of {', '.join(SPAWNS)}")
    ap.add_argument("--planner", default="policy", metavar="SPEC")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-bare", action="store_true", help="skip the bare rclpy processes")
    ap.add_argument("--out", default=str(ROOT / "docs" / "results" / "fork-server"))
    ap.add_argument("--work", default=str(ROOT / "out" / "bench_fast_start"), help="the missions' folders")
    ap.add_argument("--render", metavar="JSON", help="run nothing: write the CSV, PNG and tables of a saved run")
    ap.add_argument("--dds-costs", type=int, metavar="N",
                    help="instead: N bare rclpy processes with and without a liveliness lease and extra endpoints "
                         "(where DDS spends its time); writes dds_costs.json in --out")
    args = ap.parse_args()
    if args.dds_costs:
        rows = run_dds_costs(Path(args.work), args.dds_costs, log=lambda m: print(m, file=sys.stderr, flush=True))
        report = {"machine": machine_line(), "command": " ".join(["scripts/bench_fast_start.py", *sys.argv[1:]]),
                  "runs": rows}
        Path(args.out).mkdir(parents=True, exist_ok=True)
        (Path(args.out) / "dds_costs.json").write_text(json.dumps(report, indent=2) + "\n")
        print(report["machine"])
        print(dds_table(rows))
        return 0
    if args.render:
        report = json.loads(Path(args.render).read_text())
        report["targets"] = targets(report["runs"])
        return write(report, Path(args.out))
    labels = [t for t in args.transports.split(",") if t]
    spawns = [s for s in args.spawns.split(",") if s]
    for option, values, known in (("--transports", labels, MISSIONS), ("--spawns", spawns, SPAWNS)):
        bad = [v for v in values if v not in known]
        if bad:
            ap.error(f"{option} = {bad[0]!r}: expected some of {', '.join(known)}")
    report = run_all(Path(args.work), [s for s in args.scenarios.split(",") if s], labels, spawns, args.planner,
                     seed=args.seed, bare=not args.no_bare, log=lambda m: print(m, file=sys.stderr, flush=True))
    report["machine"] = machine_line()
    report["host"] = {"cpus": os.cpu_count(), "python": sys.version.split()[0], "machine": platform.machine()}
    report["command"] = " ".join(["scripts/bench_fast_start.py", *sys.argv[1:]])
    report["targets"] = targets(report["runs"])
    return write(report, Path(args.out))


def write(report: dict, out: Path) -> int:
    out.mkdir(parents=True, exist_ok=True)
    (out / "fast_start.json").write_text(json.dumps(report, indent=2) + "\n")
    with open(out / "fast_start.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["scenario", "n", "run", *(c for c, _ in COLUMNS)])
        for r in report["runs"]:
            w.writerow([r["scenario"], r["n"], "bare" if r["label"] == "bare" else f"{r['label']}/{r['spawn']}",
                        *(get(r) for _, get in COLUMNS)])
    plot(report["runs"], out / "fast_start.png")
    print(report["machine"])
    print(table(report["runs"]))
    print()
    print(thread_table(report["runs"]))
    print()
    for t in report["targets"]:
        print(f"{t['scenario']}: {t['target']}: {t['value']} -> {'holds' if t['holds'] else 'does not hold'}")
    print(f"\nwrote {out / 'fast_start.json'}, .csv, .png")
    return 0 if all(r.get("mission_complete", True) for r in report["runs"]) else 1


if __name__ == "__main__":
    sys.exit(main())
