"""Robot hands: loading (URDF/MJCF), couplings, descriptions, built-in hands."""
from .coupling import Coupling, MimicRelation
from .hand import Hand, load_urdf

__all__ = ["Hand", "load_urdf", "Coupling", "MimicRelation"]
