"""Packages whose names load on first use (hands.lazy): a light module alone stays light, every exported name
resolves, and a wrong name is an AttributeError that names the package."""
from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.parametrize("package", ["retarget", "transfer"])
def test_every_exported_name_resolves_and_a_wrong_one_says_which_package(package):
    mod = __import__(package)
    for name in mod.__all__:
        assert getattr(mod, name) is not None
    assert set(mod.__all__) <= set(dir(mod))
    with pytest.raises(AttributeError, match=f"module '{package}' has no attribute 'no_such_name'"):
        mod.no_such_name  # noqa: B018


def test_importing_transfer_errors_does_not_import_the_transfer_stack():
    code = ("import sys, transfer.errors; heavy = [m for m in ('transfer.alignment', 'transfer.grasp_synthesis', "
            "'transfer.hand_fit', 'scipy.spatial', 'trimesh') if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
