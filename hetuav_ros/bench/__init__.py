"""The benchmark harness (``hetuav bench``): planners over the fixed test sets, in parallel,
every schedule validated, results in ``results.csv`` and reports next to it.

- ``sweep``: ``RunSpec`` (one run), ``run_one`` (run + validate + record, in a worker),
  ``run_sweep`` (the resumable, parallel sweep);
- ``results``: the CSV columns, the journal, the gaps to CP-SAT's best known and bound;
- ``report``: ``summary.md``, box plots, robustness tables and plots;
- ``machine``: the machine line of every report;
- ``cli``: ``add_bench_parser`` and ``run_bench`` for the ``hetuav`` command line;
- the measuring loops of the scripts under ``scripts/`` (thin entry points): ``episodes``
  (a validated, timed episode; ``TimedPlanner``), ``tables`` (baselines, metaheuristics),
  ``validation`` (policies on validation episodes, the rollout teacher), ``teachers``,
  ``policy_latency``, ``lookahead``, ``cpsat``, ``free_vs_lockstep``, ``sim_cost``.

docs/BENCHMARKS.md describes the harness and holds the results.
"""

from .results import COLUMNS, compute_gaps, read_results
from .sweep import RunSpec, SweepOutcome, run_one, run_sweep

__all__ = ["COLUMNS", "RunSpec", "SweepOutcome", "compute_gaps", "read_results", "run_one", "run_sweep"]
