"""Studies of the mapping: human grasps (manifests), the per-grasp pipeline map -> [refine] -> validate, the
mapping-rule study (hands × rules × grasps) with its tables and plots."""
from .grasps import GraspInput, GraspInputError, load_grasps
from .pipeline import GraspPipeline, PipelineOptions
from .study import PAPER_REFERENCE, StudyResult, aggregate, run_study

__all__ = ["GraspInput", "GraspInputError", "load_grasps", "GraspPipeline", "PipelineOptions", "run_study",
           "StudyResult", "aggregate", "PAPER_REFERENCE"]
