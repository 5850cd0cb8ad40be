"""Fork server: UAV processes forked from one parent that has already imported the heavy modules.

An exec'd UAV (``python -m hetuav_ros.ros.uav_node ...``) spends most of its start-up CPU
importing numpy, rclpy (its C extension and type support), msgspec and the planner
modules. The launcher's ``spawn="fork"`` mode (``Swarm(spawn=...)``, ``launch_swarm.py
--spawn fork``) starts one server process per mission instead::

    python -m hetuav_ros.ros.forkserver --fd N --preload ros2,zenoh --logs OUT/logs --title-room ...

It imports the modules of ``PRELOAD`` (import only: no ``rclpy.init``, no DDS participant,
no Zenoh session), freezes the garbage collector's view of them (``gc.freeze``: the
children's collections then leave those pages shared), and forks one child per request.
Each child is still its own process, node and DDS participant (or Zenoh session): after
the fork it starts its own session (``setsid``), sets ``PR_SET_PDEATHSIG`` (SIGTERM when
the server dies), its command line (the same as the exec'd command's, written over the
server's ``--title-room``) and its name, stdin from ``/dev/null``, stdout and stderr to
its log file, the environment the launcher gave (DDS profile, domain id), and only then
runs the node's normal ``main()`` (``rclpy.init``, the participant, the node). Its exit
status is the one ``main()`` returns, or ``-N`` when signal N killed it, as for a
``subprocess.Popen``.

Threads at fork time: no Python thread, and no native thread but LTTng-UST's two listener
threads, which the tracing library that rclpy's C extension links starts when it is
loaded; the server forks through LTTng-UST's own fork hooks (``ust_before_fork`` /
``ust_after_fork_parent`` / ``ust_after_fork_child``, what ``liblttng-ust-fork`` does), so
no lock of theirs is held across the fork and the child gets its own listeners as an
exec'd process would. numpy's OpenBLAS runs one thread in the server
(``OPENBLAS_NUM_THREADS=1`` unless set), so it starts no thread pool before the fork.

Protocol (a ``SOCK_SEQPACKET`` Unix socket pair, one JSON object per message):
launcher -> server ``{"spawn": NAME, "argv": [...], "env": {...}, "log": PATH}``; server ->
launcher ``{"ready": ...}`` once, ``{"spawned": NAME, "pid": PID}`` with the child's pidfd
attached (``SCM_RIGHTS``: the launcher signals by pidfd, so a reused PID is never hit) or
``{"error": NAME, "reason": ...}``, and ``{"exit": PID, "code": CODE}`` when a child is
reaped. The server reaps its children; on SIGTERM or when the launcher's end of the socket
closes it sends SIGTERM to every child, reports their exits (SIGKILL after
``STOP_GRACE_S``) and exits. If the server dies anyway, its children get SIGTERM
(``PR_SET_PDEATHSIG``) and, the launcher being their subreaper (``PR_SET_CHILD_SUBREAPER``),
the launcher reaps them and reads their statuses itself.

``ForkServer`` (the launcher's side) and ``ForkedProcess`` (a ``Popen``-like handle: ``pid``,
``poll``, ``wait``, ``send_signal``, ``kill``, ``returncode``) are what ``launch.Swarm`` uses.
"""

from __future__ import annotations

import ctypes
import gc
import importlib
import json
import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from ..core.errors import HetuavError

PRELOAD = {
    "ros2": ("numpy", "msgspec", "rclpy", "rclpy.node", "rclpy.executors", "rclpy.parameter",
             "hetuav_ros.ros.uav_node", "hetuav_ros.planners.policy", "hetuav_ros.policy.numpy_policy"),
    "zenoh": ("numpy", "msgspec", "zenoh", "hetuav_ros.transport.zenoh", "hetuav_ros.ros.zenoh_nodes",
              "hetuav_ros.planners.policy", "hetuav_ros.policy.numpy_policy"),
}
"""What the server imports before it forks, by the transports its children use."""
TYPE_SUPPORT = ("std_msgs.msg:String", "rosgraph_msgs.msg:Clock", "rcl_interfaces.msg:ParameterEvent",
                "type_description_interfaces.srv:GetTypeDescription")
