"""The HTML grasp viewer: the page is self-contained, and a real headless browser (Debian's chromium, WebGL on
SwiftShader) draws the scene: the hand's orange pixels are in the screenshot, no console error, and the page
logs that it drew every layer."""
from __future__ import annotations

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from retarget.viewer import grasp_scene, scene_html, write_html
from retarget.viewer.scene import HAND_RGB


def _scene(tmp_path):
    from hands.robot import load_hand
    from retarget.study.handle import handle_grasp
    from transfer.objects import load_object

    g = handle_grasp(tmp_path)
    hand = load_hand("shadow")
    return grasp_scene(hand, hand.neutral_q(), np.eye(4), load_object(g.object_path), g.T_world_object, g.keypoints,
                       title="shadow </script> test")


def test_page_is_self_contained_and_embeds_every_layer(tmp_path):
    sc = _scene(tmp_path)
    html = scene_html(sc)
    assert not re.search(r"(src|href)\s*=\s*[\"']?(https?:)?//", html), "the page must load nothing"
    data = html.split('<script id="scene" type="application/json">', 1)[1].split("</script>", 1)[0]
    d = json.loads(data)  # the title's "</script>" did not end the data block
    assert [l["name"] for l in d["layers"]] == [l.name for l in sc.layers]
    mesh = d["layers"][0]
    assert mesh["kind"] == "mesh" and len(mesh["v"]) % 3 == 0 and max(mesh["f"]) < len(mesh["v"]) // 3
    assert {"human keypoints", "human bones", "handle"} <= {l["name"] for l in d["layers"]}


def test_headless_chromium_draws_the_hand(tmp_path):
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("Debian's chromium is not installed (apt-get install -y chromium)")
    from PIL import Image

    page = write_html(_scene(tmp_path), tmp_path / "grasp.html")
    shot = tmp_path / "shot.png"
    proc = subprocess.run(
        [browser, "--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--enable-logging=stderr", "--v=0", "--window-size=640,480", "--virtual-time-budget=8000",
         f"--screenshot={shot}", page.as_uri()],
        capture_output=True, text=True, timeout=120,
    )
    console = [line for line in proc.stderr.splitlines() if ":CONSOLE" in line]
    assert shot.exists(), proc.stderr[-2000:]
    assert any("retarget viewer: drawn 5 layers" in line for line in console), console or proc.stderr[-2000:]
    errors = [line for line in console if re.search(r"error|uncaught|exception", line, re.I)]
    assert not errors, errors
    img = np.asarray(Image.open(shot).convert("RGB"), float)
    # lit orange: the hand's colour times the page's shading (0.35..1); the object is blue-grey, background white
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    hand_px = (r > 80) & (r > 1.4 * g) & (g > 1.4 * b) & (np.abs(g / np.maximum(r, 1) - HAND_RGB[1] / HAND_RGB[0]) < 0.15)
    assert hand_px.mean() > 0.02, f"only {hand_px.mean():.3%} of the screenshot shows the hand"
    assert (img.std(axis=(0, 1)) > 5).all()  # not a blank page
