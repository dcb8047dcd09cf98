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
