"""A small AST mutation tester: does the suite notice when the code is wrong?

    python tools/mutation.py leader/loss.py --tests tests/test_loss.py [--out DIR]

Each mutant changes one site of one module (an arithmetic, comparison, boolean or bitwise
operator swapped, a unary operator dropped, a numeric constant moved by one, a bool flipped)
and runs the covering tests with `-x` in a forked child of a process that has already imported
torch/numpy/pytest, so a mutant costs the test time, not the import time. A mutant is *killed*
when the tests fail (or time out), *survives* when they pass. Strings, f-strings, docstrings and
annotations are not mutated (messages and type hints do not change behaviour).

The tests run in a scratch copy of the repository (the working tree is never written), with the
hypothesis profile `mutation` (the fixed-seed `ci` examples, failures not shrunk) so that a
rerun gives the same verdicts. `--only` reruns chosen mutants (e.g. last run's survivors).
"""

from __future__ import annotations

import argparse
import ast
import copy
import json
import os
import shutil
import signal
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SWAP_BINOP: dict[type, type] = {
    ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult,
    ast.FloorDiv: ast.Mult, ast.Mod: ast.FloorDiv, ast.Pow: ast.Mult, ast.MatMult: ast.Mult,
    ast.BitAnd: ast.BitOr, ast.BitOr: ast.BitAnd, ast.BitXor: ast.BitOr,
    ast.LShift: ast.RShift, ast.RShift: ast.LShift,
}  # fmt: skip
SWAP_CMP: dict[type, type] = {
    ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq,
    ast.NotEq: ast.Eq, ast.Is: ast.IsNot, ast.IsNot: ast.Is, ast.In: ast.NotIn, ast.NotIn: ast.In,
}  # fmt: skip
SWAP_BOOL: dict[type, type] = {ast.And: ast.Or, ast.Or: ast.And}


@dataclass
class Mutant:
    """One mutation site: its index in visiting order, line and what changes."""

    index: int
    line: int
    what: str
    verdict: str = ""
    seconds: float = 0.0


class _Mutator(ast.NodeTransformer):
    """Visits the sites in a fixed order; collects them, or applies the one at `target`."""

    def __init__(self, target: int = -1) -> None:
        self.target = target
        self.sites: list[Mutant] = []

    def _site(self, node: ast.AST, what: str) -> bool:
        self.sites.append(Mutant(len(self.sites), getattr(node, "lineno", 0), what))
        return len(self.sites) - 1 == self.target

    # Not mutated: annotations, docstrings, strings and f-strings.
    def visit_arg(self, node: ast.arg) -> ast.AST:
        return node

    def visit_AnnAssign(self, node: ast.AnnAssign) -> ast.AST:
        if node.value is not None:
            node.value = self.visit(node.value)
        return node

    def visit_FunctionDef(self, node: ast.FunctionDef) -> ast.AST:
        node.args = self.visit(node.args)
        node.body = [self.visit(stmt) for stmt in node.body]
        node.decorator_list = [self.visit(d) for d in node.decorator_list]
        return node

    def visit_JoinedStr(self, node: ast.JoinedStr) -> ast.AST:
        return node

    def visit_BinOp(self, node: ast.BinOp) -> ast.AST:
        self.generic_visit(node)
        new = SWAP_BINOP.get(type(node.op))
        if new and self._site(node, f"{type(node.op).__name__} -> {new.__name__}"):
            node.op = new()
        return node

    def visit_AugAssign(self, node: ast.AugAssign) -> ast.AST:
        self.generic_visit(node)
        new = SWAP_BINOP.get(type(node.op))
        if new and self._site(node, f"{type(node.op).__name__}= -> {new.__name__}="):
            node.op = new()
        return node

    def visit_Compare(self, node: ast.Compare) -> ast.AST:
        self.generic_visit(node)
        for i, op in enumerate(node.ops):
            new = SWAP_CMP.get(type(op))
            if new and self._site(node, f"{type(op).__name__} -> {new.__name__}"):
                node.ops[i] = new()
        return node

    def visit_BoolOp(self, node: ast.BoolOp) -> ast.AST:
        self.generic_visit(node)
        new = SWAP_BOOL[type(node.op)]
        if self._site(node, f"{type(node.op).__name__} -> {new.__name__}"):
            node.op = new()
        return node

    def visit_UnaryOp(self, node: ast.UnaryOp) -> ast.AST:
        self.generic_visit(node)
        droppable = isinstance(node.op, ast.Not | ast.USub | ast.Invert)
        if droppable and self._site(node, f"drop {type(node.op).__name__}"):
            return node.operand
        return node

    def visit_Constant(self, node: ast.Constant) -> ast.AST:
        value = node.value
        if isinstance(value, bool):
            if self._site(node, f"{value} -> {not value}"):
                return ast.Constant(not value)
        elif isinstance(value, int | float):
            new = value + 1
            if self._site(node, f"{value!r} -> {new!r}"):
                return ast.Constant(new)
        return node

    def visit_Expr(self, node: ast.Expr) -> ast.AST:
        if isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            return node  # docstring
        return self.generic_visit(node)


def mutation_sites(tree: ast.Module) -> list[Mutant]:
    """All mutation sites of a module, in the order `mutated_source` numbers them."""
    mutator = _Mutator()
    mutator.visit(copy.deepcopy(tree))
    return mutator.sites