"""ROS 2 message types whose type-support libraries the server loads too (``ros2``): the ones
a UAV node creates endpoints for, so a child does not load them again."""


def preload_for(transport: str) -> list[str]:
    """The ``PRELOAD`` kinds a mission over ``transport`` (ros2, zenoh, mixed) needs."""
    return {"ros2": ["ros2"], "zenoh": ["zenoh"]}.get(transport, ["ros2", "zenoh"])


ENTRY = {"hetuav_ros.ros.uav_node": "main", "hetuav_ros.ros.zenoh_nodes": "main"}
"""The modules a child may run, and the function (``main()``, reading ``sys.argv``) it calls."""
TITLE_ROOM = 4096
"""Bytes of command line the server keeps free for its children's command lines."""
STOP_GRACE_S = 3.0
"""After SIGTERM to its children, how long the server waits before SIGKILL."""
READY_TIMEOUT_S = 120.0
MAX_MESSAGE = 1 << 20

_libc = ctypes.CDLL(None, use_errno=True)
PR_SET_PDEATHSIG, PR_SET_NAME, PR_SET_CHILD_SUBREAPER = 1, 15, 36


class ForkServerError(HetuavError):
    """The fork server did not start, refused a spawn, or is gone."""


# ---------------------------------------------------------------- the server
class _Stop(Exception):
    """SIGTERM / SIGINT reached the server."""


def _lttng_fork_hooks() -> tuple[Any, Any, Any] | None:
    """LTTng-UST's fork hooks when the library is loaded (rclpy's C extension links it, privately:
    found by its path in ``/proc/self/maps`` and opened without loading it again)."""
    maps = {line.split()[-1] for line in Path("/proc/self/maps").read_text().splitlines() if "/" in line}
    paths = sorted(p for p in maps
                   if Path(p).name.startswith("liblttng-ust") and ".so" in p and "tracepoint" not in Path(p).name)
    for path in paths:
        try:
            lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
            return lib.ust_before_fork, lib.ust_after_fork_parent, lib.ust_after_fork_child
        except (OSError, AttributeError):
            continue
    return None


def native_threads() -> list[str]:
    """The names of this process's threads (``/proc/self/task/*/comm``), this one included."""
    names = []
    for tid in sorted(os.listdir("/proc/self/task")):
        try:
            names.append(Path(f"/proc/self/task/{tid}/comm").read_text().strip())
        except OSError:
            pass
    return names


def _set_cmdline(argv: list[str]) -> bool:
    """Write ``argv`` over this process's command line (``/proc/self/cmdline``), within the
    room of the original one (the server's ``--title-room``); False when it does not fit."""
    fields = Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()
    start, end = int(fields[45]), int(fields[46])  # arg_start, arg_end (stat fields 48, 49)
    data = b"\0".join(a.encode("utf-8", "surrogateescape") for a in argv) + b"\0"
    if len(data) > end - start:
        return False
    ctypes.memmove(start, data + b"\0" * (end - start - len(data)), end - start)
    return True


