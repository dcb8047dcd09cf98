"""Self-collision rule: joint-stop exclusion, depth tolerance, reported exclusions (synthetic + real LEAP/Shadow).

The synthetic hand has analytic answers (sphere-sphere depths are exact in Coal). Every test here fails with the
checker before the joint-stop rule and the depth tolerance (reproduced as ``depth_tolerance_m=0,
stop_depth_max_m=0``), which is checked alongside."""
from __future__ import annotations

import numpy as np
import pytest

from _validation_support import PROBE_URDF
from conftest import shared_path
from hands.robot import load_urdf
from retarget.validation.errors import ValidationInputError
from retarget.validation.self_collision import SelfCollisionChecker, rest_configuration

R = 0.01  # every sphere's radius
L = 0.03  # tip sphere centre from its joint


def _stopper(P, theta_limit: float, overlap: float, side: float):
    """Centre of a base sphere that the tip (on a joint at P, rotating about y) overlaps by ``overlap`` at
    ``theta_limit``: placed on the tip's circle, beyond the limit by the angle whose chord is 2R - overlap."""
    delta = 2 * np.arcsin((2 * R - overlap) / (2 * L))
    t = theta_limit + side * delta
    return np.array(P) + L * np.array([np.sin(t), 0.0, np.cos(t)])


# chain A: a1 (abduction, about x) -> bracket -> a2 (flexion, about y, [-1.2, 1.2]); its tip meets a base
#   stopper 2 mm deep at a2's lower limit only: a joint stop.
# chain B: the same build, 8 mm deep at b2's upper limit: deeper than a stop, a real intrusion.
# chain C: c1, c2 (about y, [0, 1]) in series; its tip reaches a base stopper (3 mm) only with both flexed.
PA, PB, OC = (0.0, 0.0, 0.06), (-0.1, 0.0, 0.06), (0.1, 0.0, 0.0)
SA = _stopper(PA, -1.2, 0.002, -1)
SB = _stopper(PB, 1.2, 0.008, +1)
TIP_C_11 = np.array(OC) + L * np.array([np.sin(1.0) + np.sin(2.0), 0.0, np.cos(1.0) + np.cos(2.0)])
SC = TIP_C_11 + np.array([0.0, 0.0, -(2 * R - 0.003)])


def _sphere(c):
    return f'<collision><origin xyz="{c[0]:.9f} {c[1]:.9f} {c[2]:.9f}"/><geometry><sphere radius="{R}"/></geometry></collision>'


def _rev(name, parent, child, xyz, axis, lo, hi):
    return (f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}"/><axis xyz="{axis}"/>'
            f'<limit lower="{lo}" upper="{hi}" effort="1" velocity="1"/></joint>')


STOP_URDF = f"""<robot name="stops">
  <link name="base"><collision><geometry><box size="0.02 0.02 0.02"/></geometry></collision>
    {_sphere(SA)}{_sphere(SB)}{_sphere(SC)}</link>
  <link name="a_bracket"/><link name="a_tip">{_sphere((0, 0, L))}</link>
  <link name="b_bracket"/><link name="b_tip">{_sphere((0, 0, L))}</link>
  <link name="c_mid"/><link name="c_tip">{_sphere((0, 0, L))}</link>
  {_rev("a1", "base", "a_bracket", (0, 0, 0.05), "1 0 0", -0.3, 0.3)}
  {_rev("a2", "a_bracket", "a_tip", (0, 0, 0.01), "0 1 0", -1.2, 1.2)}
  {_rev("b1", "base", "b_bracket", (-0.1, 0, 0.05), "1 0 0", -0.3, 0.3)}
  {_rev("b2", "b_bracket", "b_tip", (0, 0, 0.01), "0 1 0", -1.2, 1.2)}
  {_rev("c1", "base", "c_mid", OC, "0 1 0", 0.0, 1.0)}
  {_rev("c2", "c_mid", "c_tip", (0, 0, L), "0 1 0", 0.0, 1.0)}
</robot>"""

# the sibling hand is test_validation_checks' probe: tip and tip2 (radius R_TIP = R) are siblings on base
SIBLING_URDF = PROBE_URDF


@pytest.fixture(scope="module")
def stops():
    return load_urdf(xml=STOP_URDF, name="stops")


@pytest.fixture(scope="module")
def siblings():
    return load_urdf(xml=SIBLING_URDF, name="siblings")


def _q(hand, **values):
    q = rest_configuration(hand).copy()
    for name, v in values.items():
        q[hand.joint_index(name)] = v
    return q


