"""Grasp validation: contacts, force closure, penetration, self-collision, reports (MuJoCo checks beside)."""
from .force_closure import ForceClosureBatch, ForceClosureResult, force_closure, force_closure_batch

__all__ = ["force_closure", "force_closure_batch", "ForceClosureResult", "ForceClosureBatch"]
