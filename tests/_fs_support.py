"""A tiny tmpfs for full-disk tests (root only; the test skips with the reason otherwise)."""
from __future__ import annotations

import subprocess
from contextlib import contextmanager

import pytest


@contextmanager
def tiny_tmpfs(folder, size: str = "64k"):
    folder.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)], capture_output=True,
                       text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {r.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=False)
