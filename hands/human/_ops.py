"""Two array back-ends for the hand geometry, so each formula is written once.

The human-hand geometry (palm frame, digit chains) is written against a tiny set of operations. With
:data:`NP` it runs on NumPy batches (vectors are arrays ``(..., 3)``, scalars ``(..., 1)`` so that
``scalar * vector`` broadcasts); with :data:`CA` it builds CasADi SX expressions (vectors ``(3, 1)``,
scalars ``(1, 1)``), from which the fitter takes exact Jacobians. The same source therefore gives the
forward kinematics users evaluate and the derivatives the solver uses.
"""
from __future__ import annotations

import casadi as ca
import numpy as np


class _Ops:
    """What both back-ends derive from their primitives (``sqrt``, ``dot``)."""

    def norm(self, a):
        return self.sqrt(self.dot(a, a))

    def unit(self, a):
        return a / self.norm(a)


class _NumpyOps(_Ops):
    name = "numpy"
    sin, cos, sqrt, atan2, arcsin = staticmethod(np.sin), staticmethod(np.cos), staticmethod(np.sqrt), \
        staticmethod(np.arctan2), staticmethod(np.arcsin)
    cross = staticmethod(np.cross)

    @staticmethod
    def vec(x, y, z):
        return np.concatenate(np.broadcast_arrays(x, y, z), axis=-1)

    @staticmethod
    def comp(v, i):
        return v[..., i:i + 1]

    @staticmethod
    def dot(a, b):
        return np.sum(a * b, axis=-1, keepdims=True)


class _CasadiOps(_Ops):
    name = "casadi"
    sin, cos, sqrt, atan2, arcsin = staticmethod(ca.sin), staticmethod(ca.cos), staticmethod(ca.sqrt), \
        staticmethod(ca.atan2), staticmethod(ca.asin)
    dot, cross = staticmethod(ca.dot), staticmethod(ca.cross)

    @staticmethod
    def vec(x, y, z):
        return ca.vertcat(x, y, z)

    @staticmethod
    def comp(v, i):
        return v[i]


NP = _NumpyOps()
CA = _CasadiOps()
