"""Floor 1: what an output target is, and whether gepwb may write there (no side effects).

A gepwb run folder is identified by its ``manifest.json`` (``"format": "gepwb.run"``, or a
manifest written before that key existed: ``command`` + ``versions``); the manifest lists every
file of the folder (``files``), so a folder to which the user added files is never replaced.
:func:`check_target` decides, without touching anything, whether a target may be written (see
:mod:`gepwb.runfolder` for the rules); :mod:`gepwb.runfolder` acts on its answer.
"""

from __future__ import annotations

import errno
import json
import os
import re
from collections.abc import Iterable, Sequence
from pathlib import Path, PurePosixPath
from typing import Any

from gepwb.errors import GepwbError

MANIFEST = "manifest.json"
RUN_FORMAT = "gepwb.run"
FILES_FORMAT = "gepwb.files"
#: a manifest larger than this is not read (gepwb's own are a few kB)
MAX_MANIFEST_BYTES = 16 << 20
KINDS = ("run", "files", "file")
#: file names a run folder written before manifests listed their files may hold
LEGACY_NAMES = re.compile(
    r"^(manifest\.json|metrics\.json|predictions\.csv|formula\.(tex|py|txt|c|json)|history\.csv"
    r"|evolution\.json|parameters\.json|weights\.json|fit\.json|sweep\.csv|report\.(md|json)"
    r"|checkpoint.*|pareto\.csv|[\w.-]+\.png|[\w.-]+\.csv|[\w.-]+\.meta\.json)$"
)


class OutputError(GepwbError):
    """An output target that cannot be used; nothing has been written or changed."""


# ----------------------------------------------------------------------------- identification


