"""Files in and out: NumPy files read defensively, outputs written atomically, output paths checked first.

Reading (:func:`read_npy`, :func:`read_npz`): a corrupt file (empty, truncated, not a zip, a pickled object array,
a header that promises more bytes than the file holds) raises one error naming the file, of the caller's error
class; the header is checked against the file size before anything is allocated.

Atomic (why): a writer stopped half-way (full disk, Ctrl-C, a kill, a crash) must leave the previous file as it
was, never a truncated one. So the bytes go to a temporary file in the same folder (same file system, so the
final rename is atomic), are flushed and fsync'ed, and only then ``os.replace`` puts the file in place; any
failure removes the temporary file. Readers therefore see either the old file or the new one.

One helper for every format: :func:`atomic_write` (a file object), :func:`save_npz`, :func:`write_text`,
:func:`write_json`; PNGs go through :func:`atomic_write` too (PIL writes to the file object).

:func:`check_output_path` is what the command line calls before it starts: the path is taken as given (no
suffix appended), must have one of the expected suffixes, must not be a folder or one of the inputs, and its
folder must exist and be writable.
"""
from __future__ import annotations

import json
import os
import shutil
import struct
import tempfile
import tokenize
import tomllib
import zipfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import HandsError, InputError

if TYPE_CHECKING:  # numpy is imported where an array is read: the command line starts without it
    import numpy as np

TEMP_SUFFIX = ".part"


class OutputPathError(HandsError, ValueError):
    """An output path that cannot be written: wrong suffix, a folder, an input file, a missing folder."""


