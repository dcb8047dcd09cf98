"""The former home of the objects' convex parts, now :mod:`transfer.parts` (one object type, :mod:`transfer.objects`).

The old names stay for one release: ``load_object`` is :func:`transfer.parts.convex_decomposition` (it also takes a
ToolObject), ``ObjectGeometry`` is :class:`transfer.parts.ConvexDecomposition` and ``ObjectInputError`` is
:class:`transfer.errors.ObjectError`, the one error of bad objects.
"""
from transfer.errors import ObjectError as ObjectInputError
from transfer.parts import (
    COACD_THRESHOLD,
    MAX_EXTENT_M,
    MIN_VOLUME_M3,
    VHACD_SIBLING,
    coacd_parts,
    mass_properties_per_density,
)
from transfer.parts import ConvexDecomposition as ObjectGeometry
from transfer.parts import convex_decomposition as load_object

__all__ = ["COACD_THRESHOLD", "MAX_EXTENT_M", "MIN_VOLUME_M3", "VHACD_SIBLING", "ObjectGeometry", "ObjectInputError",
           "coacd_parts", "load_object", "mass_properties_per_density"]
