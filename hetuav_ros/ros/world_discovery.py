"""The world agent's discovery: who is up (liveliness and hellos), who hears whom, when the
mission starts and with whom (``WorldAgent`` in ``world_agent.py``, whose docstring states
the protocol, mixes this in; the tickets and the clock's pacing stay there).
"""

from __future__ import annotations

import math

import numpy as np

from .messages import MessageRejected, UavBroadcast

HELLO_FRESH_S = 2.5
"""Discovery: a UAV that said hello this recently counts as up while its liveliness lapses
(UAVs say hello every second)."""


class WorldDiscovery:
    """Discovery and liveliness of ``WorldAgent`` (a mixin: the state lives on the agent)."""

    def _init_discovery(self, n: int) -> None:
        self.phase = "discovery"
        self.alive = np.zeros(n, dtype=bool)
        self.hello_ok = np.zeros(n, dtype=bool)
        self.ever_alive = np.zeros(n, dtype=bool)
        self.last_hello_wall = np.full(n, -math.inf)
        self.hears: list[set[int]] = [set() for _ in range(n)]

    def on_alive(self, name: str, alive: bool) -> None:
        try:
            u = int(name.rsplit("_", 1)[1])
        except (IndexError, ValueError):
            return
        if not 0 <= u < self.inst.n:
            return
        if alive:
            self.alive[u] = self.ever_alive[u] = True
            since = self.awaited.pop(u, None)
            if since is not None:
                self.log.info("uav_%d's liveliness is up %.3f s into the mission: from now on judged by it", u,
                              self.tr.wall_time() - since)
            since = self.lost_since.pop(u, None)
            if since is not None:
                gap = self.tr.wall_time() - since
                self.stats.liveliness_flaps.append(round(gap, 3))
                # gap can exceed the grace when the world itself was starved: the tick that
                # would have failed the UAV had not run yet when its liveliness came back
                self.log.warning("uav_%d's liveliness came back after %.3f s, before the world took it as dead "
                                 "(grace %.2f s%s): still alive", u, gap, self.death_grace,
                                 "; the world was late to look" if gap >= self.death_grace else "")
            return
        self.alive[u] = False
        if self.phase == "running" and u not in self.dead and u not in self.awaited:
            # Dead once the loss lasts death_grace: a process starved of CPU for a moment
            # misses its lease but recovers; a killed one never does (tick() decides).
            self.lost_since.setdefault(u, self.tr.wall_time())

    def _hello(self, msg: UavBroadcast) -> None:
        u = msg.uav
        if msg.digest != self.digest:
            if self.hello_ok[u] or self.msgs.rejected["inconsistent"] < 5:
                self.log.error("uav_%d has mission digest %s, the world %s: different instance or settings",
                               u, msg.digest, self.digest)
            self.hello_ok[u] = False
            self.msgs.reject(MessageRejected("inconsistent", f"uav_{u}: mission digest {msg.digest}"), "hello")
            return
        self.hello_ok[u] = msg.world_seen
        self.hears[u] = set(msg.peers)
        self.last_hello_wall[u] = self.tr.wall_time()

    def _discover(self, now: float) -> None:
        """One discovery step of ``tick``: start once the mesh is complete, or after
        ``discovery_timeout`` with the largest group found; else repeat the discovery state."""
        group = self._mesh()
        if len(group) == self.inst.n:
            self._start(now)
        elif now - self.wall_start > self.discovery_timeout:
            missing = [u for u in range(self.inst.n) if u not in group]
            names = ", ".join(f"uav_{u}" for u in missing[:10]) + (" ..." if len(missing) > 10 else "")
            if not group:
                self._abort(f"discovery: no UAV ready after {self.discovery_timeout:.0f} s")
                return
            self.log.error("discovery: %d UAV(s) not ready after %.0f s (%s): starting without them, "
                           "failed at t=0", len(missing), self.discovery_timeout, names)
            self.stats.not_discovered = missing
            self._start(now, missing)
        elif now - self.last_publish_wall >= 0.5:
            self._publish_state(now, [])

    def _mesh(self) -> set[int]:
        """The largest group found (greedily) of ready UAVs that all hear one another."""
        now = self.tr.wall_time()
        up = self.alive | (now - self.last_hello_wall <= HELLO_FRESH_S)
        group = {u for u in range(self.inst.n) if up[u] and self.hello_ok[u]}
        while group:
            missing = {u: len(group - {u} - self.hears[u]) for u in group}
            worst = max(missing, key=lambda u: (missing[u], u))
            if missing[worst] == 0:
                return group
            group.discard(worst)
        return group

    def _start(self, now: float, missing: list[int] = ()) -> None:
        self.phase = "running"
        self.stats.discovery_s = now - self.wall_start
        self.wall_mission = now
        self.anchor = (0.0, now)
        self.log.info("all %d UAVs discovered in %.2f s: mission starts (%s)", self.inst.n,
                      self.stats.discovery_s, self.mode)
        if self.recorder is not None:
            self.recorder.log_instance(self.inst)
        for u in missing:
            self._uav_lost(u, "not discovered", progress=False)
        for u in (int(u) for u in np.flatnonzero(~self.alive)):
            if u in self.dead:
                continue
            # Up by its hellos only: its liveliness lapsed in discovery (a process starved
            # while fifty start, or stopped) or was never seen. Not failed for a loss that
            # began before the mission (a grace from the start failed healthy UAVs at t = 0
            # on a loaded machine, issue 15): judged by silence until its liveliness is up.
            self.awaited[u] = now
            lapsed = bool(self.ever_alive[u])
            (self.stats.liveliness_lapsed if lapsed else self.stats.liveliness_unseen).append(u)
            self.log.warning("uav_%d's liveliness %s (its hellos are fresh): until it is up, a death of it will "
                             "show only as silence (%.0f s decision timeout)", u,
                             "lapsed in discovery" if lapsed else "was never seen", self.decision_timeout)
        self._progress()
