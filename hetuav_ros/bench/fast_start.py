"""Fast start: exec'd UAV processes against the fork server against bare rclpy processes, in one run.

For each scenario (S2: 15 UAVs, S4: 50) it runs, on the same machine one after the other:

- ``bare``: N exec'd Python processes that only import rclpy, create one lean node (no
  parameter services, no rosout) with one publisher and one subscription on one topic,
  and say when they have heard every other (the floor of a DDS start-up: one participant,
  no numpy, no planner);
- the mission (lockstep, the given planner, one world + N UAV processes, ``launch.Swarm``)
  over each transport (``ros2``: Fast DDS simple discovery; ``zenoh-router``: Zenoh
  clients of a router), with each launcher mode (``exec``, ``fork``), alternating.

Measured per run: start-up CPU per UAV process (user + system seconds from
``/proc/PID/stat`` at full discovery: imports, init, participant, discovery traffic; for
``fork`` the fork server's own CPU is reported beside it, once per mission), time to full
discovery (launcher start -> the world's ``running``; bare: first start -> the last
process heard every other), peak RSS and PSS per UAV process (``/proc/PID/smaps_rollup``
every 0.5 s; the fork server's PSS beside it), the world's "free -> world received"
latency (p50 / p99, from metrics.json), and where each UAV's CPU goes by thread (Fast
DDS names its threads: ``dds.udp.*`` / ``dds.shm.*`` receive (and evaluate content
filters), ``dds.ev.*`` timers (announcements, heartbeats, liveliness), the main thread
Python (imports, executor, agent)); with voluntary context switches (wake-ups) per
thread class.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any

TICK = os.sysconf("SC_CLK_TCK")
MISSIONS = {
    "ros2": {"transport": "ros2"},
    "zenoh-router": {"transport": "zenoh", "zenoh_router": True},
    "zenoh": {"transport": "zenoh"},
}
SPAWNS = ("exec", "fork")


# ---------------------------------------------------------------- /proc readers
def cpu_s(pid: int, tid: int | None = None) -> float | None:
    """User + system CPU seconds of a process (or one of its threads); None when it is gone."""
    path = f"/proc/{pid}/stat" if tid is None else f"/proc/{pid}/task/{tid}/stat"
    try:
        fields = Path(path).read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICK  # utime, stime (stat fields 14, 15)


def memory_kb(pid: int) -> tuple[int, int] | None:
    """(RSS, PSS) of a process in kB, None when it is gone."""
    rss = pss = 0
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Rss:"):
                rss = int(line.split()[1])
            elif line.startswith("Pss:"):
                pss = int(line.split()[1])
    except OSError:
        return None
    return rss, pss


def run_sampled(swarm, sample, timeout: float, period: float = 0.5):
    """``swarm.start()``, then ``swarm.wait(timeout)`` while ``sample()`` runs every ``period``
    seconds on a thread of its own (stopped and joined however the wait ends)."""
    stop = threading.Event()

    def loop() -> None:
        while not stop.is_set():
            sample()
            stop.wait(period)

    swarm.start()
    sampler = threading.Thread(target=loop, daemon=True)
    sampler.start()
    try:
        return swarm.wait(timeout)
    finally:
        stop.set()
        sampler.join()


def udp_datagrams() -> int | None:
    """Datagrams received over UDP by this machine (network namespace) so far (``/proc/net/snmp``)."""
    try:
        rows = [line.split() for line in Path("/proc/net/snmp").read_text().splitlines() if line.startswith("Udp:")]
        return int(rows[1][rows[0].index("InDatagrams")])
    except (OSError, ValueError, IndexError):
        return None


def thread_class(pid: int, tid: int, comm: str) -> str:
    if tid == pid:
        return "main (Python)"
    for prefix, label in (("dds.udp", "dds.udp (receive)"), ("dds.shm", "dds.shm (receive)"),
                          ("dds.ev", "dds.ev (timers)"), ("dds.asyn", "dds.asyn (send)"), ("dds.", "dds.other")):
        if comm.startswith(prefix):
            return label
    if comm.startswith(("rx-", "tx-", "net-", "acc-", "app-", "tokio")):
        return "zenoh runtime"
    return "other"


def threads(pid: int) -> dict[str, list[float]]:
    """Thread class -> [CPU s, voluntary context switches], summed over the process's threads."""
    out: dict[str, list[float]] = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for t in tids:
        try:
            comm = Path(f"/proc/{pid}/task/{t}/comm").read_text().strip()
            status = Path(f"/proc/{pid}/task/{t}/status").read_text()
        except OSError:
            continue
        c = cpu_s(pid, int(t)) or 0.0
        vol = next((int(line.split()[1]) for line in status.splitlines()
                    if line.startswith("voluntary_ctxt_switches")), 0)
        acc = out.setdefault(thread_class(pid, int(t), comm), [0.0, 0])
        acc[0] += c
        acc[1] += vol
    return out


