"""The expert labeller: missions on training seeds flown by the look-ahead, every decision kept
(torch-free). Entry point: ``scripts/train.py expert-label`` (= ``hetuav train expert-label``).

Every UAV of a mission decides with ``lookahead`` (``base=earliest``, its other options at
their defaults, the learned policy as prior: labels without a GA plan per mission), exactly
as ``run_episode`` would fly it (same schedule: tested). At each decision the
planner's ``observer`` hook hands over its ``SearchRecord`` and the labeller keeps:

- the network input of that decision, **the frame the policy's own inference built**: the
  look-ahead's prior is a ``PolicyPlanner`` that keeps each UAV's ``ObservationBuilder``;
  its ``last`` observation goes through ``ModelConfig.frame`` (``features.py``), the code
  the planner runs, not a copy of it;
- the UAV and its decision index (the LSTM input is the UAV's sequence of frames; the
  trainer re-runs it from the zero state, ``expert_data``);
- the searched candidates with their exact play-out costs (``exact_costs``: no pruning,
  same decisions) and sums of completion times, the choice, the base policy's action, the
  prior's probabilities;
- the CCT rollbacks credited to the decision (as ``training/env.py`` credits them: to the
  rolled-back UAV's latest decision) and the mission's R = -T - W: the value target is
  computed from them as the PPO trainer's imitation target (``expert_fit``).

Missions are (scenario, fleet family, seed) with seeds in [``seed_start``, ``seed_end``) below
the validation seeds (900 000+) and the test sets (1 000 000+); each stream takes its lowest
seeds not yet in the dataset. ``workers`` processes (spawned, SIGINT ignored) label one
mission at a time each; the main process appends whole missions to the dataset in shards of
about ``shard_decisions`` decisions. Ctrl-C (or SIGTERM) stops the workers, writes the
missions already finished as a last shard and exits 130; missions in flight are dropped and
labelled by the next run.
"""

from __future__ import annotations

import argparse
import hashlib
import multiprocessing as mp
import queue
import signal
import sys
import time
from dataclasses import dataclass, field, replace
from typing import Any, Iterator

import numpy as np

from ..core.config import SimConfig
from ..core.errors import InputError
from ..core.files import read_bytes
from ..core.generator import GENERATOR_ID, SCENARIOS, generate_scenario
from ..core.simulator import Simulator
from ..core.testsets import TRAINING_SEED_LIMIT
from ..options import add_dataclass_options
from ..planners.lookahead import LookaheadPlanner
from ..planners.policy import DEFAULT_POLICY
from ..planners.spec import format_spec, parse_spec, planner_from_spec
from .expert_data import MissionLabels, open_dataset

LABELLER = "hetuav_ros.training.expert_label/1"
VALIDATION_SEEDS = 900_000
"""The trainer's validation episodes start here (``ppo.validation_episodes``): labels stay below."""


def _f(default, help: str):
    return field(default=default, metadata={"help": help})


@dataclass
class LabelConfig:
    """Everything one labelling run depends on (``--help`` lists them)."""

    dataset: str = _f("runs/expert/main", "dataset folder (made if absent; appended to if present)")
    planner: str = _f("lookahead:base=earliest", "the labelling planner, a lookahead spec (lookahead:budget=8,...); "
                                                 "its policy is --policy")
    policy: str = _f("", "policy file of the look-ahead's prior (and base=policy); default the shipped one")
    streams: str = _f("S1,S2,S3,S4,SP", "missions to label, round robin: SCENARIO or SCENARIO/FLEET, comma "
                                        "separated (fleet families: paper, specialists, mixed)")
    seed_start: int = _f(0, "lowest training seed labelled")
    seed_end: int = _f(VALIDATION_SEEDS, "seeds stay below this (the validation seeds start at 900000)")
    missions: int = _f(0, "missions to label in this run (0 = until interrupted)")
    workers: int = _f(2, "labelling processes (0 = in this process)")
    shard_decisions: int = _f(3000, "write a shard once this many decisions are waiting")
    progress: bool = _f(True, "tqdm progress bar")

    def stream_list(self) -> list[tuple[str, str]]:
        out = []
        for tok in (t.strip() for t in self.streams.split(",") if t.strip()):
            sc, _, fleet = tok.partition("/")
            if sc not in SCENARIOS:
                raise InputError("--streams", tok, f"unknown scenario; known: {', '.join(SCENARIOS)}")
            fleet = fleet or SCENARIOS[sc].fleet
            try:
                generate_scenario(sc, 0, fleet=fleet)
            except InputError as e:
                raise InputError("--streams", tok, e.reason) from None
            out.append((sc, fleet))
        if not out:
            raise InputError("--streams", self.streams, "give at least one scenario")
        return out

    def check(self) -> "LabelConfig":
        self.stream_list()
        if not 0 <= self.seed_start < self.seed_end <= TRAINING_SEED_LIMIT:
            raise InputError("--seed-start/--seed-end", (self.seed_start, self.seed_end),
                             f"need 0 <= start < end <= {TRAINING_SEED_LIMIT} (training seeds only)")
        for name in ("missions", "workers"):
            if getattr(self, name) < 0:
                raise InputError(f"--{name}", getattr(self, name), "must be >= 0")
        if self.shard_decisions < 1:
            raise InputError("--shard-decisions", self.shard_decisions, "must be >= 1")
        return self


