"""The hand registry: one call, :func:`load_hand`, from a name or a file to a :class:`Hand` with its description.

Registered names are the built-in hands (``hands.robot.builtin.BUILTIN_NAMES``) and the descriptions shipped in
hands/robot/descriptions/ (the five vendor hands, whose descriptions serve the built-ins too, and the two MuJoCo
Menagerie hands). A shipped description names its vendor model relative to a *vendor directory* (``[vendor]``
table), never by an absolute path: the project ships no vendor files, the caller says where they are.
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from ..errors import DescriptionError, ModelError, UnknownNameError
from .description import HandDescription
from .description_io import as_description, description_names, load_description
from .hand import Hand, load_urdf
from .mjcf import load_mjcf

MODELS = ("builtin", "vendor")
SIDES = ("right", "left")
MJCF_SUFFIXES = (".xml", ".mjcf")


def _builtin():
    """The built-in hands module, or None while it is not available."""
    try:
        from . import builtin
    except ImportError:
        return None
    return builtin if hasattr(builtin, "BUILTIN_NAMES") and hasattr(builtin, "build") else None


def builtin_names() -> tuple[str, ...]:
    b = _builtin()
    return tuple(b.BUILTIN_NAMES) if b is not None else ()


def registered_names() -> tuple[str, ...]:
    """Every name :func:`load_hand` accepts: built-in hands first, then the other shipped descriptions."""
    b = builtin_names()
    return b + tuple(n for n in description_names() if n not in b)


def _is_path(x) -> bool:
    if isinstance(x, Path):
        return True
    suffixes = (".toml", ".urdf") + MJCF_SUFFIXES
    return isinstance(x, str) and ("/" in x or os.sep in x or Path(x).suffix.lower() in suffixes)


def _vendor_dirs(vendor_dir) -> list[Path]:
    if vendor_dir is None:
        return []
    if isinstance(vendor_dir, (str, Path)):
        return [Path(vendor_dir)]
    return [Path(v) for v in vendor_dir]


def _load_model_file(path: Path, *, name: str | None, side: str | None, package_dirs, check_visual: bool) -> Hand:
    if path.suffix.lower() in MJCF_SUFFIXES:
        return load_mjcf(path, name=name, side=side)
    return load_urdf(path, name=name, side=side, package_dirs=package_dirs, check_visual=check_visual)


def _attach(hand: Hand, desc: HandDescription | None) -> Hand:
    """Attach a description to a model read from a file; its side must be the model's (only built-ins mirror)."""
    return hand if desc is None else hand.with_description(desc)


def _vendor_model(desc: HandDescription, vendor_dir) -> Path:
    rel = desc.model.vendor_urdf or desc.model.vendor_mjcf
    if rel is None:
        raise ModelError(f"description {desc.name!r} names no vendor model (no [vendor] table)")
    dirs = _vendor_dirs(vendor_dir)
    if not dirs:
        raise ModelError(
            f"hand {desc.name!r} with model='vendor' needs vendor_dir=... : the folder that holds {rel} "
            "(e.g. ../shared/data/hands for the dex-urdf hands, ../shared/data/hands_mjcf for Menagerie)"
        )
    for d in dirs:
        if (d / rel).is_file():
            return d / rel
    raise ModelError(f"vendor model of {desc.name!r} not found: looked for {rel} in " + ", ".join(map(str, dirs)))


