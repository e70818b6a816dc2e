"""Dataset validation (``leader check``): a registry of checks over a dataset copy, each
returning typed findings (``Severity`` info / warning / error)."""

from leader.check.findings import CheckReport, Finding, Severity
from leader.check.inventory import CheckConfig
from leader.check.runner import DATASET_CHECKS, SEQUENCE_CHECKS, run_check

__all__ = ["DATASET_CHECKS", "SEQUENCE_CHECKS", "CheckConfig", "CheckReport", "Finding",
           "Severity", "run_check"]
