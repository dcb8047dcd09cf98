"""The README's library example runs as written (on ../shared's DexMV capture) and says what it prints."""
from __future__ import annotations

import re

import pytest

from conftest import REPO, SHARED, shared_path


def library_example() -> str:
    """The first ```python block of the README's "## Library" section."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    section = text[text.index("\n## Library\n"):]
    section = section[: section.index("\n## ", 1)]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_example_is_short_and_uses_one_import():
    code = library_example()
    lines = [line for line in code.splitlines() if line.strip()]
    assert len(lines) < 15, f"the README's library example has {len(lines)} lines"
    assert [line for line in lines if line.startswith(("import ", "from "))] == ["import retarget"]


@pytest.mark.shared
@pytest.mark.slow
def test_the_readme_library_example_runs(capsys):
    shared_path("data", "human", "dexmv_relocate_mustard.npz")  # skips without ../shared
    code = library_example().replace('"../shared/', f'"{SHARED}/')
    namespace: dict = {}
    exec(compile(code, "README.md (Library)", "exec"), namespace)
    printed = capsys.readouterr().out.split()
    # the comment on the print line is what it prints: converged, held, passed, a positive force-closure margin
    assert printed[:3] == ["True", "held", "True"], printed
    assert float(printed[3]) > 0
    assert namespace["report"].passed and namespace["grasp"].held
