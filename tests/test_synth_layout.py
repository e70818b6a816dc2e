"""The package layout of ``synth`` and the direction of its imports (parsed, not imported).

Stages: ``world`` <- ``sensor``, ``motion`` (not each other) <- ``output`` <- ``cli``; no
cycle between modules (lazy and TYPE_CHECKING imports included); every module in a stage
package; in ``leader/`` only the application layer (cli.py, demo.py) imports ``synth``.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("world", "sensor", "motion", "output")
#: The synth stages each stage may import (itself included).
ALLOWED = {
    "world": {"world"},
    "sensor": {"world", "sensor"},
    "motion": {"world", "motion"},
    "output": {"world", "sensor", "motion", "output"},
    "cli": {"output"},
}
APPLICATION = {"leader/cli.py", "leader/demo.py"}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path) -> set[str]:
    """Every module ``path`` imports, anywhere in the file (``from a import b``: a.b if a
    module of that name exists here, else a)."""
    package = module_name(path) if path.name == "__init__.py" else module_name(path.parent)
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            for alias in node.names:
                full = f"{base}.{alias.name}"
                out.add(full if _is_module(full) else base)
    return out


def _is_module(name: str) -> bool:
    path = ROOT.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def synth_graph() -> dict[str, set[str]]:
    """``module -> synth modules it imports`` for every module of ``synth``."""
    files = sorted((ROOT / "synth").rglob("*.py"))
    return {module_name(f): {m for m in imported_modules(f) if m.split(".")[0] == "synth"}
            for f in files}


def stage(module: str) -> str | None:
    """The stage of a synth module (``synth.world.city`` -> world, ``synth.cli`` -> cli)."""
    parts = module.split(".")
    if len(parts) >= 2 and parts[1] in (*STAGES, "cli"):
        return parts[1]
    return None


def stage_violations(graph: dict[str, set[str]]) -> list[str]:
    out = []
    for module, imports in graph.items():
        own = stage(module)
        for target in imports:
            other = stage(target)
            if own is None or other is None or other not in ALLOWED[own]:
                out.append(f"{module} -> {target}")
    return sorted(out)


def cycles(graph: dict[str, set[str]]) -> list[str]:
    """Modules on an import cycle (Kahn's algorithm: what is never freed)."""
    indegree = {m: 0 for m in graph}
    for imports in graph.values():
        for target in imports & graph.keys():
            indegree[target] += 1
    free = [m for m, d in indegree.items() if d == 0]
    while free:
        for target in graph[free.pop()] & graph.keys():
            indegree[target] -= 1
            if indegree[target] == 0:
                free.append(target)
    return sorted(m for m, d in indegree.items() if d > 0)


def test_checker_sees_violations_and_cycles() -> None:
    bad = {"synth.world.city": {"synth.output.generate"},
           "synth.sensor.model": {"synth.motion.trajectory"},
           "synth.output.generate": {"synth.output.preview"},
           "synth.output.preview": {"synth.output.generate"}}
    assert stage_violations(bad) == ["synth.sensor.model -> synth.motion.trajectory",
                                     "synth.world.city -> synth.output.generate"]
    assert cycles(bad) == ["synth.output.generate", "synth.output.preview"]


def test_every_synth_module_sits_in_a_stage() -> None:
    loose = [m for m in synth_graph() if m not in {"synth", "synth.cli"} and stage(m) is None]
    assert loose == []
    assert {stage(m) for m in synth_graph()} >= set(STAGES)


def test_synth_imports_run_one_way() -> None:
    graph = synth_graph()
    assert stage_violations({m: i for m, i in graph.items() if m != "synth"}) == []
    assert graph["synth"] == set()  # the package docstring only
    assert cycles(graph) == []


def test_leader_imports_synth_only_in_the_application_layer() -> None:
    importers = sorted(
        f.relative_to(ROOT).as_posix() for f in (ROOT / "leader").rglob("*.py")
        if any(m.split(".")[0] == "synth" for m in imported_modules(f)))
    assert set(importers) <= APPLICATION
    assert importers  # the checker does see the CLI's imports
