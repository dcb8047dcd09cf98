"""A small TOML writer for the mapping files (Python's tomllib only reads; tomli_w is not a dependency).

It writes exactly the structure the mapping files use: a top-level table of strings, numbers, booleans and
flat arrays of them, sub-tables (one level of nesting, e.g. ``[calibration]`` and ``[calibration.per_joint_deg]``)
and arrays of tables (``[[rows]]``). Floats are written with ``repr`` so they read back bit for bit.
"""
from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE_KEY.match(k) else json.dumps(k)


def _scalar(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"the mapping writer refuses non-finite number {v!r}")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # a JSON string is a valid TOML basic string
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as a TOML value")


def _value(v) -> str:
    if isinstance(v, Sequence) and not isinstance(v, str):
        return "[" + ", ".join(_scalar(x) for x in v) + "]"
    return _scalar(v)


def _is_table_array(v) -> bool:
    return isinstance(v, Sequence) and not isinstance(v, str) and len(v) > 0 and all(isinstance(x, Mapping) for x in v)


def _table_body(data: Mapping, lines: list[str]) -> None:
    for k, v in data.items():
        if not isinstance(v, Mapping) and not _is_table_array(v):
            lines.append(f"{_key(k)} = {_value(v)}")


def dumps(data: Mapping, header: str = "") -> str:
    """TOML text of ``data`` (see the module docstring for the supported structure)."""
    lines = [f"# {h}" if h else "#" for h in header.splitlines()] if header else []
    _table_body(data, lines)

    def tables(prefix: str, d: Mapping) -> None:
        for k, v in d.items():
            name = f"{prefix}.{_key(k)}" if prefix else _key(k)
            if isinstance(v, Mapping):
                lines.extend(["", f"[{name}]"])
                _table_body(v, lines)
                tables(name, v)
            elif _is_table_array(v):
                for item in v:
                    lines.extend(["", f"[[{name}]]"])
                    _table_body(item, lines)
                    if any(isinstance(x, Mapping) or _is_table_array(x) for x in item.values()):
                        raise ValueError(f"nested tables inside [[{name}]] are not supported by the mapping writer")

    tables("", data)
    return "\n".join(lines) + "\n"