def old_rule(hand):
    return SelfCollisionChecker(hand, depth_tolerance_m=0.0, stop_depth_max_m=0.0)


# ------------------------------------------------------------------------------------------------ synthetic
def test_geometry_of_the_synthetic_hand_is_what_the_tests_assume(stops):
    """The tip positions the stopper placement relies on, against the model's own FK."""
    p = stops.positions(_q(stops, a2=-1.2), ["a_tip"])[0]
    assert np.allclose(p, [0, 0, 0.06], atol=1e-12)  # the tip link's origin is the a2 joint
    p = stops.positions(_q(stops, c1=1.0, c2=1.0), ["c_tip"])[0]
    assert np.allclose(p + np.array([np.sin(2.0), 0, np.cos(2.0)]) * L, TIP_C_11, atol=1e-12)


def test_single_joint_stop_is_excluded_and_reported(stops):
    chk = SelfCollisionChecker(stops)
    assert len(chk.excluded_joint_stops) == 1
    s = chk.excluded_joint_stops[0]
    assert (s.links, s.joint, s.limit) == (("a_tip", "base"), "a2", "lower")
    assert s.depth_m == pytest.approx(0.002, abs=1e-9)
    res = chk.check(_q(stops, a2=-1.2))
    assert not res.in_collision and res.excluded_joint_stops == chk.excluded_joint_stops
    d = res.to_dict()["self_collision_excluded_joint_stops"]
    assert d == [{"links": ["a_tip", "base"], "joint": "a2", "limit": "lower", "depth_mm": pytest.approx(2.0)}]
    # the old rule counts the stop as a collision at every pose at the limit, whatever the abduction
    old = old_rule(stops).check(_q(stops, a2=-1.2, a1=0.2))
    assert old.pairs == (("a_tip", "base"),) and old.depths_m[0] > 0.001


def test_single_joint_intrusion_deeper_than_a_stop_is_still_a_collision(stops):
    chk = SelfCollisionChecker(stops)
    res = chk.check(_q(stops, b2=1.2))
    assert res.in_collision and res.pairs == (("b_tip", "base"),)
    assert res.depths_m[0] == pytest.approx(0.008, abs=1e-9)
    # with a bound above 8 mm the same pair becomes a stop: the bound is what decides
    loose = SelfCollisionChecker(stops, stop_depth_max_m=0.009)
    assert ("b_tip", "base") in [s.links for s in loose.excluded_joint_stops]


def test_collision_needing_two_joints_is_not_a_stop(stops):
    chk = SelfCollisionChecker(stops)
    assert ("base", "c_tip") not in [s.links for s in chk.excluded_joint_stops]
    res = chk.check(_q(stops, c1=1.0, c2=1.0))
    assert res.pairs == (("base", "c_tip"),) and res.depths_m[0] == pytest.approx(0.003, abs=1e-9)
    assert not chk.check(_q(stops, c1=1.0)).in_collision and not chk.check(_q(stops, c2=1.0)).in_collision


def test_siblings_colliding_at_a_limit_are_not_a_stop(siblings):
    chk = SelfCollisionChecker(siblings)
    assert chk.excluded_joint_stops == () and chk.n_pairs == 1
    assert chk.check(_q(siblings, slide=0.06)).pairs == (("tip", "tip2"),)  # 10 mm deep, at the slide limit


def test_overlap_within_the_depth_tolerance_is_touching_not_colliding(siblings):
    chk = SelfCollisionChecker(siblings)  # 1 mm
    # tip2 slides s towards the tip: centres 0.05 - s apart, overlap s - 0.03
    res = chk.check(_q(siblings, slide=0.0305))
    assert not res.in_collision and res.touching_pairs == (("tip", "tip2"),)
    assert res.touching_depths_m[0] == pytest.approx(0.0005, abs=1e-9) and res.depth_tolerance_m == 0.001
    assert old_rule(siblings).check(_q(siblings, slide=0.0305)).in_collision
    res = chk.check(_q(siblings, slide=0.032))
    assert res.in_collision and res.depths_m[0] == pytest.approx(0.002, abs=1e-9) and res.touching_pairs == ()
    assert res.max_depth_m == res.depths_m[0]


