"""The human joint-angle vector theta_H: names, signs, zeros and anatomical limits, angle by angle.

The joint-space linear mapping q_R = M . theta_H is built on this vector: its names and order are
stable. All angles are in radians and are defined geometrically from the 21 keypoints in the palm frame
of :mod:`hands.human.frames` (palmar normal nu, radial axis l, distal axis d, from the palm centre,
the index/middle/ring MCPs and the wrist); :func:`hands.human.k2j` computes them and
:class:`hands.human.HumanHandModel` is parametrised by them, with the same definitions.

Fingers f in (index, middle, ring, pinky); q1 = p_pip - p_mcp, q2 = p_dip - p_pip, q3 = p_tip - p_dip.

``f_mcp_abduction``
    azimuth of q1 in the palm plane, measured from d. Positive = away from the middle finger: towards
    the thumb (radial) for index and middle, towards the little-finger side (ulnar) for ring and pinky.
    Zero = the proximal phalanx parallel to d (fingers parallel, as in a robot hand's zero pose).
``f_mcp_flexion``
    elevation of q1 out of the palm plane towards the palm (towards nu). Positive = flexion, negative =
    hyperextension, zero = in the palm plane. Abduction is unobservable at 90 deg flexion.
``f_pip_flexion``, ``f_dip_flexion``
    signed angle from q1 to q2 (from q2 to q3) in the finger's flexion plane, the plane of q1 and the
    direction in which MCP flexion moves q1. Positive = flexion towards the palm, zero = straight.

Thumb; q0 = p_thumb_mcp - p_thumb_cmc (metacarpal), q1 = p_thumb_ip - p_thumb_mcp, q2 = tip - ip.

``thumb_cmc_abduction``
    elevation of q0 out of the palm plane towards the palm (palmar abduction). Positive = the thumb in
    front of the palm, zero = metacarpal in the palm plane.
``thumb_cmc_flexion``
    azimuth of q0 in the palm plane, measured from d, positive towards the ulnar side (across the palm).
    Zero = metacarpal parallel to d; a thumb spread away from the index (radial abduction) has
    negative flexion, so values around -40 deg are usual in an open hand.
``thumb_mcp_abduction``
    elevation of q1 out of the thumb's flexion plane (the plane of q0 and g0, g0 being the direction in
    which CMC flexion moves q0) towards k0, the palmar normal tilted with the metacarpal. Positive =
    palmar. Zero = q1 in the flexion plane.
``thumb_mcp_flexion``
    azimuth of q1 from q0 in the thumb's flexion plane, positive = towards g0 (flexion, across the
    palm), zero = in line with the metacarpal.
``thumb_ip_flexion``
    signed angle from q1 to q2 in the proximal phalanx's flexion plane, positive = flexion.

Limits: active ranges of motion of an adult hand, rounded from the clinical tables (AAOS / Hume et al.
1990: MCP flexion 90, hyperextension 20-45; PIP 100-110; DIP 80-90, hyperextension 10-20; thumb MCP
flexion 50-60; IP 80, hyperextension 20-35), widened by about 10 deg where the keypoint-based angles
are offset from the clinical ones (abduction and the thumb's CMC are measured here from the palm's
distal axis, not from an anatomical neutral).
"""
from __future__ import annotations

import numpy as np

FINGERS4: tuple[str, ...] = ("index", "middle", "ring", "pinky")

K2J_ANGLE_NAMES: tuple[str, ...] = (
    "thumb_cmc_abduction", "thumb_cmc_flexion", "thumb_mcp_abduction", "thumb_mcp_flexion", "thumb_ip_flexion",
) + tuple(f"{f}_{j}" for f in FINGERS4 for j in ("mcp_abduction", "mcp_flexion", "pip_flexion", "dip_flexion"))
ANGLE_INDEX: dict[str, int] = {n: i for i, n in enumerate(K2J_ANGLE_NAMES)}
N_ANGLES = len(K2J_ANGLE_NAMES)

# +1: positive abduction is radial (towards the thumb); -1: ulnar. "Away from the middle finger".
ABDUCTION_SIGN: dict[str, float] = {"index": 1.0, "middle": 1.0, "ring": -1.0, "pinky": -1.0}

_LIMITS_DEG: dict[str, tuple[float, float]] = {
    "thumb_cmc_abduction": (-20.0, 80.0),
    "thumb_cmc_flexion": (-90.0, 30.0),
    "thumb_mcp_abduction": (-30.0, 30.0),
    "thumb_mcp_flexion": (-30.0, 80.0),
    "thumb_ip_flexion": (-35.0, 90.0),
    "index_mcp_abduction": (-25.0, 35.0),
    "middle_mcp_abduction": (-25.0, 25.0),
    "ring_mcp_abduction": (-25.0, 30.0),
    "pinky_mcp_abduction": (-25.0, 45.0),
}
for _f in FINGERS4:
    _LIMITS_DEG.setdefault(f"{_f}_mcp_flexion", (-45.0, 100.0))
    _LIMITS_DEG.setdefault(f"{_f}_pip_flexion", (-15.0, 115.0))
    _LIMITS_DEG.setdefault(f"{_f}_dip_flexion", (-25.0, 95.0))

ANGLE_LIMITS_DEG: np.ndarray = np.array([_LIMITS_DEG[n] for n in K2J_ANGLE_NAMES])
ANGLE_LIMITS: np.ndarray = np.deg2rad(ANGLE_LIMITS_DEG)
ANGLE_LIMITS_DEG.setflags(write=False)
ANGLE_LIMITS.setflags(write=False)

# The parametrisation's principal domain (not anatomy): abductions and elevations within +-90 deg keep
# a bone direction's (azimuth, elevation) pair unique, the other angles within +-180 deg. The fitter
# bounds its angles to this domain so that it cannot wander to an equivalent mirrored configuration
# (abduction + 180, flexion 180 - flexion); the anatomical limits above are only reported.
_DOMAIN_DEG: dict[str, tuple[float, float]] = {n: (-180.0, 180.0) for n in K2J_ANGLE_NAMES}
for _n in ("thumb_cmc_abduction", "thumb_mcp_abduction") + tuple(f"{f}_mcp_abduction" for f in FINGERS4):
    _DOMAIN_DEG[_n] = (-90.0, 90.0)
ANGLE_DOMAIN: np.ndarray = np.deg2rad(np.array([_DOMAIN_DEG[n] for n in K2J_ANGLE_NAMES]))
ANGLE_DOMAIN.setflags(write=False)
