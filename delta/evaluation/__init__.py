"""Evaluation: run methods over domains x scenes x trials, store the records, report.

::

    from delta.evaluation import run_experiment, write_report

    run_experiment(methods=["delta", "llm+p"], domains=["laundry"], trials=2,
                   model="simulated", budget_expansions=20_000, out="runs/study")
    write_report("runs/study", html=True)

The study's plan goes to ``experiment.json`` before the first trial, every
trial's record to ``results.jsonl`` as it ends; ``resume_experiment`` runs
the planned trials not recorded yet.  Trials run in local worker processes
or as Ray tasks (``executor="ray"``).  See ``docs/evaluation.md``.
"""

from delta.evaluation.report import Report, write_report
from delta.evaluation.runner import (
    DELTA_METHODS,
    METHODS,
    TIMING_FIELDS,
    EvalConfig,
    ExperimentResult,
    TrialSpec,
    build_pipeline,
    comparable,
    compute_optimal,
    plan_trials,
    resume_experiment,
    run_experiment,
    run_trial,
)
from delta.evaluation.simulated import FAILURE_KINDS, STAGE_FAILURES, SimulatedLLM
from delta.evaluation.store import RETRY_OUTCOMES, ResultsStore, trial_key
from delta.evaluation.study import StudySettings

__all__ = [
    "DELTA_METHODS",
    "FAILURE_KINDS",
    "METHODS",
    "RETRY_OUTCOMES",
    "STAGE_FAILURES",
    "TIMING_FIELDS",
    "EvalConfig",
    "ExperimentResult",
    "Report",
    "ResultsStore",
    "SimulatedLLM",
    "StudySettings",
    "TrialSpec",
    "build_pipeline",
    "comparable",
    "compute_optimal",
    "plan_trials",
    "resume_experiment",
    "run_experiment",
    "run_trial",
    "trial_key",
    "write_report",
]
