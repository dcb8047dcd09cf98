"""Two processes asking for the same library compile it once; the other waits and loads it."""
from __future__ import annotations

import multiprocessing as mp


def _build(cache: str, q) -> None:
    import casadi as ca

    from hands.kinematics.codegen import compile_library

    x = ca.SX.sym("x", 40)
    f = ca.Function("lock_probe", [x], [ca.sum1(ca.sin(x) * ca.cos(x) ** 3) + ca.dot(x, x)])
    lib = compile_library([f], "lock_probe", cache_dir_=cache)
    q.put((lib.compiled_now, str(lib.path)))


def test_concurrent_compiles_share_one_build(tmp_path):
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    procs = [ctx.Process(target=_build, args=(str(tmp_path), q)) for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
    out = [q.get(timeout=5) for _ in procs]
    assert sorted(c for c, _ in out) == [False, True]  # one compiled, one loaded the result
    assert out[0][1] == out[1][1]


def _probe():
    import casadi as ca

    x = ca.SX.sym("x", 3)
    return ca.Function("heal_probe", [x], [ca.dot(x, x)])


def test_corrupt_cached_library_is_rebuilt_once_and_reported(tmp_path):
    import warnings

    import pytest

    from hands.kinematics.codegen import compile_library

    first = compile_library([_probe()], "heal_probe", cache_dir_=tmp_path)
    assert first.compiled_now
    # a crash or a full disk left garbage under the key's name (a new file: this process has the old one mapped)
    first.path.unlink()
    first.path.write_bytes(b"\0" * 64)
    with pytest.warns(RuntimeWarning, match="corrupt"):
        healed = compile_library([_probe()], "heal_probe", cache_dir_=tmp_path)
    assert healed.compiled_now and healed.path == first.path
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # loaded as it is now: no warning, no compile
        again = compile_library([_probe()], "heal_probe", cache_dir_=tmp_path)
    assert not again.compiled_now
    first.path.unlink()
    first.path.write_bytes(b"")  # an empty file too
    with pytest.warns(RuntimeWarning, match="corrupt"):
        assert compile_library([_probe()], "heal_probe", cache_dir_=tmp_path).compiled_now
    # no lock files (or temporary sources) left behind
    assert sorted(p.name for p in (tmp_path / "casadi").iterdir() if p.name.startswith(".")) == []


def test_compile_timeout_is_an_error_that_says_so(tmp_path, monkeypatch):
    import pytest

    from hands.kinematics import codegen

    monkeypatch.setattr(codegen, "COMPILE_TIMEOUT_S", 1e-4)
    with pytest.raises(codegen.CodegenError, match=r"longer than .* \(not compiled\)"):
        codegen.compile_library([_probe()], "heal_probe", cache_dir_=tmp_path)
    assert not any((tmp_path / "casadi").glob("*.so"))
