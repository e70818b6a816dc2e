"""Shared test configuration: hypothesis profiles and the shared-data switch."""

from __future__ import annotations

import os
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
