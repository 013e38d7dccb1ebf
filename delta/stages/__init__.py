"""Pipeline stages: the :class:`Stage` contract and the built-in stages.

=====================  ==========================  ==========================
slot                   LLM stage                   offline counterpart
=====================  ==========================  ==========================
domain_generation      :class:`DomainGeneration`   :class:`BuiltinDomain`
scene_graph_pruning    :class:`SceneGraphPruning`  :class:`RelevancePruning`
problem_generation     :class:`ProblemGeneration`  :class:`CompileProblem`,
                                                   :class:`TaskProblem`
goal_decomposition     :class:`GoalDecomposition`  :class:`AutoDecomposition`,
                                                   :class:`NoDecomposition`,
                                                   :class:`TaskDecomposition`
autoregressive_planning                            :class:`AutoregressivePlanning`
=====================  ==========================  ==========================
"""

from delta.stages.base import CheckFailure, LLMAttempt, Stage, StageContext, StageSpec, check_stage
from delta.stages.decomposition import (
    AutoDecomposition,
    DecompositionOutput,
    GoalDecomposition,
    NoDecomposition,
)
from delta.stages.domain import BuiltinDomain, DomainGeneration, DomainOutput
from delta.stages.planning import AutoregressivePlanning, PlanningOutput, SubPlanRecord
from delta.stages.problem import CompileProblem, ProblemGeneration, ProblemOutput
from delta.stages.pruning import PruningOutput, RelevancePruning, SceneGraphPruning
from delta.stages.reference import TaskDecomposition, TaskProblem

__all__ = [
    "AutoDecomposition",
    "AutoregressivePlanning",
    "BuiltinDomain",
    "CheckFailure",
    "CompileProblem",
    "DecompositionOutput",
    "DomainGeneration",
    "DomainOutput",
    "GoalDecomposition",
    "LLMAttempt",
    "NoDecomposition",
    "PlanningOutput",
    "ProblemGeneration",
    "ProblemOutput",
    "PruningOutput",
    "RelevancePruning",
    "SceneGraphPruning",
    "Stage",
    "StageContext",
    "StageSpec",
    "SubPlanRecord",
    "TaskDecomposition",
    "TaskProblem",
    "check_stage",
]