def _stats(values: list[float], digits: int = 2) -> dict[str, float] | None:
    if not values:
        return None
    v = sorted(values)
    return {"median": round(v[len(v) // 2], digits), "max": round(v[-1], digits), "mean": round(sum(v) / len(v), digits)}


def _sum_threads(per_uav: list[dict[str, list[float]]]) -> dict[str, dict[str, float]]:
    """Per thread class: mean CPU s and mean voluntary context switches per UAV process."""
    out: dict[str, dict[str, float]] = {}
    n = max(1, len(per_uav))
    for d in per_uav:
        for k, (c, v) in d.items():
            acc = out.setdefault(k, {"cpu_s": 0.0, "wakeups": 0.0})
            acc["cpu_s"] += c / n
            acc["wakeups"] += v / n
    return {k: {"cpu_s": round(v["cpu_s"], 3), "wakeups": round(v["wakeups"])} for k, v in sorted(out.items())}


# ---------------------------------------------------------------- a mission
def run_mission(out: Path, scenario: str, seed: int, label: str, spawn: str, planner: str,
                time_mode: str = "lockstep") -> dict[str, Any]:
    """One mission over ``label`` (``MISSIONS``) with launcher mode ``spawn``, measured."""
    from ..core.generator import generate_scenario
    from ..core.instance_io import save_instance
    from ..ros.launch import FORK_SERVER, Swarm

    inst = generate_scenario(scenario, seed)
    out.mkdir(parents=True, exist_ok=True)
    save_instance(inst, out / "instance.json")
    peaks: dict[int, list[int]] = {}
    server_peak = [0, 0]
    at_discovery: dict[int, float] = {}
    threads_at_discovery: list[dict] = []
    last_cpu: dict[int, float] = {}
    last_threads: dict[int, dict] = {}
    server_cpu: dict[str, float] = {}
    world_threads: dict[str, list[float]] = {}
    t_running: list[float] = []
    t0 = time.monotonic()
    load_before = os.getloadavg()[0]
    udp0 = udp_datagrams()
    udp_at_discovery: list[int | None] = []
    with Swarm(out, out / "instance.json", inst.n, run_id=uuid.uuid4().hex[:12], seed=seed, planner=planner,
               time_mode=time_mode, log_level="warning", discovery_timeout=300, spawn=spawn,
               **MISSIONS[label]) as swarm:
        def sample() -> None:
            running = swarm.latest_status().get("phase") in ("running", "done")
            for u, p in list(swarm.uavs.items()):
                c = cpu_s(p.pid)
                if c is not None:
                    last_cpu[u] = c
                    last_threads[u] = threads(p.pid)
                m = memory_kb(p.pid)
                if m is not None:
                    old = peaks.get(u, [0, 0])
                    peaks[u] = [max(old[0], m[0]), max(old[1], m[1])]
            if swarm.world is not None and swarm.world.poll() is None:
                world_threads.update(threads(swarm.world.pid))
            server = swarm.helpers.get(FORK_SERVER)
            if server is not None:
                c, m = cpu_s(server.pid), memory_kb(server.pid)
                if c is not None:
                    server_cpu.setdefault("at_ready", c)
                    server_cpu["last"] = c
                if m is not None:
                    server_peak[:] = [max(server_peak[0], m[0]), max(server_peak[1], m[1])]
            if running and not t_running:
                t_running.append(time.monotonic())
                at_discovery.update(last_cpu)
                threads_at_discovery.extend(last_threads.values())
                if "last" in server_cpu:
                    server_cpu["at_discovery"] = server_cpu["last"]
                udp_at_discovery.append(udp_datagrams())

        result = run_sampled(swarm, sample, 1800)
    s = result.summary or {}
    dep = s.get("deployment", {})
    mb = 1024.0
    return {
        "scenario": scenario, "seed": seed, "n": inst.n, "label": label, "spawn": spawn, "planner": planner,
        "time_mode": time_mode, "exit_code": result.exit_code, "mission_complete": s.get("mission_complete"),
        "makespan": s.get("metrics", {}).get("makespan"),
        "start_processes_s": round(result.started_s, 2),
        "discovery_from_launch_s": round(t_running[0] - t0, 2) if t_running else None,
        "discovery_world_s": dep.get("discovery_s"), "mission_wall_s": dep.get("wall_s"),
        "startup_cpu_per_uav_s": _stats(list(at_discovery.values())),
        "cpu_per_uav_at_end_s": _stats(list(last_cpu.values())),
        "fork_server_cpu_s": {k: round(v, 2) for k, v in server_cpu.items()} or None,
        "uav_rss_mb": _stats([v[0] / mb for v in peaks.values()], 1),
        "uav_pss_mb": _stats([v[1] / mb for v in peaks.values()], 1),
        "fork_server_rss_pss_mb": ([round(server_peak[0] / mb, 1), round(server_peak[1] / mb, 1)]
                                   if server_peak[0] else None),
        "udp_datagrams_to_discovery": (udp_at_discovery[0] - udp0 if udp_at_discovery and udp0 is not None
                                       and udp_at_discovery[0] is not None else None),
        "threads_at_discovery": _sum_threads(threads_at_discovery),
        "threads_at_end": _sum_threads(list(last_threads.values())),
        "world_threads_at_end": _sum_threads([world_threads]),
        "latency_free_to_received_ms": dep.get("latency_free_to_received_ms"),
        "not_discovered": dep.get("not_discovered"), "failures_noticed": dep.get("failures_noticed"),
        "uav_exit_codes": {str(u): c for u, c in result.uav_exit_codes.items()},
        "load_average_1min": {"before": round(load_before, 1), "after": round(os.getloadavg()[0], 1)},
    }


# ---------------------------------------------------------------- bare rclpy processes
BARE_TOPIC = "/hetuav_bare/hello"


def bare_main(n: int, name: str, alive_lease: float = 0.0, extra_endpoints: int = 0, world: str = "") -> int:
    """One bare process: a lean rclpy node with one publisher and one subscription; prints
    ``UP <cpu s>`` once the node exists and ``MET <cpu s>`` once it heard all ``n``.
    ``alive_lease`` > 0: also a publisher with liveliness AUTOMATIC and that lease (what every
    agent declares, ``transport/ros2.py``); ``extra_endpoints``: that many more publishers, each
    on a topic of its own (more endpoints for discovery to exchange). ``world``: ``filter`` or
    ``python``: ``bare_0`` also publishes 50 world states a second, each addressed to one other
    process (the world's pattern, ``messages.world_filter``), and every other process takes
    them in through a DDS content filter on its own id, or unfiltered with the same test in
    Python (what the transport falls back to)."""
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import LivelinessPolicy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    def cpu() -> float:
        t = os.times()
        return t.user + t.system

    rclpy.init()
    node = rclpy.create_node(name, start_parameter_services=False, enable_rosout=False)
    print(f"UP {cpu():.3f}", flush=True)
    qos = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    heard: set[str] = set()
    met = [False]

    def on_hello(msg) -> None:
        if msg.data not in heard:
            heard.add(msg.data)
            print(f"HEARD {len(heard)}", flush=True)
        if not met[0] and len(heard) >= n:
            met[0] = True
            print(f"MET {cpu():.3f}", flush=True)

    node.create_subscription(String, BARE_TOPIC, on_hello, qos)
    pub = node.create_publisher(String, BARE_TOPIC, qos)
    node.create_timer(0.2, lambda: pub.publish(String(data=name)))
    if alive_lease > 0:
        alive = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                           liveliness=LivelinessPolicy.AUTOMATIC,
                           liveliness_lease_duration=Duration(seconds=alive_lease))
        node.create_publisher(String, f"/hetuav_bare/alive/{name}", alive)
    for k in range(extra_endpoints):
        node.create_publisher(String, f"/hetuav_bare/extra_{k}", qos)
    me = int(name.rsplit("_", 1)[1])
    got = [0]
    if world and me == 0:
        from ..ros.messages import WORLD_SCHEMA

        world_pub = node.create_publisher(String, "/hetuav_bare/world", qos)
        sent = [0]

        def send() -> None:
            sent[0] += 1
            to = 1 + sent[0] % max(1, n - 1)
            world_pub.publish(String(data='{"schema":"' + WORLD_SCHEMA + '","to":"|' + str(to) + '|","t":0,'
                                     + '"pad":"' + "x" * 300 + '"}'))

        node.create_timer(0.02, send)
    elif world:
        import re

        from rclpy.subscription import ContentFilterOptions

        from ..ros.messages import Codec

        pattern = Codec.world_filter(me)
        if world == "filter":
            options = ContentFilterOptions(filter_expression="data MATCH %0", expression_parameters=[f"'{pattern}'"])
            node.create_subscription(String, "/hetuav_bare/world", lambda m: got.__setitem__(0, got[0] + 1), qos,
                                     content_filter_options=options)
        else:
            rx = re.compile(pattern)
            node.create_subscription(String, "/hetuav_bare/world",
                                     lambda m: rx.fullmatch(m.data) and got.__setitem__(0, got[0] + 1), qos)
    executor = EventsExecutor()
    executor.add_node(node)
    stop = [False]
    signal.signal(signal.SIGTERM, lambda *a: stop.__setitem__(0, True))
    try:
        while not stop[0]:
            executor.spin_once(timeout_sec=0.1)
    finally:
        print(f"GOT {got[0]}", flush=True)  # world states taken in (``world``)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def run_bare(out: Path, n: int, timeout: float = 120.0, alive_lease: float = 0.0, extra_endpoints: int = 0,
             steady_s: float = 0.0, world: str = "") -> dict[str, Any]:
    """``n`` bare processes (``bare_main``), exec'd at once on a fresh domain (loopback profile),
    measured; ``steady_s`` > 0: also the UDP datagrams per second over that long after discovery."""
    from ..transport.dds import clean_shm, dds_environment, pick_domain_id

    out.mkdir(parents=True, exist_ok=True)
    env = dds_environment(pick_domain_id(), log_dir=out / "ros")
    procs, files = [], []
    t0 = time.monotonic()
    udp0 = udp_datagrams()
    try:
        for i in range(n):
            f = open(out / f"bare_{i}.log", "w+")
            files.append(f)
            procs.append(subprocess.Popen([sys.executable, "-m", "hetuav_ros.bench.fast_start", "bare", str(n),
                                           f"bare_{i}", str(alive_lease), str(extra_endpoints), world or "-"],
                                          stdout=f, stderr=subprocess.STDOUT,
                                          stdin=subprocess.DEVNULL, env=env, start_new_session=True))
        up: dict[int, float] = {}
        met: dict[int, float] = {}
        t_met: dict[int, float] = {}
        heard: dict[int, int] = {}
        crashed: dict[int, int] = {}
        peaks: dict[int, list[int]] = {}
        while len(met) < n and time.monotonic() - t0 < timeout:
            for i, p in enumerate(procs):
                m = memory_kb(p.pid)
                if m is not None:
                    old = peaks.get(i, [0, 0])
                    peaks[i] = [max(old[0], m[0]), max(old[1], m[1])]
                if i in met:
                    continue
                text = (out / f"bare_{i}.log").read_text()
                for line in text.splitlines():
                    if line.startswith("UP "):
                        up[i] = float(line.split()[1])
                    elif line.startswith("HEARD "):
                        heard[i] = int(line.split()[1])
                    elif line.startswith("MET "):
                        met[i] = float(line.split()[1])
                        t_met[i] = time.monotonic() - t0
                if p.poll() is not None and i not in met:
                    crashed[i] = p.returncode  # e.g. -11: Fast DDS died under the load; the rest cannot meet
            if crashed:
                break
            select.select([], [], [], 0.25)
        udp_met = udp_datagrams()
        threads_met = _sum_threads([threads(p.pid) for p in procs])
        steady = None
        if steady_s > 0 and len(met) == n:
            a, ta = udp_datagrams(), time.monotonic()
            before = [threads(p.pid) for p in procs]
            time.sleep(steady_s)
            b, tb = udp_datagrams(), time.monotonic()
            after = [threads(p.pid) for p in procs]
            delta = [{k: [v[0] - x.get(k, [0, 0])[0], v[1] - x.get(k, [0, 0])[1]] for k, v in y.items()}
                     for x, y in zip(before, after)]

            def per_s(d: list[dict]) -> dict[str, dict[str, float]]:
                return {k: {"cpu_s": round(v["cpu_s"] / (tb - ta), 4), "wakeups": round(v["wakeups"] / (tb - ta))}
                        for k, v in _sum_threads(d).items()}

            steady = {"udp_datagrams_per_s": round((b - a) / (tb - ta)) if a is not None else None,
                      "threads_per_s": per_s(delta), "bare_0_threads_per_s": per_s(delta[:1]),
                      "others_threads_per_s": per_s(delta[1:])}
        mb = 1024.0
        return {"n": n, "label": "bare", "spawn": "exec", "met": len(met),
                "crashed": {f"bare_{i}": c for i, c in crashed.items()} or None,
                "alive_lease_s": alive_lease, "extra_endpoints": extra_endpoints, "world": world or None,
                "steady": steady,
                "heard_least": min(heard.values(), default=0),
                "udp_datagrams_to_discovery": None if udp0 is None else udp_met - udp0,
                "discovery_of_those_that_met_s": round(max(t_met.values()), 2) if met else None,
                "start_processes_s": None,
                "discovery_from_launch_s": round(max(t_met.values()), 2) if len(met) == n else None,
                "node_up_cpu_per_process_s": _stats(list(up.values())),
                "startup_cpu_per_uav_s": _stats(list(met.values())),
                "uav_rss_mb": _stats([v[0] / mb for v in peaks.values()], 1),
                "uav_pss_mb": _stats([v[1] / mb for v in peaks.values()], 1),
                "threads_at_discovery": threads_met}
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for f in files:
            f.close()
        clean_shm()


# ---------------------------------------------------------------- one run
def run_all(out: Path, scenarios: list[str], labels: list[str], spawns: list[str], planner: str, seed: int = 0,
            bare: bool = True, log=print) -> dict[str, Any]:
    """Every configuration, one after the other on this machine: per scenario bare first, then
    per transport the launcher modes in turn."""
    from ..core.generator import generate_scenario

    rows = []
    t0 = time.monotonic()
    for scenario in scenarios:
        n = generate_scenario(scenario, seed).n
        if bare:
            log(f"[fast_start] {scenario}: {n} bare rclpy processes ...")
            row = run_bare(out / f"{scenario}-bare", n)
            row["scenario"] = scenario
            rows.append(row)
            log(json.dumps(row))
        for label in labels:
            for spawn in spawns:
                log(f"[fast_start] {scenario} over {label}, spawn {spawn} ...")
                row = run_mission(out / f"{scenario}-{label}-{spawn}", scenario, seed, label, spawn, planner)
                rows.append(row)
                log(json.dumps(row))
    return {"wall_s": round(time.monotonic() - t0, 1), "runs": rows}


DDS_VARIANTS = (("plain", 0.0, 0, ""), ("+ liveliness lease 0.5 s", 0.5, 0, ""),
                ("+ liveliness lease 2 s", 2.0, 0, ""), ("+ 6 endpoints", 0.0, 6, ""),
                ("+ world states, DDS content filter", 0.0, 0, "filter"),
                ("+ world states, filtered in Python", 0.0, 0, "python"))
"""(label, liveliness lease s (0: none), extra endpoints, world states (``bare_main``)) of the
bare processes ``run_dds_costs`` compares."""


def run_dds_costs(out: Path, n: int, steady_s: float = 5.0, log=print, variants=None) -> list[dict[str, Any]]:
    """Where DDS spends its time: ``n`` bare processes per ``DDS_VARIANTS`` entry, one after the
    other: discovery, UDP datagrams to discovery and per second after it, CPU and wake-ups by thread."""
    rows = []
    for label, lease, extra, world in variants or DDS_VARIANTS:
        log(f"[fast_start] {n} bare rclpy processes, {label} ...")
        row = run_bare(out / f"dds-{n}-{lease}-{extra}-{world}", n, alive_lease=lease, extra_endpoints=extra,
                       steady_s=steady_s, world=world)
        row["variant"] = label
        rows.append(row)
        log(json.dumps(row))
    return rows


def targets(rows: list[dict]) -> list[dict[str, Any]]:
    """The issue's targets, checked on the rows of one run."""
    def find(scenario, label, spawn):
        return next((r for r in rows if r.get("scenario") == scenario and r["label"] == label
                     and r["spawn"] == spawn), None)

    def p99(r):
        return (r or {}).get("latency_free_to_received_ms", {}) and r["latency_free_to_received_ms"].get("p99")

    out = []
    for scenario in sorted({r["scenario"] for r in rows}):
        ex, fk = find(scenario, "ros2", "exec"), find(scenario, "ros2", "fork")
        if ex and fk and ex["discovery_from_launch_s"] and fk["discovery_from_launch_s"]:
            ratio = fk["discovery_from_launch_s"] / ex["discovery_from_launch_s"]
            out.append({"scenario": scenario, "target": "ros2 discovery, fork <= 1/3 of exec",
                        "value": round(ratio, 3), "holds": ratio <= 1 / 3})
        if ex and fk and ex["uav_pss_mb"] and fk["uav_pss_mb"]:
            out.append({"scenario": scenario, "target": "PSS per UAV, fork < exec (median MB)",
                        "value": [ex["uav_pss_mb"]["median"], fk["uav_pss_mb"]["median"]],
                        "holds": fk["uav_pss_mb"]["median"] < ex["uav_pss_mb"]["median"]})
        for spawn in SPAWNS:
            ros, zen = find(scenario, "ros2", spawn), find(scenario, "zenoh-router", spawn)
            if ros and zen and ros["discovery_from_launch_s"] and zen["discovery_from_launch_s"]:
                ratio = ros["discovery_from_launch_s"] / zen["discovery_from_launch_s"]
                out.append({"scenario": scenario, "target": f"{spawn}: ros2 discovery <= 2x zenoh-router's",
                            "value": round(ratio, 2), "holds": ratio <= 2})
            if p99(ros) and p99(zen):
                ratio = p99(ros) / p99(zen)
                out.append({"scenario": scenario, "target": f"{spawn}: ros2 p99 <= 3x zenoh-router's",
                            "value": round(ratio, 2), "holds": ratio <= 3})
    return out


if __name__ == "__main__":
    if len(sys.argv) in (4, 7) and sys.argv[1] == "bare":
        sys.exit(bare_main(int(sys.argv[2]), sys.argv[3], *((float(sys.argv[4]), int(sys.argv[5]),
                                                             "" if sys.argv[6] == "-" else sys.argv[6])
                                                            if len(sys.argv) == 7 else ())))
    sys.stderr.write("usage: python -m hetuav_ros.bench.fast_start bare N NAME  (scripts/bench_fast_start.py runs it)\n")
    sys.exit(2)