def load_hand(
    name_or_path: str | Path,
    side: str | None = None,
    model: str | Path | None = None,
    *,
    vendor_dir: str | Path | Sequence[str | Path] | None = None,
    description: str | Path | HandDescription | None = None,
    package_dirs: Sequence[str | Path] = (),
    check_visual: bool = False,
) -> Hand:
    """A :class:`Hand` with its description attached (``hand.description``).

    ``name_or_path`` is one of
    - a registered name (:func:`registered_names`): ``model`` chooses what is loaded — ``"builtin"`` (the
      default when the hand has a built-in; no vendor files needed), ``"vendor"`` (the vendor URDF/MJCF found in
      ``vendor_dir``, one folder or several; the default for hands without a built-in), or a path to a model
      file that the shipped description describes;
    - a description TOML path: its ``urdf``/``mjcf``/``builtin`` model (``model`` overrides it as above);
    - a URDF or MJCF path, with an optional ``description`` (shipped name, TOML path or HandDescription).

    ``side`` defaults to the description's (right for the shipped ones). A left built-in gets the mirrored
    description (:meth:`HandDescription.mirrored`); vendor models are right hands only. ``check_visual=True``
    also requires the URDF's visual meshes.
    """
    if side is not None and side not in SIDES:
        raise UnknownNameError("side", side, SIDES)
    if model is not None and not isinstance(model, Path) and model not in MODELS and not _is_path(model):
        raise UnknownNameError("model", model, MODELS + ("<path to a URDF/MJCF file>",))

    if _is_path(name_or_path) and Path(name_or_path).suffix.lower() != ".toml":
        path = Path(name_or_path)
        desc = None if description is None else as_description(description)
        side = side or (desc.side if desc is not None else None)
        hand = _load_model_file(path, name=desc.name if desc else None, side=side, package_dirs=package_dirs,
                                check_visual=check_visual)
        return _attach(hand, desc)

    if _is_path(name_or_path):
        desc = load_description(name_or_path)
    else:
        if name_or_path not in registered_names():
            raise UnknownNameError("hand", name_or_path, registered_names(),
                                   "the registry (built-in hands and shipped descriptions)")
        desc = load_description(name_or_path) if name_or_path in description_names() else None
    if description is not None:
        desc = as_description(description)
    side = side or (desc.side if desc is not None else "right")
    name = desc.name if desc is not None else str(name_or_path)
    b = _builtin()
    builtin_name = name if desc is None else desc.model.builtin
    own_file = None if desc is None else (desc.model.urdf or desc.model.mjcf)

    if model is None and desc is not None and not (builtin_name or own_file or desc.model.vendor_urdf
                                                   or desc.model.vendor_mjcf):
        raise ModelError(
            f"hand description {desc.source or desc.name} names no model: add urdf = \"...\" (or mjcf = \"...\", "
            "builtin = \"...\") to it, or pair it with its model file: load_hand(MODEL, description=TOML) "
            "(command line: --hand MODEL --description TOML)"
        )
    if model is None:
        model = "builtin" if (builtin_name and not own_file) else ("file" if own_file else "vendor")
    if model == "builtin":
        if not builtin_name:
            raise ModelError(f"hand {name!r} has no built-in model; use model='vendor' with vendor_dir=... "
                             f"(built-in hands: {', '.join(builtin_names()) or 'none available'})")
        if b is None:
            raise ModelError(f"built-in hands are not available (hands.robot.builtin is missing); load {name!r} "
                             "with model='vendor', vendor_dir=...")
        if builtin_name not in b.BUILTIN_NAMES:
            raise UnknownNameError("built-in hand", builtin_name, b.BUILTIN_NAMES, f"description {name!r}")
        hand = b.build(builtin_name, side)
        if desc is not None and desc.side != side:
            rename = b.mirror_name_map(builtin_name) if hasattr(b, "mirror_name_map") else None
            if desc.side == "left" and rename:
                rename = {v: k for k, v in rename.items()}
            desc = desc.mirrored(rename)
        return hand.with_description(desc) if desc is not None else hand
    if model == "file":
        path = own_file
        hand = _load_model_file(path, name=name, side=desc.side, package_dirs=desc.model.package_dirs + tuple(
            Path(p) for p in package_dirs), check_visual=check_visual)
    elif model == "vendor":
        if desc is None:
            raise ModelError(f"hand {name!r} has no description with a [vendor] model")
        path = _vendor_model(desc, vendor_dir)
        hand = _load_model_file(path, name=name, side=desc.side, package_dirs=package_dirs, check_visual=check_visual)
    else:
        path = Path(model)
        hand = _load_model_file(path, name=name, side=desc.side if desc else side, package_dirs=package_dirs,
                                check_visual=check_visual)
    if hand.side != side:
        raise DescriptionError(
            f"hand {name!r}: the {model if isinstance(model, str) else 'given'} model is a {hand.side} hand and "
            f"side={side!r} was asked for; pass side={hand.side!r} (command line: --side {hand.side}) or leave it "
            "unset (the description's side is used). A model file is not mirrored: only built-in hands (model="
            "'builtin') have both sides; for a vendor left hand write a left URDF and a description with "
            "side = \"left\"."
        )
    return _attach(hand, desc)