def mutated_source(tree: ast.Module, index: int) -> str:
    """The module's source with exactly site `index` mutated."""
    mutated = _Mutator(index).visit(copy.deepcopy(tree))
    return ast.unparse(ast.fix_missing_locations(mutated))


def _child(scratch: Path, tests: list[str]) -> None:
    """Runs in the forked child: import the scratch copy's packages and run the tests."""
    import pytest

    os.chdir(scratch)
    sys.path.insert(0, str(scratch))
    sys.dont_write_bytecode = True
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    code = pytest.main(["-x", "-q", "-p", "no:cacheprovider", *tests])
    os._exit(int(code))


def run_tests(scratch: Path, tests: list[str], timeout_s: float) -> tuple[str, float]:
    """Fork, run the tests, and return ('killed' | 'survived' | 'timeout', seconds)."""
    start = time.perf_counter()
    pid = os.fork()
    if pid == 0:
        os.setpgid(0, 0)
        _child(scratch, tests)
    while time.perf_counter() - start < timeout_s:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            code = os.waitstatus_to_exitcode(status)
            return ("survived" if code == 0 else "killed"), time.perf_counter() - start
        time.sleep(0.05)
    os.killpg(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    return "timeout", time.perf_counter() - start


def make_scratch(scratch: Path) -> None:
    """A copy of the packages, tests and fixtures the tests read; no bytecode caches."""
    if scratch.exists():
        shutil.rmtree(scratch)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in ("leader", "synth", "tests", "fixtures", "datasets"):
        shutil.copytree(ROOT / name, scratch / name, ignore=ignore)
    shutil.copy(ROOT / "pyproject.toml", scratch / "pyproject.toml")


def _module_files(target: str) -> list[Path]:
    path = ROOT / target
    return sorted(path.glob("*.py")) if path.is_dir() else [path]


def mutate_module(path: Path, scratch: Path, tests: list[str], timeout_s: float,
                  previous: dict[int, str] | None = None, every: int = 1) -> list[Mutant]:
    """Run the mutants of one module (only the survivors in `previous`, when given);
    the scratch copy is restored afterwards."""
    from tqdm import tqdm

    rel = path.relative_to(ROOT)
    original = path.read_text()
    tree = ast.parse(original)
    sites = mutation_sites(tree)
    if every > 1:  # a deterministic sample: every k-th site
        sites = sites[::every]
    todo = [s for s in sites if previous is None or s.index in previous]
    for site in sites:
        if site not in todo:
            site.verdict = previous.get(site.index, "killed") if previous is not None else ""
    try:
        for site in tqdm(todo, desc=str(rel), unit="mutant"):
            (scratch / rel).write_text(mutated_source(tree, site.index))
            site.verdict, site.seconds = run_tests(scratch, tests, timeout_s)
            tqdm.write(f"{rel}:{site.index} line {site.line} {site.what}: {site.verdict}")
    finally:
        (scratch / rel).write_text(original)
    return sites


def _preimport() -> None:
    """Heavy imports done once in the parent so that each forked child starts warm."""
    import h5py  # noqa: F401
    import hypothesis  # noqa: F401
    import numpy  # noqa: F401
    import pytest  # noqa: F401
    import scipy.spatial.transform  # noqa: F401
    import torch

    torch.set_num_threads(1)


def _summary(name: str, sites: list[Mutant]) -> dict:
    killed = sum(s.verdict in ("killed", "timeout") for s in sites)
    survivors = [asdict(s) for s in sites if s.verdict == "survived"]
    rate = killed / len(sites) if sites else 1.0
    return {"module": name, "mutants": len(sites), "killed": killed, "rate": rate,
            "survivors": survivors}  # fmt: skip


def _previous_verdicts(report: Path) -> dict[str, dict[int, str]]:
    """module -> {index: 'survived'} of its survivors (every other site ran was killed)."""
    return {entry["module"]: {s["index"]: "survived" for s in entry["survivors"]}
            for entry in json.loads(report.read_text())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("target", help="a module file or a package directory")
    parser.add_argument("--tests", nargs="+", required=True, help="the covering test files")
    parser.add_argument("--out", type=Path, default=Path("/tmp/leader-mutation"))
    parser.add_argument("--timeout", type=float, default=0.0, help="per mutant; 0: 5x baseline")
    parser.add_argument("--only", type=Path, help="a previous report: rerun its survivors only")
    parser.add_argument("--every", type=int, default=1, help="sample every k-th site only")
    args = parser.parse_args()
    os.environ["HYPOTHESIS_PROFILE"] = "mutation"  # ci examples, no shrinking
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _preimport()
    scratch = args.out / "repo"
    make_scratch(scratch)
    verdict, baseline_s = run_tests(scratch, args.tests, 600)
    if verdict != "survived":
        sys.exit(f"the unmutated tests do not pass ({verdict}); fix them first")
    timeout_s = args.timeout or max(10.0, 5 * baseline_s)
    previous = _previous_verdicts(args.only) if args.only else {}
    report = []
    for path in _module_files(args.target):
        name = str(path.relative_to(ROOT))
        sites = mutate_module(path, scratch, args.tests, timeout_s, previous.get(name),
                              args.every)
        report.append(_summary(name, sites))
        print(f"{name}: {report[-1]['killed']}/{len(sites)} killed", flush=True)
        # written after every module, so a long package run can be read while it goes on
        stem = args.target.strip("/").replace("/", "_")
        (args.out / f"{stem}.json").write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
