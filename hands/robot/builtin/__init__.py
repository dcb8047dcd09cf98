"""Built-in robot hands: generated from compact parameter tables, usable with no vendor files.

Each of :data:`BUILTIN_NAMES` has a table ``tables/<name>.toml`` (the right hand) produced from the vendor URDF
by :mod:`hands.robot.builtin.extract`. It keeps the vendor's link and joint names, joint origins, axes, limits and
mimic couplings exactly, so a configuration found on a built-in hand drives the vendor model unchanged; collision
geometry is primitives (the vendor's own boxes/cylinders/spheres, and capsules or boxes fitted to its meshes).

Left hands mirror the right table across the plane normal to its ``lateral_axis`` (see
:func:`hands.robot.builtin.table.mirror_table`): FK_left(q) = S · FK_right(q) · S with the same q and limits.
Names stay the vendor's, except that substrings listed in the table's ``left_rename`` change (the SVH's
``right_hand_*`` links and joints become ``left_hand_*``); :func:`mirror_name_map` gives the mapping.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from ...errors import UnknownNameError
from ..hand import Hand
from .generate import table_to_hand, table_to_urdf
from .table import HandTable, mirror_table, read_table
from .table import mirror_name_map as _mirror_name_map

BUILTIN_NAMES = ("schunk_svh", "shadow", "inspire", "allegro", "leap")
SIDES = ("right", "left")
TABLE_DIR = Path(__file__).resolve().parent / "tables"


def _check(name: str, side: str) -> None:
    if name not in BUILTIN_NAMES:
        raise UnknownNameError("built-in hand", name, BUILTIN_NAMES, f"hands.robot.builtin (each has sides {', '.join(SIDES)})")
    if side not in SIDES:
        raise UnknownNameError("side", side, SIDES, f"built-in hand {name!r}")


@lru_cache(maxsize=None)
def table(name: str, side: str = "right") -> HandTable:
    """The parameter table of a built-in hand (the left one mirrored from the right)."""
    _check(name, side)
    if side == "left":
        return mirror_table(table(name, "right"))
    return read_table(TABLE_DIR / f"{name}.toml")


@lru_cache(maxsize=None)
def urdf_xml(name: str, side: str = "right") -> str:
    """URDF text of a built-in hand (primitive geometry only, ``<robot version="1.1">``)."""
    return table_to_urdf(table(name, side))


def build(name: str, side: str = "right") -> Hand:
    """A new :class:`Hand` for a built-in hand (generation is cached; each call returns its own Hand)."""
    return table_to_hand(table(name, side), urdf_xml(name, side))


def mirror_name_map(name: str) -> dict[str, str]:
    """Right-hand link/joint name -> left-hand name of a built-in hand."""
    return _mirror_name_map(table(name, "right"))


__all__ = ["BUILTIN_NAMES", "SIDES", "TABLE_DIR", "build", "urdf_xml", "table", "mirror_name_map"]
