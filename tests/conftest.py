"""Shared test configuration: hypothesis profiles, the shared-data switch and the split of the
suite over pytest-xdist workers (`tools/test.sh` runs two)."""

from __future__ import annotations

import fcntl
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, settings

# "ci": fixed seed (derandomized), enough examples to mean something on 2 cores.
settings.register_profile(
    "ci",
    derandomize=True,
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    print_blob=True,
)
# "mutation" (tools/mutation.py): the ci examples, but a failure is not shrunk and nothing is
# stored, so a killed mutant costs one failing example, not minutes of shrinking.
settings.register_profile(
    "mutation",
    parent=settings.get_profile("ci"),
    phases=[Phase.explicit, Phase.reuse, Phase.generate],
    database=None,
)
settings.register_profile("dev", max_examples=10, deadline=None)
settings.register_profile("thorough", max_examples=300, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"


@pytest.fixture(scope="session")
def fixtures_dir() -> Path:
    return FIXTURES


@pytest.fixture(scope="session")
def shared_ground_truth() -> Path:
    """Root of the real SGLoc ground-truth files; only set by .ci/run when they exist."""
    root = os.environ.get("LEADER_SHARED_DATA")
    if not root:
        pytest.skip("LEADER_SHARED_DATA is not set (real ground-truth files not available)")
    path = Path(root)
    assert path.is_dir(), f"LEADER_SHARED_DATA={root} is not a directory"
    return path


@pytest.fixture(scope="session")
def convergence_run(tmp_path_factory):
    """(root, SeedRun) of tests/test_convergence.py's first seed, trained once per session:
    its trained network is also the Spatial Transformation + TRR variant of the ablation
    trend test (tests/test_ablate.py), which checks that it was trained that way."""
    from tests.test_convergence import SEEDS, run_seed

    root = tmp_path_factory.mktemp("convergence")
    return root, run_seed(root, SEEDS[0])


@contextmanager
def _exclusive(lock_path: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``lock_path`` (shared by every xdist worker of the run)."""
    with open(lock_path, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


@pytest.fixture(scope="session")
def trend_variants(tmp_path_factory) -> dict[str, Path]:
    """The Cartesian + TRR and ST + mean-loss checkpoints of the ablation trend test, trained
    once per run. Under xdist they live in the run's shared temporary folder: the worker that
    asks first trains them (its own test does, beside the worker that trains the convergence
    run), and the trend test's worker waits on the lock and reads them."""
    from leader.io import atomic_write_text
    from tests.test_ablate import train_trend_variants

    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    out, done = shared / "trend-variants", shared / "trend-variants.json"
    with _exclusive(shared / "trend-variants.lock"):
        if not done.is_file():
            paths = train_trend_variants(out)
            atomic_write_text(done, json.dumps({k: str(v) for k, v in paths.items()}))
    return {k: Path(v) for k, v in json.loads(done.read_text()).items()}


# --- pytest-xdist: two workers on two cores (tools/test.sh) ---

# Tests that share a session-trained run, by the fixture that trains it: each group runs on one
# worker, so the run is trained once, and the two runs train side by side.
SHARED_RUN_GROUPS = {"convergence_run": "convergence", "trend_variants": "trend-variants"}


def pytest_configure(config: pytest.Config) -> None:
    """In an xdist worker, give torch its share of the cores: two workers of two threads each
    on two cores would oversubscribe them. Spawned processes inherit OMP_NUM_THREADS."""
    workers = os.environ.get("PYTEST_XDIST_WORKER_COUNT")
    if not workers:
        return
    threads = max(1, len(os.sched_getaffinity(0)) // int(workers))
    os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    import torch

    torch.set_num_threads(int(os.environ["OMP_NUM_THREADS"]))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Each test that uses a shared run joins the group of the first such fixture it uses;
    tests that need both runs go last, so their worker first runs what needs only its own."""
    for item in items:
        names = getattr(item, "fixturenames", ())
        group = next((g for f, g in SHARED_RUN_GROUPS.items() if f in names), None)
        if group:
            item.add_marker(pytest.mark.xdist_group(group))
    items.sort(key=lambda item: all(f in getattr(item, "fixturenames", ())
                                    for f in SHARED_RUN_GROUPS))


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config: pytest.Config, log):
    """With ``--dist loadgroup``: each xdist group is one unit of work, sent out first (the
    convergence run is the suite's longest chain), and every other test goes with its file,
    so that module fixtures are built once."""
    if config.getvalue("dist") != "loadgroup":
        return None
    from xdist.scheduler import LoadGroupScheduling

    class GroupsFirstThenFiles(LoadGroupScheduling):
        def __init__(self, config: pytest.Config, log=None) -> None:
            super().__init__(config, log)
            self.groups: set[str] = set()

        def _split_scope(self, nodeid: str) -> str:
            scope = super()._split_scope(nodeid)  # the group's name, or the nodeid itself
            if scope == nodeid:
                return nodeid.split("::", 1)[0]
            self.groups.add(scope)
            return scope

        def _assign_work_unit(self, node) -> None:
            for scope in [s for s in self.workqueue if s in self.groups]:
                self.workqueue.move_to_end(scope, last=False)
            super()._assign_work_unit(node)

    return GroupsFirstThenFiles(config, log)
