"""The package's import graph: no module cycle, no package cycle, no import against the layers.

Every ``import`` and ``from ... import`` statement of every module of ``hetuav_ros`` counts,
wherever it stands (module level, inside a function, under ``if TYPE_CHECKING``), relative
imports resolved. ``from P import x`` depends on the module ``P.x`` when there is one, else on
``P`` itself (its ``__init__``). A module may import its own layer or a lower one, never a
higher one; within a layer the graph is acyclic like everywhere else.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = "hetuav_ros"
ROOT = Path(__file__).resolve().parents[1] / PACKAGE

LAYERS = {
    # 0: the ROS-free core: model, files, generator, simulator, rules, views, observations,
    #    metrics, validator
    "hetuav_ros": 0,  # the package face: its version, nothing else
    "hetuav_ros.core": 0,
    # 1: on the core only: the policy's inference (network, numpy forward, policy files,
    #    features), Gantt charts and recordings, the transports (and the DDS/Zenoh relay)
    "hetuav_ros.policy": 1,
    "hetuav_ros.viz": 1,
    "hetuav_ros.transport": 1,
    # 2: the planners (the policy planner and the look-ahead included), plan following,
    #    run_episode, planner specs
    "hetuav_ros.planners": 2,
    # 3: the swarm: the wire protocol, the belief, the UAV and world agents (no middleware)
    "hetuav_ros.ros.messages": 3,
    "hetuav_ros.ros.belief": 3,
    "hetuav_ros.ros.uav_agent": 3,
    "hetuav_ros.ros.world_agent": 3,
    "hetuav_ros.ros.world_discovery": 3,
    "hetuav_ros.ros.world_service": 3,
    # 4: the nodes (ROS 2, Zenoh, the bridge's process), the roles, the launcher
    "hetuav_ros.ros": 4,
    "hetuav_ros.ros.forkserver": 4,  # the launcher's fork server: on the core's errors only
    # 5: what drives the layers below: option helpers, benchmarks, training (its teachers
    #    are planners)
    "hetuav_ros.options": 5,
    "hetuav_ros.bench": 5,
    "hetuav_ros.training": 5,
    "hetuav_ros.training.expert_data": 5,   # expert iteration: the look-ahead's labels on disk
    "hetuav_ros.training.expert_label": 5,  # the labeller (look-ahead missions, worker processes)
    "hetuav_ros.training.expert_fit": 5,    # the fit on the dataset (torch)
    "hetuav_ros.training.commands": 5,      # the trainer's command line: PPO, expert-label, expert-fit
    # 6: the command line, which dispatches to bench and training
    "hetuav_ros.cli": 6,
    "hetuav_ros.__main__": 6,
}
"""Package or module -> layer, from the ground up; a module takes the layer of the longest
key that names it or a package above it (the package name alone names only its
``__init__``). Every module must be covered."""


# ---------------------------------------------------------------- the graph
def modules(root: Path, package: str) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` under ``root`` (the package ``package``)."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        parts = [package, *path.relative_to(root).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def import_graph(root: Path, package: str) -> dict[str, set[str]]:
    """Module -> the modules of ``package`` it imports (function-level imports included)."""
    mods = modules(root, package)

    def owner(name: str) -> str | None:  # the deepest module of the package that ``name`` is or lies in
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for mod, path in mods.items():
        is_package = path.name == "__init__.py"
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            if isinstance(node, ast.Import):
                targets = [owner(a.name) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = mod.split(".") if is_package else mod.split(".")[:-1]
                    base = base[:len(base) - (node.level - 1)]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module or ""
                targets = [f"{source}.{a.name}" if f"{source}.{a.name}" in mods else owner(source)
                           for a in node.names]
            else:
                continue
            deps.update(t for t in targets if t is not None and t != mod)
        graph[mod] = deps
    return graph


def package_of(mod: str, package: str) -> str:
    """The first-level subpackage (or top-level module) ``mod`` belongs to."""
    return ".".join(mod.split(".")[:2])


def package_graph(graph: dict[str, set[str]], package: str) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for a, deps in graph.items():
        if a == package:
            continue
        pa = package_of(a, package)
        out.setdefault(pa, set())
        for b in deps:
            pb = package_of(b, package)
            if b != package and pb != pa:
                out[pa].add(pb)
                out.setdefault(pb, set())
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph.get(start, ()))))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


def layer_of(mod: str, layers: dict[str, int], package: str) -> int | None:
    best = None
    for key in layers:
        if mod == key or (key != package and mod.startswith(key + ".")):
            if best is None or len(key) > len(best):
                best = key
    return None if best is None else layers[best]


def undeclared(graph: dict[str, set[str]], layers: dict[str, int], package: str) -> list[str]:
    return sorted(m for m in graph if layer_of(m, layers, package) is None)


def upward(graph: dict[str, set[str]], layers: dict[str, int], package: str) -> list[str]:
    """Each import from a module to one of a higher layer, as ``a (layer) -> b (layer)``."""
    out = []
    for a in sorted(graph):
        la = layer_of(a, layers, package)
        for b in sorted(graph[a]):
            lb = layer_of(b, layers, package)
            if la is not None and lb is not None and lb > la:
                out.append(f"{a} ({la}) -> {b} ({lb})")
    return out


# ---------------------------------------------------------------- the package
GRAPH = import_graph(ROOT, PACKAGE)


def test_the_graph_is_read():
    assert len(GRAPH) > 50
    assert "hetuav_ros.core.simulator" in GRAPH["hetuav_ros.planners.episode"]
    # a function-level import counts
    assert "hetuav_ros.training.commands" in GRAPH["hetuav_ros.cli.train"]
    assert "hetuav_ros.training.ppo" in GRAPH["hetuav_ros.training.commands"]


def test_every_module_has_a_layer():
    assert undeclared(GRAPH, LAYERS, PACKAGE) == []
    assert not [k for k in LAYERS if not any(m == k or m.startswith(k + ".") for m in GRAPH)], "a key names nothing"


def test_no_module_cycle():
    assert cycles(GRAPH) == []


def test_no_package_cycle():
    assert cycles(package_graph(GRAPH, PACKAGE)) == []


def test_no_import_from_a_lower_layer_to_a_higher_one():
    assert upward(GRAPH, LAYERS, PACKAGE) == []


def test_a_synthetic_upward_edge_is_flagged():
    graph = {a: set(b) for a, b in GRAPH.items()}
    graph["hetuav_ros.core.simulator"].add("hetuav_ros.planners.base")
    assert upward(graph, LAYERS, PACKAGE) == ["hetuav_ros.core.simulator (0) -> hetuav_ros.planners.base (2)"]
    graph["hetuav_ros.planners.base"].add("hetuav_ros.core.simulator")
    assert ["hetuav_ros.core.simulator", "hetuav_ros.planners.base"] in cycles(graph)


# ---------------------------------------------------------------- the checks themselves
def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = tmp_path / "pkg" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return tmp_path / "pkg"


def test_the_checks_fail_on_a_fake_tree(tmp_path):
    root = _tree(tmp_path, {
        "__init__.py": "",
        "low/__init__.py": "from .a import f\n",
        "low/a.py": "import os\n\ndef f():\n    from ..high import b  # lazy, relative, upwards\n    return b\n",
        "low/c.py": "from . import a\nfrom .a import f\n",
        "high/__init__.py": "",
        "high/b.py": "import pkg.low.a\nfrom pkg.low import f\n",
        "high/d.py": "from pkg.high.b import *\n",
    })
    graph = import_graph(root, "pkg")
    assert graph["pkg.low.a"] == {"pkg.high.b"}  # ``b`` is a module: that module
    assert graph["pkg.low.c"] == {"pkg.low.a"}
    assert graph["pkg.high.b"] == {"pkg.low.a", "pkg.low"}  # ``f`` is not a module: the package
    assert graph["pkg.high.d"] == {"pkg.high.b"}
    assert cycles(graph) == [["pkg.high.b", "pkg.low", "pkg.low.a"]]
    assert cycles(package_graph(graph, "pkg")) == [["pkg.high", "pkg.low"]]
    layers = {"pkg": 0, "pkg.low": 0, "pkg.high": 1}
    assert upward(graph, layers, "pkg") == ["pkg.low.a (0) -> pkg.high.b (1)"]
    assert undeclared(graph, {"pkg": 0, "pkg.low": 0}, "pkg") == ["pkg.high", "pkg.high.b", "pkg.high.d"]
    assert layer_of("pkg.low.a", {"pkg.low": 0, "pkg.low.a": 3}, "pkg") == 3  # the longest key wins


def test_the_checks_pass_on_a_clean_fake_tree(tmp_path):
    root = _tree(tmp_path, {
        "__init__.py": "",
        "low/__init__.py": "from .a import f\n",
        "low/a.py": "def f():\n    return 1\n",
        "high/__init__.py": "",
        "high/b.py": "def g():\n    from ..low.a import f\n    return f()\n",
    })
    graph = import_graph(root, "pkg")
    layers = {"pkg": 0, "pkg.low": 0, "pkg.high": 1}
    assert cycles(graph) == [] and cycles(package_graph(graph, "pkg")) == []
    assert upward(graph, layers, "pkg") == [] and undeclared(graph, layers, "pkg") == []