def _child(request: dict, sock: socket.socket, pidfds: dict[int, int], after_fork, server_pid: int) -> None:
    """In the forked child: become the UAV process, run its ``main()``, exit with its status."""
    code = 1
    try:
        if after_fork is not None:
            after_fork()
        sock.close()
        for fd in pidfds:
            os.close(fd)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, set())  # the server blocked SIGTERM for the fork
        os.setsid()
        _libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() != server_pid:  # the server died before the line above: its signal is lost
            os.kill(os.getpid(), signal.SIGTERM)
        name = request["spawn"].encode()[:15]
        _libc.prctl(PR_SET_NAME, ctypes.c_char_p(name), 0, 0, 0)
        argv = request["argv"]
        _set_cmdline(argv)
        log = os.open(request["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(log, 1)
        os.dup2(log, 2)
        os.close(null)
        os.close(log)
        os.environ.clear()
        os.environ.update(request["env"])
        module = argv[argv.index("-m") + 1]
        sys.argv = [module, *argv[argv.index("-m") + 2:]]
        main = getattr(importlib.import_module(module), ENTRY[module])
        try:
            result = main()
            code = result if isinstance(result, int) else 0
        except SystemExit as e:  # what an exec'd Python does with it
            if e.code is None or isinstance(e.code, int):
                code = e.code or 0
            else:
                sys.stderr.write(f"{e.code}\n")
                code = 1
        except KeyboardInterrupt:
            code = 130
        except BaseException:
            import traceback

            traceback.print_exc()
            code = 1
        try:
            import atexit
            import threading

            threading._shutdown()  # type: ignore[attr-defined]  # as the interpreter does at exit
            atexit._run_exitfuncs()
        except BaseException:
            pass
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code & 0xFF)


def _send(sock: socket.socket, msg: dict, fds: list[int] = ()) -> None:
    data = json.dumps(msg).encode()
    if fds:
        socket.send_fds(sock, [data], list(fds))
    else:
        sock.send(data)


def serve(sock: socket.socket, preload: list[str]) -> int:
    """The server's loop (after its imports): fork on request, report exits, stop on SIGTERM."""
    hooks = _lttng_fork_hooks()
    pidfds: dict[int, int] = {}  # pidfd -> pid, for the children alive
    stopping_since: float | None = None

    def stop(signum, frame):
        raise _Stop

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    gc.collect()
    gc.freeze()
    _send(sock, {"ready": True, "pid": os.getpid(), "preloaded": preload, "lttng_fork_hooks": hooks is not None,
                 "python_threads": __import__("threading").active_count(), "native_threads": native_threads()})
    sigset = ctypes.create_string_buffer(128)  # a sigset_t, for LTTng-UST's fork hooks
    connected = True

    def reap(fd: int) -> None:
        pid = pidfds.pop(fd)
        _, status = os.waitpid(pid, 0)
        os.close(fd)
        if connected:
            try:
                _send(sock, {"exit": pid, "code": os.waitstatus_to_exitcode(status)})
            except OSError:
                pass

    def begin_stop() -> float:
        for fd in pidfds:
            try:
                signal.pidfd_send_signal(fd, signal.SIGTERM)
            except ProcessLookupError:
                pass
        return time.monotonic()

    while True:
        if stopping_since is not None:
            if not pidfds:
                return 0
            if time.monotonic() - stopping_since > STOP_GRACE_S:
                for fd in pidfds:
                    try:
                        signal.pidfd_send_signal(fd, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
        try:
            watched = list(pidfds) + ([sock.fileno()] if connected and stopping_since is None else [])
            ready, _, _ = select.select(watched, [], [], 0.5)
            for fd in ready:
                if fd in pidfds:
                    reap(fd)
                    continue
                data = sock.recv(MAX_MESSAGE)
                if not data:  # the launcher is gone
                    connected = False
                    stopping_since = begin_stop()
                    continue
                request = json.loads(data)
                name = str(request.get("spawn"))
                module = request["argv"][request["argv"].index("-m") + 1] if "-m" in request.get("argv", []) else None
                if module not in ENTRY:
                    _send(sock, {"error": name, "reason": f"cannot run {module!r}: expected one of {sorted(ENTRY)}"})
                    continue
                # SIGTERM waits until the child is tracked (its pidfd in pidfds), so none is lost.
                signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM, signal.SIGINT})
                try:
                    if hooks is not None:
                        hooks[0](sigset)
                    server_pid = os.getpid()
                    try:
                        pid = os.fork()
                    except OSError as e:
                        if hooks is not None:
                            hooks[1](sigset)
                        _send(sock, {"error": name, "reason": f"fork failed: {e}"})
                        continue
                    if pid == 0:
                        _child(request, sock, pidfds, None if hooks is None else (lambda: hooks[2](sigset)),
                               server_pid)
                    if hooks is not None:
                        hooks[1](sigset)
                    fd = os.pidfd_open(pid)
                    pidfds[fd] = pid
                    _send(sock, {"spawned": name, "pid": pid}, [fd])
                finally:
                    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM, signal.SIGINT})
        except _Stop:
            if stopping_since is None:
                stopping_since = begin_stop()
        except (BrokenPipeError, ConnectionResetError):
            connected = False
            if stopping_since is None:
                stopping_since = begin_stop()


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m hetuav_ros.ros.forkserver", description=__doc__.split("\n\n")[0])
    ap.add_argument("--fd", type=int, required=True, help="the inherited Unix socket to the launcher")
    ap.add_argument("--preload", default="ros2", help=f"comma-separated, of {', '.join(PRELOAD)}")
    ap.add_argument("--logs", default="", help="the mission's log folder (informative: it names the mission)")
    ap.add_argument("--title-room", default="", help="room for the children's command lines")
    args = ap.parse_args(argv)
    sock = socket.socket(fileno=args.fd)
    kinds = [k for k in args.preload.split(",") if k]
    bad = [k for k in kinds if k not in PRELOAD]
    if bad:
        sys.stderr.write(f"forkserver: error: --preload = {bad[0]!r}: expected some of {', '.join(PRELOAD)}\n")
        return 2
    loaded = []
    for module in dict.fromkeys(m for k in kinds for m in PRELOAD[k]):
        importlib.import_module(module)
        loaded.append(module)
    if "ros2" in kinds:
        from rclpy.type_support import check_for_type_support

        for name in TYPE_SUPPORT:
            module, _, cls = name.partition(":")
            try:
                check_for_type_support(getattr(importlib.import_module(module), cls))
            except (ImportError, AttributeError):  # a ROS 2 without that type: the child loads what it needs
                continue
            loaded.append(name)
    return serve(sock, loaded)


