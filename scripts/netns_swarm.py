#!/usr/bin/env python3
"""Fly a Zenoh mission across network namespaces: several hosts, on this one machine.

    sudo .venv/bin/python scripts/netns_swarm.py --scenario S1 --seed 0
    sudo .venv/bin/python scripts/netns_swarm.py --scenario S2 --seed 1 --zenoh-mode peer --json out/netns.json

Topology (``ip netns``; root needed), every address assigned inside the namespaces only:

    hv-<tag>-world  10.99.1.2 ──veth── 10.99.1.1 ┐
    hv-<tag>-uavs0  10.99.2.2 ──veth── 10.99.2.1 ├ hv-<tag>-router  (IP forwarding + the Zenoh router)
    hv-<tag>-uavs1  10.99.3.2 ──veth── 10.99.3.1 ┘

The world simulator runs in the world namespace, the even UAVs in uavs0 and the odd ones in
uavs1 (``--sites`` more namespaces: UAV u in site u mod sites, 10.99.(2+s).2). Both ends of
each veth are created inside their namespaces; none ever appears in the machine's own
namespace. ``--zenoh-mode client`` (default): every node is a client of the Zenoh router,
which listens on the router's addresses; ``peer``: the world listens on 10.99.1.2, the UAVs
connect to it through the IP router and then mesh directly, by gossip.

Checks, printed as JSON (and written to ``--json``): the mission completes and its schedule
validates (lockstep: it also equals the in-process simulator's); every process of the
mission ran in one of these namespaces; every socket seen in them during the mission
(sampled every 0.2 s from each namespace's /proc/net/tcp, tcp6, udp, udp6) used only 10.99.x.y
or the namespace's own loopback; traffic went through the router namespace (its veth
counters). Namespaces, veths and processes are removed at the end, also on failure or Ctrl-C.

Exit status: 0 every check passed; 1 one failed; 2 bad input; 77 network namespaces cannot
be created here (not root, no iproute2, or no CAP_SYS_ADMIN): the reason on stderr.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_NO_NETNS = 0, 1, 2, 77
SUBNET = ipaddress.ip_network("10.99.0.0/16")
ZENOH_PORT = 7447


def run_ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if check and r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {(r.stderr or r.stdout).strip()}")
    return r


def netns_unavailable() -> str | None:
    """Why network namespaces cannot be made here (None: they can)."""
    if os.geteuid() != 0:
        return "not root (ip netns needs CAP_SYS_ADMIN)"
    if shutil.which("ip") is None:
        return "no ip command (apt-get install -y iproute2)"
    probe = f"hv-probe-{secrets.token_hex(3)}"
    r = run_ip("netns", "add", probe, check=False)
    if r.returncode != 0:
        return f"ip netns add failed: {(r.stderr or r.stdout).strip()}"
    run_ip("netns", "del", probe, check=False)
    return None


class Topology:
    """The namespaces and veth links above; ``down()`` removes them (idempotent)."""

    def __init__(self, sites: int = 2, tag: str | None = None):
        self.tag = tag or secrets.token_hex(2)
        self.router = f"hv-{self.tag}-router"
        self.world = f"hv-{self.tag}-world"
        self.sites = [f"hv-{self.tag}-uavs{s}" for s in range(sites)]
        self.created: list[str] = []
        # (namespace, its address, router-side address, veth in ns, veth in router), subnet 10.99.(1+i).0/24
        self.links = []
        for i, ns in enumerate([self.world, *self.sites]):
            self.links.append((ns, f"10.99.{1 + i}.2", f"10.99.{1 + i}.1", f"hv{self.tag}n{i}", f"hv{self.tag}r{i}"))

    @property
    def namespaces(self) -> list[str]:
        return [self.router, self.world, *self.sites]

    def up(self) -> None:
        for ns in self.namespaces:
            run_ip("netns", "add", ns)
            self.created.append(ns)
            run_ip("-n", ns, "link", "set", "lo", "up")
        run_ip("netns", "exec", self.router, "sysctl", "-qw", "net.ipv4.ip_forward=1")
        for ns, addr, gw, dev, peer in self.links:
            # Both ends are born inside their namespaces: nothing is ever added to this machine's own.
            run_ip("link", "add", dev, "netns", ns, "type", "veth", "peer", "name", peer, "netns", self.router)
            run_ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
            run_ip("-n", self.router, "addr", "add", f"{gw}/24", "dev", peer)
            run_ip("-n", ns, "link", "set", dev, "up")
            run_ip("-n", self.router, "link", "set", peer, "up")
            run_ip("-n", ns, "route", "add", "default", "via", gw)

    def site_of(self, u: int) -> int:
        return u % len(self.sites)

    def link_of(self, ns: str):
        return next(link for link in self.links if link[0] == ns)

    def pids(self) -> dict[str, list[int]]:
        out = {}
        for ns in self.created:
            r = run_ip("netns", "pids", ns, check=False)
            out[ns] = [int(x) for x in r.stdout.split()] if r.returncode == 0 else []
        return out

    def router_counters(self) -> dict[str, dict[str, int]]:
        """Bytes through each of the router's veths (read inside the router namespace)."""
        r = subprocess.run(["ip", "-n", self.router, "-s", "-j", "link", "show"], capture_output=True, text=True,
                           timeout=30)
        counters = {}
        for link in json.loads(r.stdout or "[]"):
            if link["ifname"].startswith(f"hv{self.tag}r"):
                st = link.get("stats64") or link.get("stats") or {}
                counters[link["ifname"]] = {"rx_bytes": st.get("rx", {}).get("bytes", 0),
                                            "tx_bytes": st.get("tx", {}).get("bytes", 0)}
        return counters

    def down(self, started_pids: list[int]) -> list[str]:
        """Kill what is left of the processes this run started (by PID), then delete the namespaces."""
        problems = []
        for pid in started_pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        left = {ns: pids for ns, pids in self.pids().items() if pids}
        if left:
            # Anything in these namespaces was started by this run (they were created empty, now).
            problems.append(f"processes still in the namespaces, killed: {left}")
            for pids in left.values():
                for pid in pids:
                    try:
                        os.kill(pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
            time.sleep(0.2)
        for ns in reversed(self.created):
            r = run_ip("netns", "del", ns, check=False)  # takes its veths with it
            if r.returncode != 0:
                problems.append(f"ip netns del {ns}: {r.stderr.strip()}")
        self.created.clear()
        return problems


def _hex_to_ip(text: str) -> ipaddress._BaseAddress:
    raw = bytes.fromhex(text)
    if len(raw) == 4:
        return ipaddress.IPv4Address(raw[::-1])
    words = [raw[i:i + 4][::-1] for i in range(0, 16, 4)]  # /proc/net/tcp6: four little-endian words
    return ipaddress.IPv6Address(b"".join(words))


def sockets_of_namespace(pid: int) -> set[str]:
    """Every address (ip) of every socket in the network namespace of process ``pid``."""
    seen = set()
    for table in ("tcp", "tcp6", "udp", "udp6"):
        try:
            lines = Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            for col in cols[1:3]:
                ip = _hex_to_ip(col.split(":")[0])
                if getattr(ip, "ipv4_mapped", None):
                    ip = ip.ipv4_mapped
                seen.add(str(ip))
    return seen


def allowed(ip: str) -> bool:
    a = ipaddress.ip_address(ip)
    return a in SUBNET or a.is_loopback or a.is_unspecified


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog="\n\n".join(__doc__.split("\n\n")[1:]),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="S1")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--planner", default="greedy")
    ap.add_argument("--time-mode", choices=("lockstep", "free"), default="lockstep")
    ap.add_argument("--time-scale", type=float, default=5.0)
    ap.add_argument("--sites", type=int, default=2, help="UAV namespaces (default 2)")
    ap.add_argument("--zenoh-mode", choices=("client", "peer"), default="client")
    ap.add_argument("--kill", action="append", default=[], metavar="UAV@T", help="as launch_swarm.py --kill")
    ap.add_argument("-o", "--output", help="output folder (default out/netns/<instance>)")
    ap.add_argument("--timeout", type=float, default=120.0, help="wall-clock limit of the mission, s")
    ap.add_argument("--json", help="also write the report here")
    args = ap.parse_args(argv)
    if args.sites < 2:
        ap.error("--sites: at least 2 (the UAVs are split over them)")
    why = netns_unavailable()
    if why is not None:
        sys.stderr.write(f"netns_swarm: skipped: {why}\n")
        return EXIT_NO_NETNS

    from hetuav_ros.core.generator import generate_scenario
    from hetuav_ros.core.instance_io import save_instance
    from hetuav_ros.core.validate import validate_schedule
    from hetuav_ros.planners import planner_from_spec, run_episode
    from hetuav_ros.ros.launch import ROUTER, WORLD, Kill, Placement, Swarm

    inst = generate_scenario(args.scenario, args.seed)
    kills = [Kill.parse(k, inst.n) for k in args.kill]
    out = Path(args.output) if args.output else ROOT / "out" / "netns" / (inst.name or args.scenario)
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("schedule.json", "metrics.json"):
        (out / stale).unlink(missing_ok=True)
    save_instance(inst, out / "instance.json")
    topo = Topology(args.sites)

    def place(name: str) -> Placement:
        world_ip = topo.link_of(topo.world)[1]
        if name == ROUTER:
            return Placement(("ip", "netns", "exec", topo.router),
                             zenoh_listen=tuple(f"tcp/{gw}:{ZENOH_PORT}" for _, _, gw, _, _ in topo.links))
        ns = topo.world if name == WORLD else topo.sites[topo.site_of(int(name.rsplit("_", 1)[1]))]
        _, ip, gw, _, _ = topo.link_of(ns)
        prefix = ("ip", "netns", "exec", ns)
        if args.zenoh_mode == "client":
            return Placement(prefix, zenoh_mode="client", zenoh_listen=(), zenoh_connect=(f"tcp/{gw}:{ZENOH_PORT}",))
        if name == WORLD:
            return Placement(prefix, zenoh_mode="peer", zenoh_listen=(f"tcp/{world_ip}:{ZENOH_PORT}",),
                             zenoh_connect=())
        return Placement(prefix, zenoh_mode="peer", zenoh_listen=(f"tcp/{ip}:0",),
                         zenoh_connect=(f"tcp/{world_ip}:{ZENOH_PORT}",))

    def on_term(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    report: dict = {"namespaces": topo.namespaces, "zenoh_mode": args.zenoh_mode, "scenario": args.scenario,
                    "seed": args.seed, "time_mode": args.time_mode}
    started: list[int] = []
    problems: list[str] = []
    addresses: set[str] = set()
    foreign_ns: list[str] = []
    stop = threading.Event()
    try:
        topo.up()
        root_ns = os.readlink("/proc/self/ns/net")
        with Swarm(out, out / "instance.json", inst.n, run_id=uuid.uuid4().hex[:12], seed=args.seed,
                   planner=args.planner, time_mode=args.time_mode, time_scale=args.time_scale, kills=kills,
                   transport="zenoh", zenoh_router=args.zenoh_mode == "client", place=place,
                   discovery_timeout=min(60.0, args.timeout), log_level="info") as swarm:
            swarm.start()
            procs = {WORLD: swarm.world, **{f"uav_{u}": p for u, p in swarm.uavs.items()}, **swarm.helpers}
            started = [p.pid for p in procs.values()]

            def sample() -> None:
                while not stop.is_set():
                    for name, p in procs.items():
                        try:
                            ns = os.readlink(f"/proc/{p.pid}/ns/net")
                            cmd = Path(f"/proc/{p.pid}/cmdline").read_bytes()
                        except OSError:
                            continue  # gone
                        if ns != root_ns:
                            addresses.update(sockets_of_namespace(p.pid))
                        elif not cmd.startswith(b"ip\0netns\0exec\0"):  # not still switching: outside
                            foreign_ns.append(name)
                    stop.wait(0.2)

            sampler = threading.Thread(target=sample, daemon=True)
            sampler.start()
            result = swarm.wait(args.timeout)
            report["router_counters"] = topo.router_counters()
            stop.set()
            sampler.join(timeout=5)
        summary = result.summary or {}
        report.update(exit_code=result.exit_code, outcome=summary.get("outcome"),
                      mission_complete=summary.get("mission_complete"),
                      discovery_s=summary.get("deployment", {}).get("discovery_s"),
                      failures_noticed=summary.get("deployment", {}).get("failures_noticed"), kills=result.kills)
        if not summary.get("mission_complete"):
            problems.append(f"mission not complete: {summary.get('outcome')} {summary.get('error') or ''}".strip())
        if summary:
            from hetuav_ros.core.schedule import load_schedule

            sched = load_schedule(out / "schedule.json")
            invalid = validate_schedule(inst, sched)
            report["schedule_valid"] = not invalid
            problems += [f"schedule invalid: {x}" for x in invalid[:5]]
            if args.time_mode == "lockstep" and not kills:
                ref = run_episode(inst, planner_from_spec(args.planner), seed=args.seed)
                a, b = sched.to_dict(), ref.to_dict()
                a.pop("planner"), b.pop("planner")
                report["schedule_equals_simulator"] = a == b
                if a != b:
                    problems.append("lockstep schedule differs from the in-process simulator's")
        report["socket_addresses"] = sorted(addresses)
        outside = sorted(a for a in addresses if not allowed(a))
        if outside:
            problems.append(f"sockets outside 10.99.0.0/16 and loopback: {outside}")
        if not any(a in SUBNET for a in map(ipaddress.ip_address, addresses)):
            problems.append("no socket on 10.99.x.y seen: did the nodes talk over the veths?")
        if foreign_ns:
            problems.append(f"processes outside the namespaces: {sorted(set(foreign_ns))}")
        quiet = [dev for dev, c in report.get("router_counters", {}).items() if c["rx_bytes"] == 0]
        if quiet or not report.get("router_counters"):
            problems.append(f"no traffic through the router on {quiet or 'any veth'}")
    except KeyboardInterrupt:
        problems.append("interrupted")
    except Exception as e:  # set-up failed, the mission timed out, ...: report it, tear down, exit 1
        problems.append(f"{type(e).__name__}: {e}")
    finally:
        stop.set()
        problems += topo.down(started)
        leftover = [ns for ns in topo.namespaces if ns in run_ip("netns", "list", check=False).stdout]
        if leftover:
            problems.append(f"namespaces left behind: {leftover}")
    report["problems"] = problems
    report["ok"] = not problems
    text = json.dumps(report, indent=2)
    print(text)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text + "\n")
    return EXIT_OK if not problems else EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
