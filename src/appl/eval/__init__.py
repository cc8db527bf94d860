"""Evaluation harness: policies x worlds x trials in parallel (local processes or Ray), statistics as in the
APPL papers' tables, Markdown/PNG reports, and the `appl evaluate|report|compare` commands."""

from appl.eval.protocols import (
    PROTOCOLS,
    EvalError,
    Protocol,
    barn_score,
    episode_config,
    get_protocol,
    trial_time,
)
from appl.eval.runner import COLUMNS, evaluate, read_rows, trial_seed
from appl.eval.stats import normalised_times, relative_improvement, summarize, welch, worse_matrix
from appl.policies.registry import PolicySpec, build_policy, fixed_spec, parse_policy_arg, register_policy_kind

__all__ = [
    "COLUMNS", "PROTOCOLS", "EvalError", "PolicySpec", "Protocol", "barn_score", "build_policy", "episode_config",
    "evaluate", "fixed_spec", "get_protocol", "normalised_times", "parse_policy_arg", "read_rows",
    "register_policy_kind", "relative_improvement", "summarize", "trial_seed", "trial_time", "welch", "worse_matrix",
]
