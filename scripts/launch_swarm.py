#!/usr/bin/env python3
"""Fly one decentralised mission: a world-simulator process and one process per UAV (ROS 2 or Zenoh).

    .venv/bin/python scripts/launch_swarm.py --scenario S2 --seed 0 --record out/swarm/S2.rrd
    .venv/bin/python scripts/launch_swarm.py inst.json --planner greedy --time-mode free --time-scale 5
    .venv/bin/python scripts/launch_swarm.py --scenario S1 --seed 3 --kill uav_3@5.0 --kill uav_5@9
    .venv/bin/python scripts/launch_swarm.py --scenario S4 --seed 0 --kill-fraction 0.3
    .venv/bin/python scripts/launch_swarm.py --scenario S2 --seed 0 --transport zenoh
    .venv/bin/python scripts/launch_swarm.py --scenario S2 --seed 0 --transport zenoh --zenoh-router
    .venv/bin/python scripts/launch_swarm.py --scenario S2 --seed 0 --transport mixed
    .venv/bin/python scripts/launch_swarm.py --scenario S1 --seed 0 --serve     # then: hetuav task add ...

--transport ros2 (default): DDS stays on loopback (config/fastdds_loopback.xml) on a ROS
domain id of its own. zenoh: the same nodes over Zenoh, peers on tcp/127.0.0.1 with
multicast scouting off (--zenoh-router: through a router the launcher starts;
--zenoh-connect: clients of routers started by hand, docs/ZENOH.md). mixed: the world and
the UAVs not in --ros2-uavs on Zenoh, the others on ROS 2, and a bridge between. Writes
into --output (default out/swarm/<instance>/): instance.json, schedule.json (validated),
metrics.json (metrics, verdict, deployment measurements, the UAVs' decision times
in decision_timing_ms), logs/ (one log per process) and,
with --record, the merged Rerun recording. Prints the metrics table.

Exit status: 0 the mission is complete (every task done, or failed as uncoverable after
failures, and the schedule validates); 1 it is not (timeout, deadlock, open tasks, invalid
schedule); 2 bad input; 3 the deployment failed (discovery, a crashed world simulator,
the wall-clock --timeout); 130 interrupted. With --serve, SIGINT / SIGTERM end the mission
(the results are written as usual; a second signal stops at once). Every process started is stopped and the
Fast DDS shared-memory files are cleaned in every case.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import signal
import sys
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hetuav_ros.cli import format_number, print_metrics, print_table  # noqa: E402
from hetuav_ros.options import add_perturbation_args, perturbation_from_args  # noqa: E402
from hetuav_ros.core.atomic import write_text_atomic  # noqa: E402
from hetuav_ros.core.errors import HetuavError, InputError  # noqa: E402

PROG = "launch_swarm"
DECISION_TIMEOUT_S, SEARCH_DECISION_TIMEOUT_S = 10.0, 300.0
SEARCH_PLANNERS = ("lookahead",)
EXIT_OK, EXIT_INCOMPLETE, EXIT_USAGE, EXIT_DEPLOYMENT, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


class Usage(Exception):
    pass


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    p.add_argument("instance", nargs="?", metavar="INSTANCE", help="instance file (or --scenario)")
    p.add_argument("--scenario", help="generate the instance of this scenario (S1..S4) instead")
    p.add_argument("--seed", type=int, default=0, help="episode seed (and instance seed with --scenario) (default 0)")
    p.add_argument("--instance-seed", type=int, help="seed of the generated instance (default: --seed)")
    p.add_argument("--planner", default="auto", metavar="SPEC",
                   help="online planner spec of every UAV, NAME[:KEY=VALUE,...] (policy, greedy, "
                        "policy:strategy=sample,n_samples=5, ...), or auto = policy when a shipped policy "
                        "exists, else greedy (default auto)")
    p.add_argument("--time-mode", choices=("lockstep", "free"),
                   help="lockstep: deterministic, reproduces 'hetuav simulate'; free: paced by wall time "
                        "(default lockstep; free with --serve)")
    p.add_argument("--time-scale", type=float, default=10.0, metavar="X",
                   help="free mode: simulation time units per wall second (default 10)")
    p.add_argument("--no-cct", action="store_true", help="switch the Cascaded Commitment Timeout off")
    add_perturbation_args(p)
    p.add_argument("--kill", action="append", default=[], metavar="UAV@T",
                   help="SIGKILL that UAV's process at simulation time T, e.g. uav_3@5.0 (repeatable)")
    p.add_argument("--kill-fraction", type=float, default=0.0, metavar="F",
                   help="also SIGKILL round(F*n) random UAVs, at times uniform in --kill-window")
    p.add_argument("--kill-window", default="2:15", metavar="A:B",
                   help="simulation-time window of the --kill-fraction kills (default 2:15)")
    p.add_argument("--kill-seed", type=int, help="seed of the random kills (default: --seed)")
    p.add_argument("--record", metavar="RRD", help="write the mission's Rerun recording here (one file)")
    p.add_argument("-o", "--output", metavar="DIR",
                   help="output folder (default out/swarm/<instance name>); the files written there and --record "
                        "are checked first: one that is the INSTANCE or an existing FIFO, device or socket is "
                        "refused; a symlink is followed (docs/SECURITY.md)")
    p.add_argument("--domain-id", type=int, help="ROS domain id (default: a free-looking one in 101..199)")
    p.add_argument("--transport", choices=("ros2", "zenoh", "mixed"), default="ros2",
                   help="ros2: every node on ROS 2 / DDS; zenoh: every node on Zenoh; mixed: the world and the "
                        "UAVs not in --ros2-uavs on Zenoh, those on ROS 2, with a bridge (default ros2)")
    p.add_argument("--dds-discovery", choices=("simple", "server"), default="simple",
                   help="DDS discovery: simple = every participant meets every other (default); server = a Fast "
                        "DDS discovery server for this mission on 127.0.0.1, every node its client (experimental: "
                        "faster at 50 UAVs, but one UAV was sometimes never discovered; docs/ROS.md)")
    p.add_argument("--spawn", choices=("exec", "fork"), default="fork",
                   help="how UAV processes start: fork = forked from the mission's fork server, which has "
                        "numpy, rclpy and the planners imported already, each UAV still its own process and "
                        "DDS participant (default); exec = python -m each (docs/ROS.md, Fast start)")
    p.add_argument("--zenoh-router", action="store_true",
                   help="start a Zenoh router (on tcp/127.0.0.1) and run every Zenoh node as its client")
    p.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                   help="run every Zenoh node as a client of the router at ENDPOINT, e.g. tcp/10.0.0.1:7447 "
                        "(started by hand; repeatable)")
    p.add_argument("--ros2-uavs", metavar="IDS",
                   help="--transport mixed: comma-separated ids of the UAVs on ROS 2 (default: the even ones)")
    p.add_argument("--serve", action="store_true",
                   help="keep the swarm up after every task is done (the UAVs wait at their bases for tasks "
                        "requested at run time: hetuav task add) until SIGINT / SIGTERM, then write the results; "
                        "writes the endpoint file the tools find it by (docs/SERVE.md); no mission time limit")
    p.add_argument("--endpoint", metavar="FILE",
                   help="--serve: where the endpoint file goes (default $HETUAV_ENDPOINT, else "
                        "$XDG_RUNTIME_DIR/hetuav/endpoint.json, else ~/.cache/hetuav/endpoint.json)")
    p.add_argument("--timeout", type=float,
                   help="wall-clock limit of the whole run, s (default 900; none with --serve)")
    p.add_argument("--discovery-timeout", type=float, default=120.0, help="seconds to wait for every node")
    p.add_argument("--decision-timeout", type=float, metavar="S",
                   help="seconds the world waits for a UAV's answer before it fails the UAV as unresponsive "
                        f"(default {DECISION_TIMEOUT_S:g}, {SEARCH_DECISION_TIMEOUT_S:g} with a search planner "
                        "(lookahead), whose decisions take seconds on a loaded machine; a killed UAV is noticed by "
                        "its liveliness, not by this)")
    p.add_argument("--death-grace", type=float, metavar="S",
                   help="seconds a UAV's lost liveliness must last before it is failed (default 0.45 with DDS, "
                        "on top of its 0.5 s lease, which a starved process can miss: raise it on an overloaded "
                        "machine; "
                        "0 with --transport zenoh, whose tokens go only when a process's links close)")
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    p.add_argument("--json", action="store_true", help="print metrics.json instead of the tables")
    return p


def choose_planner(args) -> str:
    """The canonical planner spec every UAV node gets as its ``planner`` parameter."""
    from hetuav_ros.planners import format_spec, planner_from_spec

    spec = args.planner
    if spec == "auto":
        try:
            planner_from_spec("policy")
            spec = "policy"
        except (InputError, ImportError) as e:
            print(f"[{PROG}] no usable policy ({e}); flying the greedy planner", file=sys.stderr)
            spec = "greedy"
    planner = planner_from_spec(spec)  # fails here, with one line, rather than in 50 processes
    if planner.kind != "online":
        raise Usage(f"--planner {spec}: an offline planner cannot fly a decentralised swarm (use policy or greedy)")
    return format_spec(spec)


def decision_timeout(args, planner: str) -> float:
    """--decision-timeout, or its default for ``planner`` (a canonical spec)."""
    from hetuav_ros.planners.spec import parse_spec

    if args.decision_timeout is None:
        spec, names = parse_spec(planner), []
        while spec is not None:
            names.append(spec.name)
            spec = spec.inner
        return SEARCH_DECISION_TIMEOUT_S if any(n in SEARCH_PLANNERS for n in names) else DECISION_TIMEOUT_S
    from hetuav_ros.ros.launch import check_options

    check_options(decision_timeout=args.decision_timeout)
    return args.decision_timeout


def kill_plan(args, n: int):
    import numpy as np

    from hetuav_ros.ros.launch import Kill

    kills = [Kill.parse(k, n) for k in args.kill]
    if not 0 <= args.kill_fraction <= 1:
        raise Usage(f"--kill-fraction = {args.kill_fraction}: expected a number in [0, 1]")
    if args.kill_fraction > 0:
        try:
            a, b = (float(x) for x in args.kill_window.split(":"))
            assert 0 <= a <= b
        except (ValueError, AssertionError):
            raise Usage(f"--kill-window = {args.kill_window!r}: expected A:B with 0 <= A <= B") from None
        kill_seed = args.seed if args.kill_seed is None else args.kill_seed
        rng = np.random.default_rng(np.random.SeedSequence([kill_seed, 5]))
        taken = {k.uav for k in kills}
        free = [u for u in range(n) if u not in taken]
        count = min(len(free), int(round(args.kill_fraction * n)))
        for u in rng.choice(free, size=count, replace=False):
            kills.append(Kill(int(u), float(rng.uniform(a, b))))
    if len({k.uav for k in kills}) != len(kills):
        raise Usage("--kill names a UAV twice")
    return sorted(kills, key=lambda k: k.t)


def ros2_uav_ids(args, n: int) -> list[int] | None:
    if args.transport == "ros2" and (args.zenoh_router or args.zenoh_connect):
        raise Usage("--zenoh-router / --zenoh-connect need --transport zenoh or mixed")
    if args.zenoh_router and args.zenoh_connect:
        raise Usage("give --zenoh-router (a router started here) or --zenoh-connect (routers elsewhere), not both")
    if args.ros2_uavs is None:
        return None
    if args.transport != "mixed":
        raise Usage("--ros2-uavs needs --transport mixed")
    try:
        ids = sorted({int(x) for x in args.ros2_uavs.split(",") if x.strip()})
    except ValueError:
        raise Usage(f"--ros2-uavs = {args.ros2_uavs!r}: expected comma-separated UAV ids, e.g. 0,2,4") from None
    if any(not 0 <= u < n for u in ids):
        raise Usage(f"--ros2-uavs = {args.ros2_uavs!r}: UAV ids are 0..{n - 1}")
    return ids


def check_outputs(args, out: Path, n: int, record: Path | None) -> bool:
    """Before anything is written or started: refuse a file the mission writes in ``out``
    (``launch.output_files``) or ``--record`` that is an existing FIFO, device, socket or
    folder, or is the INSTANCE (``core.atomic.check_output``); ``--record`` must not be one
    of the folder's files either. The INSTANCE may be the folder's own ``instance.json``
    (a mission flown again in its folder): it is then kept as it is, not rewritten.
    Returns whether ``instance.json`` is to be written."""
    from hetuav_ros.core.atomic import check_output
    from hetuav_ros.ros.launch import output_files

    inputs = [args.instance] if args.instance else []
    files = output_files(out, n)
    copy = True
    for path in files:
        if path.name == "instance.json" and inputs and path.exists() and Path(inputs[0]).exists() \
                and path.samefile(inputs[0]):
            copy = False  # the input is already the mission's copy
            continue
        check_output(path, "-o", inputs)
    if record is not None:
        check_output(record, "--record", inputs)
        if record in {p.resolve() for p in files}:
            raise Usage(f"--record = {str(record)!r}: is a file the mission writes in {str(out)!r}")
    return copy


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from hetuav_ros.core.config import SimConfig
    from hetuav_ros.core.generator import generate_scenario
    from hetuav_ros.core.instance_io import load_instance, save_instance
    from hetuav_ros.ros.launch import Swarm, check_options

    if (args.instance is None) == (args.scenario is None):
        raise Usage("give an INSTANCE file or --scenario (e.g. --scenario S2 --seed 0), not both")
    if args.endpoint and not args.serve:
        raise Usage("--endpoint goes with --serve")
    if args.time_mode is None:
        args.time_mode = "free" if args.serve else "lockstep"
    if args.timeout is None and not args.serve:
        args.timeout = 900.0
    if args.timeout is not None:
        check_options(timeout=args.timeout)
    check_options(discovery_timeout=args.discovery_timeout, death_grace=args.death_grace,
                  time_scale=args.time_scale, domain_id=args.domain_id, seed=args.seed,
                  instance_seed=args.instance_seed, kill_seed=args.kill_seed)
    instance = load_instance(args.instance) if args.instance else generate_scenario(
        args.scenario, args.seed if args.instance_seed is None else args.instance_seed)
    pert = perturbation_from_args(args)
    sim = {} if not args.no_cct else {"cct": False}
    SimConfig(**sim)
    planner = choose_planner(args)
    answer_timeout = decision_timeout(args, planner)
    kills = kill_plan(args, instance.n)
    ros2_uavs = ros2_uav_ids(args, instance.n)
    if args.transport != "ros2" and importlib.util.find_spec("zenoh") is None:
        raise Usage(f"--transport {args.transport} needs eclipse-zenoh: bash scripts/setup_env.sh zenoh")
    record = Path(args.record).resolve() if args.record else None
    if record is not None:
        from hetuav_ros.viz.recording import _rerun

        _rerun()  # rerun-sdk installed? (one clear line now, not 50 failing processes)
    name = instance.name or (f"{args.scenario}-{args.seed:03d}" if args.scenario else Path(args.instance).stem)
    out = Path(args.output) if args.output else ROOT / "out" / "swarm" / name
    copy = check_outputs(args, out, instance.n, record)
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("schedule.json", "metrics.json"):
        (out / stale).unlink(missing_ok=True)
    if copy:
        save_instance(instance, out / "instance.json")
    run_id = uuid.uuid4().hex[:12]
    recording_id = str(uuid.uuid4()) if record else ""
    print(f"[{PROG}] {name}: {instance.n} UAV processes + world_sim over {args.transport}, planner {planner}, "
          f"{args.time_mode}"
          + (f" x{args.time_scale:g}" if args.time_mode == "free" else "")
          + (f", kills: {', '.join(f'uav_{k.uav}@{k.t:g}' for k in kills)}" if kills else ""), file=sys.stderr)

    serving: list = []  # the swarm, once it serves: SIGINT / SIGTERM ask it to finish instead

    def on_term(signum, frame):
        if serving and not serving[1:]:
            serving.append(signum)  # a second signal stops at once
            print(f"\n[{PROG}] {signal.Signals(signum).name}: ending the served mission (again to stop at once)",
                  file=sys.stderr)
            serving[0].request_stop()
            return
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGHUP, on_term)
    if args.serve:
        signal.signal(signal.SIGINT, on_term)
    with Swarm(out, out / "instance.json", instance.n, run_id=run_id, seed=args.seed, planner=planner,
               sim_config=sim, perturbation=pert.to_dict(), time_mode=args.time_mode,
               time_scale=args.time_scale, kills=kills, record=str(record) if record else None,
               recording_id=recording_id, domain_id=args.domain_id, log_level=args.log_level,
               discovery_timeout=args.discovery_timeout, decision_timeout=answer_timeout,
               death_grace=args.death_grace, transport=args.transport,
               zenoh_router=args.zenoh_router, zenoh_connect=args.zenoh_connect, ros2_uavs=ros2_uavs,
               dds_discovery=args.dds_discovery, spawn=args.spawn, serve=args.serve,
               endpoint=args.endpoint) as swarm:
        swarm.start()
        if args.serve:
            serving.append(swarm)
            print(f"[{PROG}] serving run {run_id}: endpoint {swarm.endpoint_written}; "
                  f"hetuav task add --position X,Y --requirement ... --duration D; Ctrl-C ends it", file=sys.stderr)
        try:
            result = swarm.wait(args.timeout)
        except TimeoutError as e:
            print(f"{PROG}: error: {e}; logs in {out / 'logs'}", file=sys.stderr)
            return EXIT_DEPLOYMENT
    summary = result.summary
    if summary is None or result.exit_code not in (0, 1):
        why = (summary or {}).get("error") or f"world_sim exited {result.exit_code} without results"
        print(f"{PROG}: error: {why}; see {out / 'logs/world_sim.log'}", file=sys.stderr)
        return EXIT_DEPLOYMENT
    summary["kills"] = result.kills
    summary["processes"] = {"started_s": round(result.started_s, 3), "spawn": swarm.spawn, "uav_exit_codes": {
        f"uav_{u}": c for u, c in result.uav_exit_codes.items()},
        "plan_cpu_s": None if swarm.plan_cpu_s is None else round(swarm.plan_cpu_s, 3)}
    summary["transport"] = {"kind": args.transport, "dds_discovery": swarm.discovery_server or "simple",
                            "zenoh_router": args.zenoh_router,
                            "zenoh_connect": args.zenoh_connect,
                            "ros2_uavs": sorted(swarm.ros2_uavs) if args.transport == "mixed" else None}
    if record is not None:
        from hetuav_ros.viz.recording import merge_recordings, verify_recording

        parts = [p for p in (Path(swarm.part(r)) for r in ["world", *(f"uav_{u}" for u in range(instance.n))])
                 if p.is_file()]
        merge_recordings(parts, record)
        info = verify_recording(record)
        summary["recording"] = {"path": str(record), "size_bytes": info.get("size_bytes"),
                                "events_by_kind": info.get("events_by_kind")}
    write_text_atomic(out / "metrics.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    if args.json:
        print(json.dumps(summary, allow_nan=False))
    else:
        print_report(summary, out, record)
    return EXIT_OK if summary["mission_complete"] else EXIT_INCOMPLETE


def print_report(summary: dict, out: Path, record: Path | None) -> None:
    print_metrics(summary["metrics"])
    dep = summary["deployment"]
    lat = dep["latency_free_to_received_ms"]
    timing = summary.get("decision_timing_ms") or {}

    def med_p95_max(x: dict | None) -> str:
        return "-" if not x else " / ".join(format_number(x[k]) for k in ("median", "p95", "max")) + " ms"

    plan_s = summary["processes"].get("plan_cpu_s")
    rows = [] if plan_s is None else [["the common plan, made before the nodes (CPU)", f"{format_number(plan_s)} s"]]
    rows += [["discovery (all UAVs, full mesh)", f"{format_number(dep['discovery_s'])} s"],
             ["mission wall time", f"{format_number(dep['wall_s'])} s"],
             ["decisions (refused and retaken)", f"{dep['decisions']} ({dep['rejected_decisions']})"],
             ["free -> world received, median / p99", f"{format_number(lat['median'])} / {format_number(lat['p99'])} ms"],
             ["  the same after t = 0", f"{format_number(lat['after_start']['median'])} / {format_number(lat['after_start']['p99'])} ms"],
             [f"decision in the UAV, wall, median / p95 / max ({timing.get('decisions', 0)})",
              med_p95_max(timing.get("wall"))],
             ["  the same, CPU", med_p95_max(timing.get("cpu"))],
             ["CCT deadlines agreeing / differing", f"{dep['cct']['agree']} / {dep['cct']['mismatch']}"],
             ["messages dropped", str(summary["messages"]["rejected_total"])]]
    for k in summary.get("kills", []):
        noticed = dep["failures_noticed"].get(f"uav_{k['uav']}")
        delay = f"noticed after {noticed['wall'] - k['wall']:.2f} s, failed at t={noticed['t']:.3f}" if noticed else \
            "not noticed (mission over)"
        rows.append([f"killed uav_{k['uav']} at t={k['t']:.3f}", delay])
    print_table("deployment", ["what", "value"], rows)
    tasks = summary["tasks"]
    verdict = "COMPLETE" if summary["mission_complete"] else "INCOMPLETE"
    print(f"mission {verdict}: {summary['outcome']}, {tasks['done']} tasks done, {tasks['uncoverable']} uncoverable, "
          f"{tasks['open']} open; schedule {'valid' if summary['schedule_valid'] else 'INVALID'}")
    print(f"wrote {out / 'schedule.json'}\nwrote {out / 'metrics.json'}")
    if record is not None:
        print(f"wrote {record}")


if __name__ == "__main__":
    try:
        sys.exit(main())
    except (Usage, InputError) as e:
        sys.stderr.write(f"{PROG}: error: {e}\n")
        sys.exit(EXIT_USAGE)
    except HetuavError as e:
        sys.stderr.write(f"{PROG}: error: {e}\n")
        sys.exit(EXIT_DEPLOYMENT)
    except KeyboardInterrupt:
        sys.stderr.write(f"{PROG}: interrupted; every process stopped\n")
        sys.exit(EXIT_INTERRUPTED)
