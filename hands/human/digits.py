"""The digit chains of the human hand, forward (angles -> keypoints) and the shared direction frames.

Each digit is a chain that bends in one plane, continuing the flexion of its base joint, with an
abduction at its base (and, for the thumb, one more at its MCP). Angles are those of
:mod:`hands.human.angles`. Both the model's forward kinematics and K2J (the inverse, from keypoints)
build their frames with :func:`direction_frame`, so K2J on the model's own keypoints recovers the
model's angles exactly.
"""
from __future__ import annotations


def direction_frame(ops, f, s, n, az, el):
    """(u, g, k): a bone direction from azimuth/elevation in a base frame, and its two normals.

    h = cos(az) f + sin(az) s          (heading, in the plane of f and s)
    u = cos(el) h + sin(el) n          (the bone direction)
    k = cos(el) n - sin(el) h          (= du/d(el): where increasing elevation moves u)
    g = k x u                          (completes the frame; for a right-handed (f, s, n) it is du/d(az)
                                        normalised, for a left-handed one its opposite)
    """
    h = ops.cos(az) * f + ops.sin(az) * s
    u = ops.cos(el) * h + ops.sin(el) * n
    k = ops.cos(el) * n - ops.sin(el) * h
    g = ops.cross(k, u)
    return u, g, k


def finger_chain(ops, palm, p_mcp, sign, abduction, mcp, pip, dip, lengths):
    """Keypoints (PIP, DIP, tip) of a finger from its MCP position and its four angles.

    palm = (p_palm, nu, l, d) from :func:`hands.human.frames.palm_frame`; ``sign`` is +1 when positive
    abduction is radial (index, middle), -1 when ulnar (ring, pinky); ``lengths`` = (proximal, middle,
    distal) phalanx lengths. The proximal phalanx points along u1 (azimuth sign*abduction from d towards
    l, elevation mcp towards nu); PIP and DIP flexion rotate further in the plane of u1 and k1.
    """
    _, nu, l, d = palm
    u1, _, k1 = direction_frame(ops, d, l, nu, sign * abduction, mcp)
    a2, a3 = pip, pip + dip
    u2 = ops.cos(a2) * u1 + ops.sin(a2) * k1
    u3 = ops.cos(a3) * u1 + ops.sin(a3) * k1
    p_pip = p_mcp + lengths[0] * u1
    p_dip = p_pip + lengths[1] * u2
    p_tip = p_dip + lengths[2] * u3
    return p_pip, p_dip, p_tip


def thumb_frames(ops, palm, cmc_abduction, cmc_flexion, mcp_abduction, mcp_flexion):
    """The thumb's metacarpal frame (u0, g0, k0) and proximal-phalanx frame (u1, g1, k1).

    The metacarpal u0 has azimuth -cmc_flexion from d towards l (flexion carries it across the palm,
    towards ulnar) and elevation cmc_abduction towards nu (palmar abduction). g0 is the direction in
    which cmc flexion moves u0; the thumb's MCP and IP flex in the plane (u0, g0), and the MCP abducts
    out of it towards k0.
    """
    _, nu, l, d = palm
    u0, g0, k0 = direction_frame(ops, d, l, nu, -cmc_flexion, cmc_abduction)
    u1, g1, k1 = direction_frame(ops, u0, g0, k0, mcp_flexion, mcp_abduction)
    return (u0, g0, k0), (u1, g1, k1)


def thumb_chain(ops, palm, p_cmc, angles, lengths):
    """Keypoints (MCP, IP, tip) of the thumb from its CMC position and its five angles.

    ``angles`` = (cmc_abduction, cmc_flexion, mcp_abduction, mcp_flexion, ip_flexion); ``lengths`` =
    (metacarpal, proximal, distal).
    """
    cmc_abd, cmc_flex, mcp_abd, mcp_flex, ip_flex = angles
    (u0, _, _), (u1, g1, _) = thumb_frames(ops, palm, cmc_abd, cmc_flex, mcp_abd, mcp_flex)
    u2 = ops.cos(ip_flex) * u1 + ops.sin(ip_flex) * g1
    p_mcp = p_cmc + lengths[0] * u0
    p_ip = p_mcp + lengths[1] * u1
    p_tip = p_ip + lengths[2] * u2
    return p_mcp, p_ip, p_tip