def test_bad_arguments_raise_one_clear_error(siblings):
    for bad in (float("nan"), -1e-3, 1.0):
        with pytest.raises(ValidationInputError, match="depth_tolerance_m must be a depth in metres"):
            SelfCollisionChecker(siblings, depth_tolerance_m=bad)
    with pytest.raises(ValidationInputError, match="stop_depth_max_m"):
        SelfCollisionChecker(siblings, stop_depth_max_m=5.0)  # millimetres for metres
    with pytest.raises(ValidationInputError, match="rest_q must be one configuration"):
        SelfCollisionChecker(siblings, rest_q=np.zeros((2, 2)))
    with pytest.raises(ValidationInputError, match="one configuration"):
        SelfCollisionChecker(siblings).check(np.zeros((3, 2)))


# ------------------------------------------------------------------------------------------------ real hands
@pytest.fixture(scope="module")
def leap():
    return load_urdf(shared_path("data", "hands", "leap", "leap_hand_right.urdf"))


@pytest.mark.shared
def test_leap_joint_stops_are_the_bracket_and_thumb_base_pairs(leap):
    chk = SelfCollisionChecker(leap)
    found = {(s.links, s.joint, s.limit) for s in chk.excluded_joint_stops}
    assert found == {(("dip", "mcp_joint"), "2", "lower"), (("dip_2", "mcp_joint_2"), "6", "lower"),
                     (("dip_3", "mcp_joint_3"), "10", "lower"), (("palm_lower", "thumb_pip"), "12", "upper")}
    assert all(0.001 < s.depth_m < 0.002 for s in chk.excluded_joint_stops)
    assert chk.excluded_at_rest == () and not chk.check(rest_configuration(leap)).in_collision
    # the old rule: every pose with joint 2 at its lower limit collides, 1.5 mm at zero abduction
    old = old_rule(leap).check(_q(leap, **{"2": leap.lower[leap.joint_index("2")]}))
    assert old.pairs == (("dip", "mcp_joint"),) and old.depths_m[0] == pytest.approx(0.0015, abs=2e-4)


@pytest.mark.shared
def test_leap_excluded_stops_only_collide_near_their_limit(leap):
    """Over random poses, the excluded pairs collide deeper than 1 mm only within 0.3 rad of the stop's limit;
    away from it they never do, so the exclusion hides no other collision. (``palm_lower``-``thumb_pip`` also
    touches, 0.3 mm, near joint 12's lower limit: within the tolerance.)"""
    old = SelfCollisionChecker(leap, stop_depth_max_m=0.0)  # the 1 mm tolerance, no stop exclusion
    rng = np.random.default_rng(1)
    Q = leap.random_q(rng, 400)
    by_pair = {s.links: (leap.joint_index(s.joint), s.limit) for s in SelfCollisionChecker(leap).excluded_joint_stops}
    near = far = 0
    for q in Q:
        hit = set(old.check(q).pairs)
        for pair, (j, limit) in by_pair.items():
            lim = leap.lower[j] if limit == "lower" else leap.upper[j]
            if abs(q[j] - lim) > 0.3:
                far += pair in hit
            else:
                near += pair in hit
    assert far == 0 and near > 0


@pytest.mark.shared
def test_leap_thumb_pushed_into_the_palm_by_one_joint_is_still_a_collision(leap):
    chk = SelfCollisionChecker(leap)
    res = chk.check(_q(leap, **{"14": leap.upper[leap.joint_index("14")]}))
    assert ("palm_lower", "thumb_dip") in res.pairs
    assert res.depths_m[res.pairs.index(("palm_lower", "thumb_dip"))] > 0.01  # 17 mm: not a stop


def test_shadow_builtin_thumb_capsule_stop_is_excluded_the_vendor_mesh_needs_none():
    """The built-in Shadow (what the mapping uses) replaces the vendor's ``thproximal`` mesh by an enclosing
    capsule, which runs 0.3 mm clear of the palm and meets it at THJ4's upper limit; the vendor mesh does not."""
    from hands.robot import load_hand

    hand = load_hand("shadow")
    chk = SelfCollisionChecker(hand)
    assert [(s.links, s.joint, s.limit) for s in chk.excluded_joint_stops] == [(("palm", "thproximal"), "THJ4", "upper")]
    q = _q(hand, THJ4=hand.upper[hand.joint_index("THJ4")], THJ5=0.7)
    old = old_rule(hand).check(q)
    assert old.pairs == (("palm", "thproximal"),) and old.depths_m[0] == pytest.approx(0.0021, abs=2e-4)
    assert not chk.check(q).in_collision


@pytest.mark.shared
def test_shadow_vendor_urdf_has_no_joint_stop():
    hand = load_urdf(shared_path("data", "hands", "shadow", "shadow_hand_right.urdf"))
    chk = SelfCollisionChecker(hand)
    assert chk.excluded_joint_stops == () and chk.excluded_at_rest == ()