# ---------------------------------------------------------------- the launcher's side
class ForkedProcess:
    """A child of the fork server, seen from the launcher like a ``subprocess.Popen``."""

    stdout = None

    def __init__(self, server: "ForkServer", name: str, pid: int, pidfd: int, args: list[str]):
        self.server, self.name, self.pid, self.pidfd, self.args = server, name, pid, pidfd, args
        self.returncode: int | None = None

    def _exited(self, code: int) -> None:
        self.returncode = code
        if self.pidfd >= 0:
            os.close(self.pidfd)
            self.pidfd = -1

    def poll(self) -> int | None:
        if self.returncode is None:
            self.server.pump()
        if self.returncode is None and not self.server.alive():
            self.server.pump()  # the exits it reported before it died
            if self.returncode is None:  # an orphan now: ours, as the subreaper
                try:
                    res = os.waitid(os.P_PIDFD, self.pidfd, os.WEXITED | os.WNOHANG)
                except ChildProcessError:
                    res = None
                if res is not None:
                    self._exited(-res.si_status if res.si_code in (os.CLD_KILLED, os.CLD_DUMPED)
                                 else res.si_status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(self.args, timeout)
            time.sleep(0.01)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        """Signal the child by its pidfd (never a reused PID); nothing once it has exited."""
        if self.poll() is not None:
            return
        try:
            signal.pidfd_send_signal(self.pidfd, sig)
        except ProcessLookupError:
            pass

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class ForkServer:
    """The launcher's handle on one fork server: ``start``, ``spawn``, ``close``."""

    def __init__(self, python: str, logs: Path, preload: list[str], env: dict[str, str], preexec_fn=None):
        self.python, self.logs, self.preload, self.env = python, Path(logs), preload, env
        self.preexec_fn = preexec_fn
        self.process: subprocess.Popen | None = None
        self.sock: socket.socket | None = None
        self.children: dict[int, ForkedProcess] = {}
        self.info: dict[str, Any] = {}
        self._eof = False
        self._log = None

    def start(self, timeout: float = READY_TIMEOUT_S) -> "ForkServer":
        """Start the server and wait for its ``ready``; the launcher becomes its children's subreaper."""
        _libc.prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.sock = ours
        self._log = open(self.logs / "fork_server.log", "wb")
        env = dict(self.env)
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        cmd = [self.python, "-m", "hetuav_ros.ros.forkserver", "--fd", str(theirs.fileno()),
               "--preload", ",".join(self.preload), "--logs", str(self.logs), "--title-room", "_" * TITLE_ROOM]
        try:
            self.process = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self._log, stderr=self._log, env=env,
                                            pass_fds=[theirs.fileno()], start_new_session=True,
                                            preexec_fn=self.preexec_fn)
        finally:
            theirs.close()
        msg = self._receive(timeout)
        if msg is None or not msg.get("ready"):
            raise ForkServerError(f"the fork server did not start within {timeout:.0f} s (exit "
                                  f"{self.process.poll()}; see {self.logs / 'fork_server.log'})")
        self.info = msg
        return self

    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def _receive(self, timeout: float) -> dict | None:
        """One message (None on EOF or time-out); ``exit`` messages are applied on the way."""
        deadline = time.monotonic() + timeout
        while not self._eof:
            left = deadline - time.monotonic()
            if not select.select([self.sock], [], [], max(0.0, min(left, 0.2)))[0]:
                if left <= 0 or not self.alive():
                    return None
                continue
            msg, fds, _, _ = socket.recv_fds(self.sock, MAX_MESSAGE, 1)
            if not msg:
                self._eof = True
                return None
            data = json.loads(msg)
            if "exit" in data:
                child = self.children.get(data["exit"])
                if child is not None:
                    child._exited(data["code"])
                continue
            data["_fds"] = fds
            return data
        return None

    def pump(self) -> None:
        """Apply the exits reported so far (never blocks)."""
        if self.sock is None or self._eof:
            return
        while select.select([self.sock], [], [], 0)[0]:
            msg = self._receive(0.0)
            if msg is None:
                return

    def spawn(self, name: str, argv: list[str], env: dict[str, str], log: Path) -> ForkedProcess:
        """Fork child ``name`` running ``argv`` (``python -m MODULE ...``); its real PID and pidfd back."""
        if not self.alive() or self._eof:
            raise ForkServerError(f"the fork server is gone (exit {self.process and self.process.poll()}); "
                                  f"cannot start {name}")
        self.sock.send(json.dumps({"spawn": name, "argv": argv, "env": env, "log": str(log)}).encode())
        msg = self._receive(30.0)
        if msg is None:
            raise ForkServerError(f"the fork server did not answer the start of {name} "
                                  f"(exit {self.process.poll()}; see {self.logs / 'fork_server.log'})")
        if "error" in msg:
            raise ForkServerError(f"the fork server cannot start {name}: {msg['reason']}")
        child = ForkedProcess(self, name, msg["pid"], msg["_fds"][0], argv)
        self.children[child.pid] = child
        return child

    def close(self) -> None:
        """Close the socket (the server then stops its children and exits); wait for it."""
        if self.sock is not None:
            self.pump()
            self.sock.close()
            self.sock = None
            self._eof = True
        if self.process is not None:
            try:
                self.process.wait(timeout=STOP_GRACE_S + 2)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        for child in self.children.values():  # orphans after a server's death: reap them
            if child.returncode is None:
                child.poll()
            if child.pidfd >= 0 and child.returncode is None:
                try:
                    signal.pidfd_send_signal(child.pidfd, signal.SIGKILL)
                    res = os.waitid(os.P_PIDFD, child.pidfd, os.WEXITED)
                    child._exited(-res.si_status if res.si_code in (os.CLD_KILLED, os.CLD_DUMPED) else res.si_status)
                except (ProcessLookupError, ChildProcessError):
                    pass
        if self._log is not None:
            self._log.close()
            self._log = None


if __name__ == "__main__":
    sys.exit(main())
