"""Annotation datasets at scale: human grasps × hands × rules, mapped and validated, as Parquet shards
(schema in :mod:`.schema`), split by object, resumable, on a local process pool or Ray."""
from .build import BuildReport, DatasetError, build_dataset, info, read_annotations
from .schema import arrow_schema
from .split import split_objects

__all__ = ["build_dataset", "BuildReport", "DatasetError", "info", "read_annotations", "arrow_schema",
           "split_objects"]
