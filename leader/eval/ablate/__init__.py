"""``leader ablate``: the paper's ablation and robustness tables on any dataset."""

from leader.eval.ablate.runner import AblationResult, run_ablation
from leader.eval.ablate.setting import FULL, QUICK, StudySetting
from leader.eval.ablate.studies import STUDIES

__all__ = ["FULL", "QUICK", "STUDIES", "AblationResult", "StudySetting", "run_ablation"]
