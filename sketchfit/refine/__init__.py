"""Pose refinement seeded from retrieval: an objective built from the sketch, and methods as
sequences of stages (the paper's particle swarm, gradient polish) that a researcher extends
by writing one stage."""

from __future__ import annotations

from .depth import Alternative, depth_alternatives
from .objective import Fitness, SketchObjective, free_mask
from .pipeline import Hold, RefineConfig, RefineResult, refine
from .polish import Polish, warm_up
from .prior import PosePrior, pose_prior
from .pso import PSO
from .registry import METHODS, STAGES, register_method, register_stage
from .stage import ChamferObjective, Objective, Seeds, Stage, StageResult, takes_placement
from .watch import FitWatch, Progress, Stopped

__all__ = ["METHODS", "PSO", "Alternative", "ChamferObjective", "Objective", "FitWatch", "Fitness", "Hold", "Polish", "PosePrior", "Progress", "RefineConfig", "RefineResult", "Seeds", "SketchObjective",
           "STAGES", "Stage", "StageResult", "Stopped", "depth_alternatives", "free_mask", "pose_prior", "refine",
           "register_method", "register_stage", "takes_placement", "warm_up"]
