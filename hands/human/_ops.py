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


class _NumpyOps:
    name = "numpy"
    sin, cos, sqrt, atan2, arcsin = staticmethod(np.sin), staticmethod(np.cos), staticmethod(np.sqrt), \
        staticmethod(np.arctan2), staticmethod(np.arcsin)

    @staticmethod
    def vec(x, y, z):
        return np.concatenate(np.broadcast_arrays(x, y, z), axis=-1)

    @staticmethod
    def comp(v, i):
        return v[..., i:i + 1]

    @staticmethod
    def dot(a, b):
        return np.sum(a * b, axis=-1, keepdims=True)

    @staticmethod
    def cross(a, b):
        return np.cross(a, b)

    def norm(self, a):
        return np.sqrt(self.dot(a, a))

    def unit(self, a):
        return a / self.norm(a)


class _CasadiOps:
    name = "casadi"
    sin, cos, sqrt, atan2, arcsin = staticmethod(ca.sin), staticmethod(ca.cos), staticmethod(ca.sqrt), \
        staticmethod(ca.atan2), staticmethod(ca.asin)

    @staticmethod
    def vec(x, y, z):
        return ca.vertcat(x, y, z)

    @staticmethod
    def comp(v, i):
        return v[i]

    @staticmethod
    def dot(a, b):
        return ca.dot(a, b)

    @staticmethod
    def cross(a, b):
        return ca.cross(a, b)

    def norm(self, a):
        return ca.sqrt(ca.dot(a, a))

    def unit(self, a):
        return a / self.norm(a)


NP = _NumpyOps()
CA = _CasadiOps()
