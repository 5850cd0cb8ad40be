"""``hetuav task``'s conversation with the world (``cli.service._follow``) against a scripted
world: a lost request is sent again, a retry's repeated answers print once, a cancel follows
its task to ``cancelled``, the fleet status stands in for a lost final state, and a silent
world ends the wait. Time is a fake clock that each spin advances."""

from __future__ import annotations

import pytest

from hetuav_ros.cli.common import EXIT_INVALID, EXIT_OK
from hetuav_ros.cli.service import _follow
from hetuav_ros.ros.client import RESEND_S, SILENCE_S, SwarmClient
from hetuav_ros.ros.messages import FleetStatus, FleetTask, TaskRequest, TaskState

RUN = "cli-test"
STEP = 0.05


class ScriptedWorld:
    """``SwarmClient``'s surface for ``_follow``; ``answer(client, sends)`` runs at each spin
    with the number of requests sent so far and may hear states (``tell``) or fleet statuses."""

    answers = SwarmClient.answers
    fleet_state = SwarmClient.fleet_state

    def __init__(self, answer, fleet_every: float | None = 1.0):
        self.answer, self.fleet_every = answer, fleet_every
        self.now, self.heard, self.sent = 0.0, 0.0, []
        self.states: list[TaskState] = []
        self.fleet: FleetStatus | None = None
        self.tasks = ["open"] * 3
        self.seq = 0

    def clock(self) -> float:
        return self.now

    def silent_for(self) -> float:
        return self.now - self.heard

    def send(self, msg: TaskRequest) -> None:
        self.sent.append((self.now, msg))

    def tell(self, state: str, task: int, request: str, t: float = 1.0, reason: str = "") -> None:
        self.seq += 1
        self.states.append(TaskState(run=RUN, seq=self.seq, t=t, state=state, request=request, task=task,
                                     reason=reason))
        self.heard = self.now

    def spin(self, seconds: float) -> None:
        before, self.now = self.now, self.now + STEP
        if self.fleet_every is not None and int(self.now / self.fleet_every) > int(before / self.fleet_every):
            self.fleet = FleetStatus(run=RUN, seq=int(self.now), t=self.now, phase="running", uavs=[],
                                     tasks=[FleetTask(id=j, state=s) for j, s in enumerate(self.tasks)])
            self.heard = self.now
        self.answer(self, len(self.sent))


def add(request: str = "r") -> TaskRequest:
    return TaskRequest(run=RUN, request=request, op="add", position=[0.5, 0.5], requirement=[1, 0], duration=1.0)


def follow(world: ScriptedWorld, msg: TaskRequest, wait: bool = True, success: str = "done",
           timeout: float | None = 60.0) -> int:
    return _follow(world, msg, wait, timeout, success, clock=world.clock)


def test_a_lost_request_is_sent_again_and_a_retrys_answers_print_once(capsys):
    """The first send is lost; the second is heard, and its answer comes twice (a retry that
    crossed it): each state prints once."""
    def answer(w, sends):
        if sends == 2 and not w.states:
            for _ in range(2):
                w.tell("accepted", 2, "r", t=0.5)
        elif w.states and w.now > 3 and len(w.states) == 2:
            w.tell("running", 2, "r", t=0.7)
            w.tell("running", 2, "r", t=0.7)
            w.tell("done", 2, "r", t=1.7)

    w = ScriptedWorld(answer)
    assert follow(w, add()) == EXIT_OK
    out = capsys.readouterr().out.splitlines()
    assert out == ["task 2 accepted at t=0.500", "task 2 running at t=0.700", "task 2 done at t=1.700"]
    assert len(w.sent) == 2 and w.sent[1][0] == pytest.approx(RESEND_S, abs=2 * STEP)


def test_an_answered_request_is_not_sent_again():
    def answer(w, sends):
        if not w.states:
            w.tell("accepted", 1, "r")
        elif w.now > 10 and len(w.states) == 1:
            w.tell("done", 1, "r")

    w = ScriptedWorld(answer)
    assert follow(w, add()) == EXIT_OK
    assert len(w.sent) == 1


def test_cancel_with_wait_follows_its_task_to_cancelled(capsys):
    """The cancelled state of task 0 carries the id of the request that added it (or none),
    not the cancel's; an older state of the task and another sender's duplicate are not this
    cancel's."""
    def answer(w, sends):
        if not w.states:
            w.tell("open", 0, "", t=0.0)               # before the cancel: not its answer
            w.tell("accepted", 0, "c", t=2.0)
            w.tell("rejected", -1, "c", t=2.0, reason="duplicate: another sender")
            w.tell("cancelled", 0, "", t=2.0)

    w = ScriptedWorld(answer)
    cancel = TaskRequest(run=RUN, request="c", op="cancel", task=0)
    assert follow(w, cancel, success="cancelled") == EXIT_OK
    assert capsys.readouterr().out.splitlines() == ["task 0 accepted at t=2.000", "task 0 cancelled at t=2.000"]


def test_the_fleet_status_stands_in_for_a_lost_final_state(capsys):
    """Task 1 is done in the fleet status but its ``done`` never comes: the request is sent
    again (the world would repeat its states), and after three retries the fleet's word is taken."""
    def answer(w, sends):
        if not w.states:
            w.tell("accepted", 1, "r")
        if w.now > 3:
            w.tasks[1] = "done"

    w = ScriptedWorld(answer)
    assert follow(w, add()) == EXIT_OK
    assert capsys.readouterr().out.splitlines()[-1] == "task 1 done (fleet status)"
    assert len(w.sent) >= 3


def test_a_failed_task_in_the_fleet_status_exits_1():
    def answer(w, sends):
        if not w.states:
            w.tell("accepted", 1, "r")
        w.tasks[1] = "failed"

    assert follow(ScriptedWorld(answer), add()) == EXIT_INVALID


def test_a_silent_world_ends_the_wait(capsys):
    w = ScriptedWorld(lambda w, sends: None, fleet_every=None)
    assert follow(w, add(), timeout=None) == EXIT_INVALID
    assert f"no word from the world for {SILENCE_S:g} s" in capsys.readouterr().err
    assert w.now == pytest.approx(SILENCE_S, abs=2 * STEP)
    assert len(w.sent) == pytest.approx(SILENCE_S / RESEND_S, abs=2)  # sent again all along


def test_a_rejection_exits_1_with_its_reason(capsys):
    w = ScriptedWorld(lambda w, sends: w.tell("rejected", -1, "r", reason="uncoverable: no UAV has skill 2"))
    assert follow(w, add()) == EXIT_INVALID
    assert "rejected: uncoverable" in capsys.readouterr().err


def test_without_wait_the_answer_is_the_task_id(capsys):
    w = ScriptedWorld(lambda w, sends: w.tell("accepted", 4, "r") if not w.states else None)
    assert follow(w, add(), wait=False) == EXIT_OK
    assert capsys.readouterr().out.splitlines() == ["4"]
