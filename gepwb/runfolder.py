"""Floor 1: the run folder of design.md, written all-or-nothing.

A command builds its outputs in a hidden staging folder beside the target and renames it into
place only when everything is written, so a failed or killed run leaves no half folder.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import os
import platform
import shutil
import sys
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from gepwb.data import file_sha256, write_json


@contextlib.contextmanager
def staged_dir(target: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a fresh staging folder; on success it replaces ``target``, on error it vanishes."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".staging", dir=target.parent))
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    old = None
    if target.exists():
        old = target.with_name(f".{target.name}.old.{os.getpid()}")
        os.replace(target, old)
    os.replace(stage, target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def versions() -> dict[str, str]:
    """Versions of Python and of the stack's packages that are importable."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    from importlib import metadata

    for name in ("gepwb", "deap", "numpy", "scipy", "sympy", "joblib", "torch", "numba"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            out[name] = metadata.version(name)
    return out


def write_manifest(
    folder: str | os.PathLike[str],
    *,
    command: str,
    parameters: Mapping[str, Any],
    data_file: str | os.PathLike[str] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """``manifest.json``: command, parameters, seed, versions and the data file's SHA-256."""
    manifest: dict[str, Any] = {
        "command": command,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "parameters": dict(parameters),
        "versions": versions(),
    }
    if data_file is not None:
        manifest["data_file"] = str(data_file)
        manifest["data_sha256"] = file_sha256(data_file)
    if extra:
        manifest.update(extra)
    return write_json(Path(folder) / "manifest.json", manifest)
