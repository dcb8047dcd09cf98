"""`retarget hands [--json]`: the output parses and lists what the registry knows."""
from __future__ import annotations

import json
import subprocess
import sys

from conftest import shared_path
from hands.robot import registered_names
from hands.robot.registry import builtin_names
from retarget.cli import main


def _json(capsys, *args):
    assert main(["hands", "--json", *args]) == 0
    return json.loads(capsys.readouterr().out)


def test_hands_json_lists_the_registry(capsys):
    rows = _json(capsys)
    assert {r["name"] for r in rows} == set(registered_names())
    keys = {"name", "side", "model", "joints", "independent_joints", "actuators", "fingers"}
    for r in rows:
        assert keys <= set(r)
        if r["model"] == "builtin":
            assert len(r["independent_joints"]) <= len(r["joints"]) and r["actuators"] and r["fingers"]
    for n in builtin_names():  # built-ins come for both sides, with no vendor files
        assert {r["side"] for r in rows if r["name"] == n and r["model"] == "builtin"} == {"right", "left"}
    vendor_only = [r for r in rows if r["model"] is None]
    assert {r["name"] for r in vendor_only} == {"menagerie_shadow", "menagerie_allegro"}


def test_hands_json_with_vendor_dirs_matches_the_vendor_models(capsys):
    rows = _json(capsys, "--vendor-dir", str(shared_path("data", "hands")),
                 "--vendor-dir", str(shared_path("data", "hands_mjcf")), "--side", "right")
    vendor = {r["name"]: r for r in rows if r["model"] == "vendor"}
    # (joints, independent, actuators, fingers) of ../shared/README.md and the Menagerie models
    want = {"schunk_svh": (20, 9, 9, 5), "shadow": (24, 24, 20, 5), "inspire": (12, 6, 6, 5),
            "allegro": (16, 16, 16, 4), "leap": (16, 16, 16, 4), "menagerie_shadow": (24, 24, 20, 5),
            "menagerie_allegro": (16, 16, 16, 4)}
    got = {n: (len(r["joints"]), len(r["independent_joints"]), len(r["actuators"]), len(r["fingers"]))
           for n, r in vendor.items()}
    assert got == want
    ffj0 = next(a for a in vendor["shadow"]["actuators"] if a["name"] == "FFJ0")
    assert ffj0["joints"] == ["FFJ2", "FFJ1"] and ffj0["coefficients"] == [1.0, 1.0]


def test_console_table_runs():
    out = subprocess.run([sys.executable, "-m", "retarget.cli", "hands"], capture_output=True, text=True, check=True)
    assert out.stdout.splitlines()[0].split()[:3] == ["name", "side", "model"]
    for n in registered_names():
        assert n in out.stdout
