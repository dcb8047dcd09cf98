"""The benchmarks' (and notebook 02's) name for the grasp-fitting helpers, which live in the library now:
:mod:`retarget.refinement.baseline` (fit, back off, close fingers, settle), :mod:`retarget.refinement.dexmv`
(the DexMV capture's poses, gravity and frame fit) and :mod:`retarget.refinement.gripper` (the test gripper)."""
from retarget.refinement.baseline import *  # noqa: F401,F403
from retarget.refinement.baseline import expand_clipped as _expand  # noqa: F401
from retarget.refinement.dexmv import *  # noqa: F401,F403
from retarget.refinement.gripper import *  # noqa: F401,F403