def parse_config(cls, argv: list[str] | None, prog: str, description: str):
    """Command line -> ``cls`` (a dataclass of ``_f`` fields): one ``--field-name`` each."""
    ap = argparse.ArgumentParser(prog=prog, description=description,
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_dataclass_options(ap, cls)
    return cls(**vars(ap.parse_args(argv)))


# ---------------------------------------------------------------------- one mission
def make_labeller(planner: str, policy: str = "") -> LookaheadPlanner:
    """The look-ahead of spec ``planner`` with prior policy file ``policy`` (default the
    shipped one), its hook's exact costs on."""
    spec = parse_spec(planner)
    if spec.name != "lookahead" or spec.inner is not None:
        raise InputError("--planner", format_spec(spec), "the labeller is the look-ahead: lookahead[:KEY=VALUE,...]")
    if "path" in spec.options:
        raise InputError("path", spec.options["path"], "give the policy file as --policy")
    if "time_limit" in spec.options:
        raise InputError("time_limit", spec.options["time_limit"], "labels must not depend on the machine's speed")
    options = {**spec.options, "path": policy or str(DEFAULT_POLICY)}
    la = planner_from_spec(replace(spec, options=options))
    if la.policy is None:
        raise InputError("--planner", planner, "the labels are network inputs: the look-ahead needs the policy "
                                               "(prior=policy or base=policy)")
    la.exact_costs = True
    return la


def settings_of(la: LookaheadPlanner) -> dict[str, Any]:
    """The generation settings: what makes two labels of one mission the same."""
    s = {k: v for k, v in la.settings().items() if k != "path"}
    return {"labeller": LABELLER, "planner": {"name": la.name, "settings": s},
            "policy_sha256": hashlib.sha256(read_bytes(la.policy.path, "policy")).hexdigest(),
            "exact_costs": True, "sim": SimConfig().to_dict(), "generator": GENERATOR_ID}


def layout_of(la: LookaheadPlanner) -> dict[str, Any]:
    """The input layout of the frames the labeller stores (the prior policy's)."""
    c = la.policy.cfg
    return {"obs_version": c.obs_version, "d_max": c.d_max, "dim_max": c.dim_max, "window": c.window,
            "time_scale": c.time_scale}


def label_mission(la: LookaheadPlanner, scenario: str, fleet: str, seed: int) -> MissionLabels:
    """Fly mission (scenario, fleet, seed) with the look-ahead; every decision labelled."""
    if not 0 <= seed < TRAINING_SEED_LIMIT:
        raise InputError("seed", seed, f"training seeds only: [0, {TRAINING_SEED_LIMIT})")
    inst = generate_scenario(scenario, seed, fleet=fleet)
    sim = Simulator(inst, SimConfig(), seed=seed)
    la.reset(inst, seed)
    records: list = []
    la.observer = records.append
    pol = la.policy
    out = MissionLabels(scenario, fleet, int(seed))
    latest: dict[int, int] = {}
    steps: dict[int, int] = {}
    sim.take_rollbacks()
    try:
        while not sim.done:
            view = sim.view()
            u = int(view.uav)
            a = la.decide(view)
            r = records.pop()
            frame = pol.cfg.frame(pol.builders[u].last, u, pol.instance)  # what the prior's forward pass read
            latest[u] = len(out.action)
            out.uav.append(u)
            out.step.append(steps.get(u, 0))
            steps[u] = steps.get(u, 0) + 1
            out.me.append(frame.me)
            out.action.append(a)
            out.base_action.append(r.base_action)
            out.rollbacks.append(0)
            out.tasks.append(frame.tasks)
            out.task_valid.append(frame.task_valid)
            out.legal.append(frame.legal)
            out.prior.append(r.probs.astype(np.float32))
            out.uavs.append(frame.uavs)
            out.uav_valid.append(frame.uav_valid)
            out.cand_action.append(r.candidates)
            out.cand_cost.append(r.costs)
            out.cand_finish.append(r.finishes)
            sim.act(a)
            rolled = sim.take_rollbacks()
            for w in np.flatnonzero(rolled):
                out.rollbacks[latest[int(w)]] += int(rolled[w])
    finally:
        la.observer = None
    m = sim.schedule().metrics
    out.makespan = float(m["makespan"])
    out.reward = -float(m["makespan"]) - float(m["ability_wastage"])
    return out


# ---------------------------------------------------------------------- seeds and workers
def missions_to_label(streams: list[tuple[str, str]], done: set[tuple[str, str, int]], start: int,
                      end: int) -> Iterator[tuple[str, str, int]]:
    """Round robin over the streams, each from its lowest seed in [start, end) not in ``done``."""
    nxt = {s: start for s in streams}
    while True:
        live = False
        for sc, fleet in streams:
            k = nxt[(sc, fleet)]
            while k < end and (sc, fleet, k) in done:
                k += 1
            if k < end:
                live = True
                nxt[(sc, fleet)] = k + 1
                yield sc, fleet, k
        if not live:
            return


_WORKER: LookaheadPlanner | None = None


def _worker_init(planner: str, policy: str) -> None:
    global _WORKER
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the main process handles Ctrl-C
    from ..planners.policy import limit_blas_threads
    limit_blas_threads(1)
    _WORKER = make_labeller(planner, policy)


def _worker_job(job: tuple[str, str, int]) -> MissionLabels:
    return label_mission(_WORKER, *job)


class _Stop(Exception):
    """SIGTERM: stop like Ctrl-C."""


def _on_term(signum, frame):
    raise _Stop()


def label(cfg: LabelConfig) -> dict[str, Any]:
    """Label missions into ``cfg.dataset`` until ``cfg.missions`` are done (or interrupted).
    Returns {"missions", "decisions", "seconds", "interrupted"} of this run."""
    cfg.check()
    la = make_labeller(cfg.planner, cfg.policy)
    ds = open_dataset(cfg.dataset, layout_of(la), create=True)
    gen = ds.generation(settings_of(la))
    jobs = missions_to_label(cfg.stream_list(), ds.done_seeds(), cfg.seed_start, cfg.seed_end)
    if cfg.missions:
        jobs = (j for _, j in zip(range(cfg.missions), jobs))
    bar = None
    if cfg.progress:
        from tqdm import tqdm
        bar = tqdm(total=cfg.missions or None, desc="expert-label", unit="mission", dynamic_ncols=True,
                   file=sys.stderr)
    t0 = time.time()
    buffered: list[MissionLabels] = []
    stats = {"missions": 0, "decisions": 0, "searched": 0, "seconds": 0.0, "interrupted": False}

    def take(m: MissionLabels) -> None:
        buffered.append(m)
        stats["missions"] += 1
        stats["decisions"] += m.decisions
        stats["searched"] += m.searched
        if sum(x.decisions for x in buffered) >= cfg.shard_decisions:
            flush()
        if bar is not None:
            rate = stats["decisions"] / max(time.time() - t0, 1e-9) * 60
            bar.update(1)
            bar.set_postfix(labels=stats["decisions"], searched=stats["searched"], per_min=f"{rate:.0f}",
                            stored=ds.manifest["counts"]["decisions"])

    def flush() -> None:
        if buffered:
            # Ctrl-C / SIGTERM wait until the shard and the manifest are written and the
            # buffer is empty: an interrupted append could store the same missions twice
            held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
            try:
                ds.append(buffered, gen)
                buffered.clear()
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, held)

    old_term = signal.signal(signal.SIGTERM, _on_term)
    pool = None
    try:
        if cfg.workers == 0:
            for job in jobs:
                take(label_mission(la, *job))
        else:
            pool = mp.get_context("spawn").Pool(cfg.workers, _worker_init, (cfg.planner, cfg.policy))
            results: queue.Queue = queue.Queue()
            in_flight = 0
            exhausted = False
            while True:
                while not exhausted and in_flight < 2 * cfg.workers:
                    job = next(jobs, None)
                    if job is None:
                        exhausted = True
                        break
                    pool.apply_async(_worker_job, (job,), callback=results.put, error_callback=results.put)
                    in_flight += 1
                if in_flight == 0:
                    break
                got = results.get()
                in_flight -= 1
                if isinstance(got, BaseException):
                    raise got
                take(got)
        flush()
    except (KeyboardInterrupt, _Stop):
        stats["interrupted"] = True
        if pool is not None:
            pool.terminate()
            pool = None
        flush()  # the missions already finished: a complete last shard
    finally:
        signal.signal(signal.SIGTERM, old_term)
        if pool is not None:
            pool.close()
            pool.join()
        if bar is not None:
            bar.close()
    stats["seconds"] = time.time() - t0
    return stats


def main(argv: list[str] | None = None) -> int:
    """``scripts/train.py expert-label``: 0 when done, 2 on bad input, 130 when interrupted."""
    try:
        cfg = parse_config(LabelConfig, argv, "hetuav train expert-label", __doc__.split("\n")[0])
        st = label(cfg)
    except InputError as e:
        print(f"hetuav train expert-label: error: {e}", file=sys.stderr)
        return 2
    rate = st["decisions"] / max(st["seconds"], 1e-9) * 60
    print(f"[expert-label] {st['missions']} missions, {st['decisions']} labels ({st['searched']} searched) in "
          f"{st['seconds']:.0f} s: {rate:.0f} labels/min -> {cfg.dataset}", flush=True)
    return 130 if st["interrupted"] else 0