def read_manifest(folder: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The folder's manifest as a dict, or None when it has none, it is not JSON, not a regular
    file (a FIFO is never opened for a blocking read) or beyond :data:`MAX_MANIFEST_BYTES`."""
    from gepwb.data import read_regular

    path = Path(folder) / MANIFEST
    try:  # a FIFO or device in its place is never read (it would block): not a manifest
        obj = json.loads(read_regular(path, "manifest", limit=MAX_MANIFEST_BYTES)
                         .decode("utf-8"))
    except (GepwbError, OSError, ValueError, RecursionError):
        return None
    return obj if isinstance(obj, dict) else None


def is_run_folder(folder: str | os.PathLike[str]) -> bool:
    """True when ``folder`` is a gepwb run folder, identified by its ``manifest.json``."""
    p = Path(folder)
    if p.is_symlink() or not p.is_dir():
        return False
    m = read_manifest(p)
    if m is None:
        return False
    if "format" in m:
        return m["format"] == RUN_FORMAT
    return isinstance(m.get("command"), str) and isinstance(m.get("versions"), dict)


def foreign_entries(folder: str | os.PathLike[str]) -> list[str]:
    """Entries of a run folder that its manifest does not account for (sorted, relative paths
    with ``/``), anywhere in its tree.

    With a ``files`` list every file must be listed and be a plain file; the folders on the way
    to a listed file are gepwb's, any other folder (an empty one too) is foreign and is not
    entered; a symbolic link is always foreign. A manifest written before ``files`` existed
    allows only top-level plain files of the names gepwb wrote then (:data:`LEGACY_NAMES`).
    """
    p = Path(folder)
    m = read_manifest(p) or {}
    listed = m.get("files")
    if not isinstance(listed, list):
        return sorted(e.name for e in p.iterdir()
                      if e.is_symlink() or not e.is_file() or not LEGACY_NAMES.match(e.name))
    known = {str(n) for n in listed} | {MANIFEST}
    folders = {str(d) for n in known for d in PurePosixPath(n).parents if str(d) != "."}
    out = []
    for root, dirs, files in os.walk(p):  # symbolic links are listed, never followed
        here = Path(root)
        rel = here.relative_to(p)
        for d in list(dirs):
            name = (rel / d).as_posix()
            if (here / d).is_symlink() or name not in folders:
                out.append(name)
                dirs.remove(d)
        for f in files:
            name = (rel / f).as_posix()
            entry = here / f
            if name not in known or entry.is_symlink() or not entry.is_file():
                out.append(name)
    return sorted(out)


# ----------------------------------------------------------------------------- checks


def _real(path: str | os.PathLike[str]) -> Path:
    return Path(os.path.realpath(os.path.abspath(path)))


def _inside(child: Path, parent: Path) -> bool:
    return child == parent or parent in child.parents


def _oserror(exc: OSError, what: str, path: Path) -> OutputError:
    reason = exc.strerror or type(exc).__name__
    return OutputError(f"cannot {what} {path}: {reason}")


def _check_ancestors(path: Path) -> None:
    """Refuse a path whose nearest existing ancestor is not a writable folder."""
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"cannot write {path}: {parent} is not a folder")
            return


def check_target(
    target: str | os.PathLike[str],
    *,
    kind: str = "run",
    overwrite: bool = False,
    inputs: Iterable[str | os.PathLike[str]] = (),
    files: Sequence[str] = (),
) -> Path:
    """Check an output target without touching anything; return its absolute path.

    Raises :class:`OutputError` (one line) for every case the module docstring refuses.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown output kind {kind!r}")
    text = os.fspath(target)
    if not text.strip():
        raise OutputError("the output path is empty")
    path = Path(os.path.abspath(text))
    real = _real(path)
    cwd = _real(os.getcwd())
    if _inside(cwd, real):
        where = "the current folder" if real == cwd else "a folder above the current one"
        raise OutputError(f"refusing to write over {text}: it is {where}; give a new folder name")
    if real == Path(real.anchor):
        raise OutputError(f"refusing to write over {text}: it is the root folder")
    input_paths = [_real(p) for p in inputs if p and os.path.isfile(p)]
    for inp in input_paths:
        if inp == real:
            raise OutputError(f"refusing to write over {text}: it is an input file")
        if kind == "run" and _inside(inp, real):
            raise OutputError(f"refusing to write over {text}: it holds the input file {inp}")
    _check_ancestors(path)
    exists = os.path.lexists(path)
    if kind == "run":
        _check_run_folder(path, text, exists=exists, overwrite=overwrite)
    elif kind == "files":
        if exists and not path.is_dir():
            raise OutputError(f"cannot write into {text}: it exists and is not a folder")
        for name in files:
            _check_named_file(path / name, overwrite, input_paths, os.path.join(text, name))
    else:
        if exists and path.is_dir():
            raise OutputError(f"refusing to write {text}: it is a folder")
        _check_named_file(path, overwrite, input_paths, text)
    return path


def _check_run_folder(path: Path, text: str, *, exists: bool, overwrite: bool) -> None:
    """Refuse to replace ``path`` (shown as ``text``) unless it is an earlier gepwb run folder
    holding only gepwb's files and ``overwrite`` is given."""
    if path.is_symlink():
        raise OutputError(f"refusing to replace {text}: it is a symbolic link")
    if exists and not path.is_dir():
        raise OutputError(f"refusing to replace {text}: it exists and is not a gepwb run "
                          "folder (not a folder)")
    if exists:
        if not is_run_folder(path):
            raise OutputError(f"refusing to replace {text}: it exists and is not a gepwb run "
                              f"folder (no gepwb {MANIFEST}); choose a new folder")
        if not overwrite:
            raise OutputError(f"{text} holds an earlier gepwb run; pass --overwrite to "
                              "replace it")
        extra = foreign_entries(path)
        if extra:
            raise OutputError(f"refusing to replace {text}: it holds files gepwb did not "
                              f"write ({', '.join(extra[:3])}); move them or choose a new "
                              "folder")


def _check_named_file(path: Path, overwrite: bool, inputs: Sequence[Path],
                      shown: str | None = None) -> None:
    if not os.path.lexists(path):
        return
    shown = shown or str(path)
    if path.is_symlink() or not path.is_file():
        raise OutputError(f"refusing to replace {shown}: it is not a plain file")
    if _real(path) in inputs:
        raise OutputError(f"refusing to replace {shown}: it is an input file")
    if not overwrite:
        raise OutputError(f"{shown} exists; pass --overwrite to replace it")


def describe_oserror(exc: OSError) -> str:
    """One line for an OSError: ``No space left on device: PATH``."""
    reason = exc.strerror or errno.errorcode.get(exc.errno or 0, "") or str(exc)
    name = f": {exc.filename}" if exc.filename else ""
    return f"{reason}{name}".replace("\n", " ")