def cache_root(path=None) -> Path:
    """The project's cache folder (compiled kernels, convex decompositions): ``path``, else $RETARGET_CACHE_DIR,
    else $XDG_CACHE_HOME/retarget, else ~/.cache/retarget."""
    if path is not None:
        return Path(path)
    if os.environ.get("RETARGET_CACHE_DIR"):
        return Path(os.environ["RETARGET_CACHE_DIR"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "retarget"


def _npy_header(f, size: int, where: str, error):
    """(shape, fortran, dtype, bytes) of the .npy stream at f, checked against the ``size`` bytes it may use."""
    import numpy as np  # deferred: numpy

    fmt = np.lib.format
    start = f.tell()
    version = fmt.read_magic(f)
    shape, fortran, dtype = (fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0)(f)
    if dtype.hasobject:
        raise error(f"{where}: holds Python objects (a pickled array), not numbers; save a plain numeric array")
    need = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if need > size - (f.tell() - start):
        raise error(f"{where}: truncated (its header says {shape} {dtype}, {need} bytes; the file has {size})")
    return shape, fortran, dtype, need


def _npy_stream(f, size: int, where: str, error, mmap_path=None, base: int = 0) -> "np.ndarray":
    """The array of the .npy stream at f; memory-mapped (read-only) from ``mmap_path`` when it is given."""
    import numpy as np  # deferred: numpy

    shape, fortran, dtype, need = _npy_header(f, size, where, error)
    order = "F" if fortran else "C"
    if mmap_path is not None and need > 0:
        return np.memmap(mmap_path, dtype=dtype, mode="r", offset=base + f.tell(), shape=shape, order=order)
    out = np.empty(int(np.prod(shape, dtype=np.int64)), dtype=dtype)  # read straight into the array: one copy
    got = f.readinto(memoryview(out).cast("B")) if need else 0
    if got < need:
        raise error(f"{where}: truncated ({got} of {need} bytes)")
    return out.reshape(shape, order=order)


def reading(path: Path, kind: str, error):
    """Context of one read: every parser failure becomes ``error`` naming the file (why: numpy, zipfile and
    json raise a dozen unrelated types on damaged files, and the user needs the file name, not a traceback)."""
    @contextmanager
    def ctx():
        try:
            yield
        except (HandsError, error):
            raise
        # numpy parses .npy headers with Python's tokenizer: SyntaxError and TokenError come from there
        except (ValueError, OSError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile, RecursionError,
                NotImplementedError, KeyError, MemoryError, OverflowError, TypeError, SyntaxError,
                tokenize.TokenError) as exc:
            detail = "nested too deeply" if isinstance(exc, RecursionError) else (str(exc) or type(exc).__name__)
            raise error(f"{path}: not readable as {kind} ({detail[:200]}); is the file complete?") from None

    return ctx()


def check_input_file(path: Path, what: str, error) -> None:
    if path.is_dir():
        raise error(f"{what} {path} is a folder, not a file")
    if not path.is_file():
        raise error(f"{what} not found: {path}")


def read_npy(path, error=InputError, what: str = "file", mmap: bool = False) -> "np.ndarray":
    """The array of a ``.npy`` file (module docstring: corrupt files raise ``error`` naming the file);
    ``mmap``: memory-mapped read-only instead of read (for long sequences read block by block)."""
    path = Path(path)
    check_input_file(path, what, error)
    with reading(path, "a NumPy .npy array", error), open(path, "rb") as f:
        return _npy_stream(f, path.stat().st_size, str(path), error, path if mmap else None)


def read_npz(path, keys=None, error=InputError, what: str = "file", mmap: bool = False) -> dict:
    """Arrays of a ``.npz`` file by name (all of them, or those in ``keys`` that exist), read defensively;
    ``mmap``: arrays stored uncompressed (np.savez) are memory-mapped in place, the others read."""
    path = Path(path)
    check_input_file(path, what, error)
    with reading(path, "a NumPy .npz archive", error), zipfile.ZipFile(path) as z:
        members = {n[:-4]: n for n in z.namelist() if n.endswith(".npy")}
        out = {}
        for name, member in members.items():
            if keys is not None and name not in keys:
                continue
            info = z.getinfo(member)
            if mmap and info.compress_type == zipfile.ZIP_STORED:
                with open(path, "rb") as raw:  # the member's bytes start after its local header
                    raw.seek(info.header_offset)
                    head = raw.read(30)
                    if len(head) < 30 or head[:4] != b"PK\x03\x04":
                        raise error(f"{path}:{name}: damaged zip entry")
                    n_name, n_extra = struct.unpack("<HH", head[26:30])
                    base = info.header_offset + 30 + n_name + n_extra
                    raw.seek(base)
                    out[name] = _npy_stream(raw, info.file_size, f"{path}:{name}", error, path, 0)
                continue
            with z.open(info) as f:
                out[name] = _npy_stream(f, info.file_size, f"{path}:{name}", error)
        return out


def npz_names(path, error=InputError, what: str = "file") -> list[str]:
    """The array names in a ``.npz`` file (without reading them)."""
    path = Path(path)
    check_input_file(path, what, error)
    with reading(path, "a NumPy .npz archive", error), zipfile.ZipFile(path) as z:
        return [n[:-4] for n in z.namelist() if n.endswith(".npy")]


MAX_TOML_BYTES = 4 << 20  # hand descriptions and mappings are a few kB; a bigger "TOML" is the wrong file


def read_toml(path, error=InputError, what: str = "TOML file", max_bytes: int | None = MAX_TOML_BYTES) -> dict:
    """A TOML file as a dict; missing, binary, huge (over ``max_bytes``; None: any size), deeply nested or invalid
    files raise ``error`` naming it."""
    path = Path(path)
    check_input_file(path, what, error)
    size = path.stat().st_size
    if max_bytes is not None and size > max_bytes:
        raise error(f"{what} {path} is {size / 2**20:.1f} MB, not a TOML {what.split()[0]} (at most "
                    f"{max_bytes >> 20} MB); check the path")
    return _parse_text(path, error, what, "TOML", tomllib.loads, tomllib.TOMLDecodeError)


def read_json(path, error=InputError, what: str = "JSON file"):
    """A JSON file's document; missing, binary, deeply nested or invalid files raise ``error`` naming it."""
    path = Path(path)
    check_input_file(path, what, error)
    return _parse_text(path, error, what, "JSON", json.loads, json.JSONDecodeError)


def _parse_text(path: Path, error, what: str, kind: str, parse, invalid):
    """``parse`` of a UTF-8 file's text, every failure as ``error`` naming the file (``invalid``: the parser's)."""
    try:
        return parse(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise error(f"{what} {path} is not a text file (not UTF-8); check the path") from None
    except invalid as exc:
        raise error(f"{path}: not valid {kind}: {exc}") from None
    except RecursionError:
        raise error(f"{path}: not valid {kind}: nested too deeply") from None


def _umask_mode() -> int:
    # mkstemp creates 0600 files; give the final file the mode a plain open() would (0666 & ~umask)
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextmanager
def atomic_write(path, mode: str = "wb", encoding: str | None = None) -> Iterator:
    """Open a temporary file beside ``path`` for writing; on a clean exit fsync it and rename it onto ``path``.

    On any exception (KeyboardInterrupt included) the temporary file is removed and ``path`` is untouched."""
    if "w" not in mode:
        raise ValueError(f"atomic_write needs a write mode ('w' or 'wb'), got {mode!r}")
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TEMP_SUFFIX, dir=path.parent or ".")
    try:
        with os.fdopen(fd, mode, encoding=encoding if "b" not in mode else None) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, path)
    except BaseException:
        with suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def _fsync_dir(folder: Path) -> None:
    # the rename itself is durable only once the folder's entry is on disk (POSIX; best effort elsewhere)
    with suppress(OSError):
        fd = os.open(folder or ".", os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def save_npz(path, arrays: dict, compressed: bool = False) -> Path:
    """``np.savez`` (or ``savez_compressed``) of ``arrays`` to exactly ``path`` (no ``.npz`` appended), atomically."""
    import numpy as np  # deferred: numpy

    path = Path(path)
    with atomic_write(path) as f:
        (np.savez_compressed if compressed else np.savez)(f, **arrays)
    return path


def write_text(path, text: str) -> Path:
    path = Path(path)
    with atomic_write(path, "w", encoding="utf-8") as f:
        f.write(text)
    return path


def write_json(path, obj, **dumps_kwargs) -> Path:
    return write_text(path, json.dumps(obj, **dumps_kwargs) + "\n")


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return a.resolve() == b.resolve()


def check_output_path(path, suffixes: Iterable[str], inputs: Iterable = (), what: str = "--out") -> Path:
    """The output ``path`` as given, after checking it can be written (see the module docstring).

    ``suffixes``: accepted endings (".npz"); ``inputs``: files the command reads, which it must not overwrite;
    ``what``: how the user named the path (the option), used in the messages."""
    path = Path(path)
    suffixes = tuple(s.lower() for s in suffixes)
    if path.is_dir() or str(path).endswith(os.sep):
        raise OutputPathError(f"{what} {path} is a folder; give a file name ending in {' or '.join(suffixes)} "
                              f"(e.g. {what} {path / ('result' + suffixes[0])})")
    for src in inputs:
        if src is not None and _same_file(path, Path(src)):
            raise OutputPathError(f"{what} {path} is the input file {src}: refusing to overwrite it; "
                                  "choose another output name")
    if suffixes and path.suffix.lower() not in suffixes:
        raise OutputPathError(f"{what} {path}: the output must end in {' or '.join(suffixes)} (it is written "
                              f"exactly as named); e.g. {what} {path.with_suffix(suffixes[0])}")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise OutputPathError(f"{what} {path}: the folder {folder} does not exist; create it first "
                              f"(mkdir -p {folder})")
    try:  # a real probe: permissions, read-only mounts and ACLs all show up here (os.access ignores some)
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TEMP_SUFFIX, dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputPathError(f"{what} {path}: cannot write in the folder {folder} ({exc.strerror}); "
                              "choose a writable folder") from None
    return path


def _copy_strings(src, dst, dtype, count: int, block: int = 4096) -> None:
    """Length-prefixed UTF-8 strings from ``src`` to ``dst`` as ``dtype`` (fixed-width unicode), block by block."""
    import numpy as np  # deferred: numpy

    while count > 0:
        k = min(block, count)
        vals = []
        for _ in range(k):
            size = int.from_bytes(src.read(4), "little")
            vals.append(src.read(size).decode())
        dst.write(np.array(vals, dtype=dtype).tobytes())
        count -= k


class NpzStream:
    """An ``.npz`` written chunk by chunk with bounded memory, committed atomically on a clean exit.

    ``append(**arrays)`` adds rows (axis 0) to each per-frame array (raw bytes go to files in a temporary folder
    beside ``path``); ``put(**arrays)`` stores small constant arrays. Leaving the ``with`` block normally writes
    the archive (via :func:`atomic_write`, streaming the rows from disk); an exception removes everything, so
    ``path`` keeps its previous content. np.load reads the result like any ``np.savez`` file."""

    def __init__(self, path):
        self.path = Path(path)
        self._dir = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", suffix=TEMP_SUFFIX, dir=self.path.parent))
        self._rows: dict[str, list] = {}  # name -> [file, dtype, trailing shape, n rows]
        self._const: dict = {}

    def append(self, **arrays) -> None:
        import numpy as np  # deferred: numpy

        for name, a in arrays.items():
            a = np.ascontiguousarray(a)
            text = a.dtype.kind == "U"  # per-frame strings: their width is known only at the end
            if name not in self._rows:
                self._rows[name] = [open(self._dir / f"{name}.raw", "wb"), a.dtype, a.shape[1:], 0]
            entry = self._rows[name]
            if (a.dtype.kind if text else a.dtype) != (entry[1].kind if text else entry[1]) or a.shape[1:] != entry[2]:
                raise ValueError(f"NpzStream {name}: chunk {a.dtype}{a.shape} does not continue "
                                 f"{entry[1]}(..., {entry[2]})")
            if text:  # length-prefixed UTF-8, re-read at commit in the widest chunk's width
                for v in a.ravel():
                    b = str(v).encode()
                    entry[0].write(len(b).to_bytes(4, "little") + b)
                entry[1] = max(entry[1], a.dtype, key=lambda d: d.itemsize)
            else:
                entry[0].write(a.tobytes())
            entry[3] += a.shape[0]

    def put(self, **arrays) -> None:
        self._const.update(arrays)

    def _commit(self) -> None:
        import numpy as np  # deferred: numpy

        for f, *_ in self._rows.values():
            f.close()
        with atomic_write(self.path) as out, zipfile.ZipFile(out, "w", zipfile.ZIP_STORED, allowZip64=True) as z:
            for name, (_, dtype, tail, n) in self._rows.items():
                with z.open(f"{name}.npy", "w", force_zip64=True) as e:
                    header = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False,
                              "shape": (n, *tail)}
                    np.lib.format.write_array_header_2_0(e, header)
                    with open(self._dir / f"{name}.raw", "rb") as src:
                        if dtype.kind == "U":
                            _copy_strings(src, e, dtype, n * int(np.prod(tail, dtype=np.int64)))
                        else:
                            shutil.copyfileobj(src, e, 1 << 20)
            for name, a in self._const.items():
                with z.open(f"{name}.npy", "w", force_zip64=True) as e:
                    np.lib.format.write_array(e, np.asarray(a), allow_pickle=False)

    def _cleanup(self) -> None:
        for f, *_ in self._rows.values():
            with suppress(OSError):
                f.close()
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> "NpzStream":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self._commit()
        finally:
            self._cleanup()
