"""``hetuav task add|cancel`` and ``hetuav fleet``: talk to a swarm served by
``scripts/launch_swarm.py --serve`` (docs/SERVE.md)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
import uuid

from .common import _FORMATTER, EXIT_INVALID, EXIT_OK, CliError

ANSWER_TIMEOUT_S = 30.0
FINAL = ("done", "failed", "cancelled", "rejected")


def _numbers(option: str, text: str, kind: type) -> list:
    try:
        values = [kind(x) for x in text.split(",")]
    except ValueError:
        raise CliError(f"{option} = {text!r}: expected comma-separated {kind.__name__}s, e.g. "
                       f"{'0.5,0.5' if kind is float else '1,0,1'}") from None
    if kind is float and not all(math.isfinite(v) for v in values):
        raise CliError(f"{option} = {text!r}: expected finite numbers")
    return values


def _endpoint(args):
    from ..ros.endpoint import Endpoint, default_path

    ep = Endpoint.load(args.endpoint or default_path())
    want = getattr(args, "transport", None)
    if want is None or want == ep.transport:
        return ep
    if (want == "ros2" and ep.domain_id is not None) or (want == "zenoh" and ep.zenoh_connect):
        return dataclasses.replace(ep, transport=want)
    raise CliError(f"--transport = {want!r}: this swarm (run {ep.run_id}) is reachable over {ep.transport} only")


def _client(ep):
    from ..ros.client import NoSwarm, SwarmClient

    client = SwarmClient(ep)
    try:
        client.join()
    except NoSwarm as e:
        client.close()
        raise CliError(str(e)) from None
    return client


def _follow(client, msg, wait: bool, timeout: float | None, success: str, clock=time.monotonic) -> int:
    """Send ``msg`` and print the answers as they come; the exit status (module help): with
    ``wait``, 0 once the task reaches ``success`` (``done`` for an add, ``cancelled`` for a
    cancel), 1 at any other end. Until the world answers, the request goes again every
    ``RESEND_S`` (the world answers a retry with what it told: a lost request or a lost answer
    costs a second, not the wait); once accepted, the fleet status backs the task states up:
    a final state it shows that no task state told is asked for again, and believed after
    three retries. A world silent for ``SILENCE_S`` (no fleet status) is gone. ``clock``:
    monotonic seconds (``client.silent_for`` keeps the same clock)."""
    from ..ros.client import RESEND_S, SILENCE_S

    request = msg.request
    start = last_send = clock()
    client.send(msg)
    end = None if timeout is None else start + timeout
    seen, task, noted, behind_since = 0, None, False, None
    while True:
        answers = client.answers(request)
        for s in answers[seen:]:
            if s.state == "accepted":
                task = s.task
                print(s.task if not wait else f"task {s.task} accepted at t={s.t:.3f}", flush=True)
            elif s.state == "rejected":
                sys.stderr.write(f"hetuav: rejected: {s.reason}\n")
                return EXIT_INVALID
            elif wait:
                print(f"task {s.task} {s.state} at t={s.t:.3f}", flush=True)
                if s.state in FINAL:
                    return EXIT_OK if s.state == success else EXIT_INVALID
        seen = len(answers)
        if task is not None and not wait:
            return EXIT_OK
        now = clock()
        shown = client.fleet_state(task) if task is not None else None
        behind_since = (behind_since or now) if shown in FINAL else None
        if wait and behind_since is not None and now - behind_since > 3 * RESEND_S:
            print(f"task {task} {shown} (fleet status)", flush=True)  # the retries brought no task state
            return EXIT_OK if shown == success else EXIT_INVALID
        if (task is None or behind_since is not None) and now - last_send >= RESEND_S:
            client.send(msg)
            last_send = now
        fleet = client.fleet
        if task is None and not noted and fleet is not None and fleet.phase == "discovery":
            noted = True
            sys.stderr.write("hetuav: the swarm is still discovering its UAVs; the request applies when the "
                             "mission starts (t = 0)\n")
        if client.silent_for() > SILENCE_S:
            sys.stderr.write(f"hetuav: no word from the world for {SILENCE_S:g} s (no fleet status): is the swarm "
                             f"still up?\n")
            return EXIT_INVALID
        if end is not None and now > end:
            what = "the end of its task" if task is not None else "an answer"
            sys.stderr.write(f"hetuav: no {what} to request {request} within {timeout:g} s\n")
            return EXIT_INVALID
        client.spin(0.05)


def cmd_task_add(args: argparse.Namespace) -> int:
    from ..ros.messages import Codec, MessageRejected, TaskRequest

    ep = _endpoint(args)
    position = _numbers("--position", args.position, float)
    requirement = _numbers("--requirement", args.requirement, int)
    if not math.isfinite(args.duration):
        raise CliError(f"--duration = {args.duration!r}: expected a finite number")
    codec = Codec(ep.run_id, ep.n, ep.p, ep.d, ep.dim)
    try:
        codec.check_task("task", position, requirement, args.duration)
    except MessageRejected as e:  # malformed: refused here, nothing is sent
        raise CliError(e.detail.replace("task.position", "--position").replace("task.requirement", "--requirement")
                       .replace("task.duration", "--duration")) from None
    if any(r < 0 for r in requirement):
        raise CliError(f"--requirement = {args.requirement!r}: entries are non-negative integers")
    request = args.id or f"add-{uuid.uuid4().hex[:10]}"
    msg = TaskRequest(run=ep.run_id, request=request, op="add", position=position, requirement=requirement,
                      duration=float(args.duration))
    with _client(ep) as client:
        return _follow(client, msg, args.wait, args.timeout or (None if args.wait else ANSWER_TIMEOUT_S), "done")


def cmd_task_cancel(args: argparse.Namespace) -> int:
    from ..ros.messages import TaskRequest

    ep = _endpoint(args)
    if args.task < 0:
        raise CliError(f"ID = {args.task}: task ids are integers >= 0")
    request = args.id or f"cancel-{uuid.uuid4().hex[:10]}"
    msg = TaskRequest(run=ep.run_id, request=request, op="cancel", task=args.task)
    with _client(ep) as client:
        return _follow(client, msg, args.wait, args.timeout or (None if args.wait else ANSWER_TIMEOUT_S), "cancelled")


def fleet_table(fleet) -> str:
    """The fleet status as text: one line per UAV, then the tasks by state."""
    lines = [f"run at t={fleet.t:.3f} ({fleet.phase}), {len(fleet.uavs)} UAVs, {len(fleet.tasks)} tasks",
             f"{'uav':>6}  {'state':<10} {'target':>6}  position"]
    for u in fleet.uavs:
        tgt = "base" if u.target < 0 else str(u.target)
        lines.append(f"{'uav_' + str(u.id):>6}  {u.state:<10} {tgt:>6}  "
                     + ", ".join(f"{x:.3f}" for x in u.position))
    by: dict[str, list[str]] = {}
    for t in fleet.tasks:
        by.setdefault(t.state, []).append(f"{t.id}" + (f"({t.request})" if t.request else ""))
    for state in ("open", "executing", "hidden", "done", "failed", "cancelled"):
        if state in by:
            lines.append(f"tasks {state} ({len(by[state])}): " + " ".join(by[state]))
    return "\n".join(lines)


def cmd_fleet(args: argparse.Namespace) -> int:
    from ..ros.messages import Codec

    from ..ros.client import SwarmClient

    ep = _endpoint(args)
    with SwarmClient(ep) as client:
        fleet = client.wait_fleet(args.timeout)
        if fleet is None:
            raise CliError(f"no fleet status of run {ep.run_id} within {args.timeout:g} s (is the swarm up?)")
        if args.once:
            if args.json:
                print(Codec.encode(fleet).decode())
            else:
                print(fleet_table(fleet))
            return EXIT_OK
        from rich.live import Live
        from rich.text import Text

        with Live(Text(fleet_table(fleet)), refresh_per_second=4, transient=False) as live:
            while fleet.phase != "done":
                client.spin(0.25)
                fleet = client.fleet
                live.update(Text(fleet_table(fleet)))
        if args.json:
            print(json.dumps(json.loads(Codec.encode(fleet))))
    return EXIT_OK


def add_parser(sub) -> None:
    """Add ``task`` (add, cancel) and ``fleet`` to the ``hetuav`` sub-commands."""
    where = argparse.ArgumentParser(add_help=False)
    where.add_argument("--endpoint", metavar="FILE", help="the swarm's endpoint file (default: "
                       "$HETUAV_ENDPOINT, else $XDG_RUNTIME_DIR/hetuav/endpoint.json, else "
                       "~/.cache/hetuav/endpoint.json; launch_swarm.py --serve writes it)")
    where.add_argument("--transport", choices=("ros2", "zenoh"),
                       help="join over this transport (default: the swarm's)")
    task = sub.add_parser("task", help="add or cancel a task of a served swarm", formatter_class=_FORMATTER,
                          description="Send a task request to a swarm served by scripts/launch_swarm.py --serve.",
                          epilog="examples:\n"
                                 "  hetuav task add --position 0.4,0.7 --requirement 1,0,1 --duration 2 --wait\n"
                                 "  hetuav task cancel 21\n"
                                 "exit status: 0 accepted (with --wait: done; cancel: cancelled), 1 rejected by the "
                                 "world, failed, or no answer, 2 bad input (nothing is sent)")
    ops = task.add_subparsers(dest="op", metavar="OP", required=True)
    add = ops.add_parser("add", parents=[where], formatter_class=_FORMATTER, help="request a new task",
                         description="Request a new task; prints its id once the world accepts it.")
    add.add_argument("--position", required=True, metavar="X,Y[,Z]", help="coordinates in [0, 1]")
    add.add_argument("--requirement", required=True, metavar="R1,R2,...", help="one non-negative integer per skill")
    add.add_argument("--duration", required=True, type=float, metavar="D", help="how long the coalition works on it")
    add.add_argument("--wait", action="store_true", help="block until the task is done, failed or cancelled")
    add.add_argument("--id", help="the request id (default: a fresh random one)")
    add.add_argument("--timeout", type=float, metavar="S",
                     help=f"give up after S seconds (default: {ANSWER_TIMEOUT_S:g} for the answer; none with --wait)")
    add.set_defaults(func=cmd_task_add)
    cancel = ops.add_parser("cancel", parents=[where], formatter_class=_FORMATTER, help="cancel a task not started",
                            description="Cancel a task that has not started yet.")
    cancel.add_argument("task", type=int, metavar="ID", help="the task id (hetuav task add printed it)")
    cancel.add_argument("--wait", action="store_true", help="block until the task is cancelled")
    cancel.add_argument("--id", help="the request id (default: a fresh random one)")
    cancel.add_argument("--timeout", type=float, metavar="S",
                        help=f"give up after S seconds (default {ANSWER_TIMEOUT_S:g})")
    cancel.set_defaults(func=cmd_task_cancel)
    fleet = sub.add_parser("fleet", parents=[where], formatter_class=_FORMATTER,
                           help="the fleet of a served swarm, live",
                           description="A live table of the UAVs (state, target, position) and the tasks of a "
                                       "running swarm, until its mission ends (Ctrl-C to leave).",
                           epilog="examples:\n  hetuav fleet\n  hetuav fleet --once --json")
    fleet.add_argument("--once", action="store_true", help="print one status and exit")
    fleet.add_argument("--json", action="store_true", help="as JSON (hetuav.fleet/1)")
    fleet.add_argument("--timeout", type=float, default=20.0, metavar="S",
                       help="seconds to wait for the first status (default 20)")
    fleet.set_defaults(func=cmd_fleet)
