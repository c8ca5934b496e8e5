"""Floor 1: output folders that never destroy what the user owns.

Three kinds of output, each checked BEFORE any computation by :func:`reserve` (the command line
reserves every command's output in ``gepwb.cli.main`` before the command runs):

- ``run``: a run folder (``evolve``, ``baseline``, ``report``, ...). It is built in a hidden
  staging folder beside the target and renamed into place only when everything is written, so
  a failed or killed run leaves no half folder. An existing target is replaced only when it is
  an earlier gepwb run folder (its ``manifest.json`` says so and lists every file of its tree,
  sub-folders included: one file, folder or link anywhere that it does not list and the
  folder is kept, with a one-line error naming it) and ``overwrite`` is set.
- ``files``: named files written into a folder that may exist (``rig``, ``simulate``): the folder
  is created if needed, the files are staged in a hidden folder inside it and moved in only when
  all are written; none of them may replace an existing file without ``overwrite``.
- ``file``: one file (``predict --out``); an existing one needs ``overwrite``.

Always refused: the current folder or one above it, a target that is an input file or a folder
holding one (``run``), anything that is not a plain file or folder (``/dev/null``), symbolic links
as run-folder targets. Every file and folder follows the umask.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import os
import platform
import re
import shutil
import sys
import tempfile
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gepwb.data import apply_umask, file_sha256, write_json
from gepwb.errors import GepwbError
from gepwb.output_checks import (  # noqa: F401 - re-exported: the runfolder API
    FILES_FORMAT,
    KINDS,
    LEGACY_NAMES,
    MANIFEST,
    RUN_FORMAT,
    OutputError,
    _check_named_file,
    _oserror,
    _real,
    check_target,
    describe_oserror,
    foreign_entries,
    is_run_folder,
    read_manifest,
)

# ----------------------------------------------------------------------------- locks


def lock_path(target: Path, kind: str) -> Path:
    """The lock file of an output: beside a run folder or file (``.NAME.gepwb-lock``), inside
    a folder of named files (``DIR/.gepwb-lock``)."""
    return target / ".gepwb-lock" if kind == "files" else \
        target.with_name(f".{target.name}.gepwb-lock")


class TargetLock:
    """An exclusive ``flock`` on an output's lock file, holding the owner's PID, so that two
    commands writing to one target cannot both claim it; the kernel drops it when the process
    ends (``kill -9`` included), and :meth:`release` removes the file."""

    def __init__(self, path: Path, fd: int) -> None:
        self.path, self.fd = path, fd

    @classmethod
    def acquire(cls, path: Path, shown: str) -> TargetLock:
        """Lock ``path`` at once, or raise :class:`OutputError` naming the holder's PID."""
        import fcntl

        for _ in range(20):  # a holder that removes the file as we open it: try again
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o644)
            except OSError as exc:
                raise _oserror(exc, "lock the output", path) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 64, 0).decode("ascii", "replace").split()
                os.close(fd)
                pid = holder[1] if len(holder) > 1 and holder[0] == "gepwb" else "unknown"
                raise OutputError(f"another gepwb command (PID {pid}) is writing {shown}; wait "
                                  "for it to finish or choose another output") from None
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(path))
            except FileNotFoundError:
                same = False
            if same:
                held = os.pread(fd, 4096, 0)
                if held and not re.fullmatch(rb"gepwb \d+\n", held):  # not ours: untouched
                    os.close(fd)
                    raise OutputError(f"refusing to use {path} as the lock of {shown}: it is a "
                                      "file gepwb did not write; move it")
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"gepwb {os.getpid()}\n".encode("ascii"), 0)
                return cls(path, fd)
            os.close(fd)
        raise OutputError(f"cannot lock {shown}: its lock file {path} keeps changing")

    def release(self) -> None:
        """Remove the lock file (while still holding the lock), then unlock."""
        if self.fd < 0:
            return
        with contextlib.suppress(OSError):
            if os.path.samestat(os.fstat(self.fd), os.stat(self.path)):
                os.unlink(self.path)
        os.close(self.fd)
        self.fd = -1


# ----------------------------------------------------------------------------- free space

#: the fixed part of a run folder (manifest, metrics, formulas, pareto, envelope, parity.png)
RUN_FOLDER_FIXED_BYTES = 192 * 1024
#: predictions.csv per row, history.csv per generation (measured: 48 and 115 bytes)
BYTES_PER_ROW = 64
BYTES_PER_GENERATION = 160
SPACE_MARGIN = 1.5


def run_folder_bytes(rows: int, generations: int = 0) -> int:
    """A measured estimate of a steady run folder's size, with :data:`SPACE_MARGIN`."""
    raw = RUN_FOLDER_FIXED_BYTES + BYTES_PER_ROW * rows + BYTES_PER_GENERATION * generations
    return int(SPACE_MARGIN * raw)


def free_bytes(path: str | os.PathLike[str]) -> int | None:
    """Bytes free for this user on the filesystem of ``path`` (its nearest existing folder)."""
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        st = os.statvfs(p)
    except OSError:
        return None
    return int(st.f_bavail) * int(st.f_frsize)


def check_space(target: str | os.PathLike[str], need: int, what: str = "output folder") -> None:
    """Refuse at once, before the computation, when the filesystem of ``target`` has less
    than ``need`` bytes free (:func:`run_folder_bytes`)."""
    free = free_bytes(target)
    if free is not None and free < need:
        raise OutputError(f"not enough free space for the {what} {target}: about "
                          f"{_size(need)} needed, {_size(free)} free; free some space or "
                          "choose another place")


def _size(n: int) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} bytes"


# ----------------------------------------------------------------------------- reservations


@dataclass
class Reservation:
    """An output checked and prepared before the computation (see :func:`reserve`)."""

    target: Path
    kind: str
    overwrite: bool
    inputs: tuple[Path, ...] = ()
    stage: Path | None = None
    created: list[Path] = field(default_factory=list)
    committed: bool = False
    lock: TargetLock | None = None


_RESERVED: dict[Path, Reservation] = {}


def _make_dirs(path: Path, created: list[Path]) -> None:
    """``mkdir -p`` that records the folders it created (to remove them on failure)."""
    missing = []
    p = path
    while not p.exists():
        missing.append(p)
        p = p.parent
    for d in reversed(missing):
        try:
            d.mkdir()
        except FileExistsError:
            continue
        except OSError as exc:
            raise _oserror(exc, "create", d) from None
        created.append(d)


def _owner_tag() -> str:
    host = re.sub(r"[^A-Za-z0-9-]", "", platform.node())[:32] or "host"
    return f"{host}-{os.getpid()}"


def _remove_stale_stages(parent: Path, name: str) -> None:
    """Remove staging folders of ``name`` left by a killed gepwb process of this machine (the
    tag holds host and PID; a folder whose process still runs, or of another host, is kept)."""
    host = _owner_tag().rsplit("-", 1)[0]
    pattern = re.compile(rf"^\.{re.escape(name)}\.{re.escape(host)}-(\d+)\.[^.]+\.staging$")
    try:
        entries = list(parent.iterdir())
    except OSError:
        return
    for entry in entries:
        m = pattern.match(entry.name)
        if not m or not entry.is_dir() or entry.is_symlink():
            continue
        try:
            os.kill(int(m.group(1)), 0)
        except ProcessLookupError:
            shutil.rmtree(entry, ignore_errors=True)
        except (PermissionError, OverflowError, ValueError):
            continue


def _make_stage(parent: Path, name: str) -> Path:
    _remove_stale_stages(parent, name)
    try:
        stage = Path(tempfile.mkdtemp(prefix=f".{name}.{_owner_tag()}.", suffix=".staging",
                                      dir=parent))
    except OSError as exc:
        raise _oserror(exc, "write in", parent) from None
    apply_umask(stage, directory=True)
    return stage


def _probe_writable(folder: Path) -> None:
    try:
        fd, tmp = tempfile.mkstemp(prefix=".gepwb-probe.", dir=folder)
    except OSError as exc:
        raise _oserror(exc, "write in", folder) from None
    os.close(fd)
    os.unlink(tmp)


def reserve(
    target: str | os.PathLike[str],
    *,
    kind: str = "run",
    overwrite: bool = False,
    inputs: Iterable[str | os.PathLike[str]] = (),
    files: Sequence[str] = (),
    role: str | None = None,
) -> Reservation:
    """Check ``target`` and prepare it (parent folders, staging folder, the lock that keeps a
    second command off it) before any computation.

    Permission and path problems surface here, as :class:`OutputError`. The reservation is
    picked up by :func:`staged_dir` for the same path; :func:`release` undoes what was prepared
    if the command never committed. ``role`` names the output in the errors (default "output
    folder" or "output file").
    """
    inputs = tuple(inputs)
    path = check_target(target, kind=kind, overwrite=overwrite, inputs=inputs, files=files)
    res = Reservation(path, kind, overwrite, tuple(_real(p) for p in inputs if p))
    role = role or ("output file" if kind == "file" else "output folder")
    try:
        if kind == "run":
            _make_dirs(path.parent, res.created)
            res.stage = _make_stage(path.parent, path.name)
            res.lock = TargetLock.acquire(lock_path(path, kind), os.fspath(target))
            check_target(path, kind=kind, overwrite=overwrite, inputs=inputs)  # now locked
        elif kind == "files":
            _make_dirs(path, res.created)
            res.lock = TargetLock.acquire(lock_path(path, kind), os.fspath(target))
            res.stage = _make_stage(path, "gepwb")
        else:
            _make_dirs(path.parent, res.created)
            _probe_writable(path.parent)
            res.lock = TargetLock.acquire(lock_path(path, kind), os.fspath(target))
    except OutputError as exc:
        release(res)
        if str(exc).startswith("cannot "):  # name the output: "output folder run: cannot ..."
            raise OutputError(f"{role} {os.fspath(target)}: {exc}") from None
        raise
    except BaseException:
        release(res)
        raise
    _RESERVED[path] = res
    return res


def release(res: Reservation) -> None:
    """Remove what :func:`reserve` prepared and the command did not commit."""
    _RESERVED.pop(res.target, None)
    if res.stage is not None and res.stage.exists():
        shutil.rmtree(res.stage, ignore_errors=True)
    res.stage = None
    if res.lock is not None:
        res.lock.release()
        res.lock = None
    if not res.committed or res.kind == "file" and not res.target.exists():
        for d in reversed(res.created):
            with contextlib.suppress(OSError):
                d.rmdir()  # only if still empty


@contextlib.contextmanager
def reserved(target: str | os.PathLike[str] | None, **kw: Any) -> Iterator[Reservation | None]:
    """``with reserved(path, kind=..., overwrite=..., inputs=...)``: reserve, then release."""
    if target is None:
        yield None
        return
    res = reserve(target, **kw)
    try:
        yield res
        if res.kind == "file":
            res.committed = True
    finally:
        release(res)


# ----------------------------------------------------------------------------- staging


def _list_files(stage: Path) -> list[str]:
    return sorted(str(p.relative_to(stage)) for p in stage.rglob("*") if p.is_file())


def _stamp_manifest(stage: Path, fmt: str) -> None:
    """Add ``format`` and ``files`` (every file written) to the staged manifest."""
    m = read_manifest(stage) or {}
    m.setdefault("format", fmt)
    if fmt == FILES_FORMAT:
        m["format"] = FILES_FORMAT
    m["files"] = [n for n in _list_files(stage) if n != MANIFEST]
    write_json(stage / MANIFEST, m)


def _commit_run(stage: Path, target: Path, overwrite: bool) -> None:
    _stamp_manifest(stage, RUN_FORMAT)
    old = None
    if os.path.lexists(target):
        # re-check: something may have appeared at the target during the computation
        if not is_run_folder(target) or not overwrite or foreign_entries(target):
            check_target(target, kind="run", overwrite=overwrite)
            raise OutputError(f"refusing to replace {target}: it changed during the run")
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old", dir=target.parent))
        os.replace(target, old / target.name)
        late = foreign_entries(old / target.name)  # written between the check and the move
        if late:
            os.replace(old / target.name, target)
            old.rmdir()
            raise OutputError(f"refusing to replace {target}: it holds files gepwb did not "
                              f"write ({', '.join(late[:3])}); move them or choose a new folder")
    try:
        os.replace(stage, target)
    except BaseException:
        if old is not None:
            os.replace(old / target.name, target)
            old.rmdir()
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _commit_files(stage: Path, target: Path, overwrite: bool, inputs: Sequence[Path]) -> None:
    if (stage / MANIFEST).exists():
        _stamp_manifest(stage, FILES_FORMAT)
    names = _list_files(stage)
    for name in names:  # every check before the first move: all or nothing
        _check_named_file(target / name, overwrite, inputs)
    for name in names:
        dest = target / name
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(stage / name, dest)
    shutil.rmtree(stage, ignore_errors=True)


def _reason(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _keep_stage(stage: Path, target: Path) -> Path | None:
    """Rename a stage that could not be committed to a visible sibling of the target (or keep
    it where it is when even that fails); None when it is gone."""
    kept = target.with_name(f"{target.name}.unsaved-{os.getpid()}")
    try:
        os.replace(stage, kept)
    except OSError:
        return stage if stage.exists() else None
    return kept


def _write_fallback(target: Path, rescue: Mapping[str, str]) -> Path | None:
    """Write the ``rescue`` files (formula.json, metrics.json) where they fit: beside the
    target (``NAME.unsaved-PID``), else in the system's temporary folder; None if nowhere."""
    from gepwb.data import atomic_write_text

    places = [lambda: target.with_name(f"{target.name}.unsaved-{os.getpid()}"),
              lambda: Path(tempfile.mkdtemp(prefix=f"gepwb-{target.name}.unsaved-",
                                            dir=tempfile.gettempdir()))]
    for place in places:
        folder = None
        try:
            folder = place()
            folder.mkdir(exist_ok=True)
            for name, text in rescue.items():
                atomic_write_text(folder / name, text)
            return folder
        except OSError:
            if folder is not None:
                shutil.rmtree(folder, ignore_errors=True)
    return None


def _salvage(stage: Path, target: Path, overwrite: bool, keep: Sequence[str],
             expected: Sequence[str], exc: BaseException,
             rescue: Mapping[str, str]) -> tuple[GepwbError | None, Path | None]:
    """After a failure while writing: commit what was written if it holds ``keep``; else keep
    the stage in sight; else write ``rescue`` elsewhere. Returns the one-line error and the
    place kept (None, None: nothing to keep)."""
    if keep and all((stage / k).is_file() for k in keep):
        written = set(_list_files(stage))
        missing = [n for n in expected if n not in written] or ["the rest"]
        try:
            _commit_run(stage, target, overwrite)
            where: Path | None = target
        except Exception:
            where = _keep_stage(stage, target)
        if where is not None:
            return GepwbError(f"writing failed ({_reason(exc)}); kept the fit in {where} "
                              f"without {', '.join(missing)}"), where
    if not rescue:
        return None, None
    where = _write_fallback(target, rescue)
    names = " and ".join(rescue)
    if where is None:
        return GepwbError(f"writing failed ({_reason(exc)}); {names} could not be written "
                          f"anywhere (not at {target.parent}, nor in "
                          f"{tempfile.gettempdir()})"), None
    return GepwbError(f"writing failed ({_reason(exc)}); kept {names} in {where} (the run "
                      f"folder {target} could not be written)"), where


def _on_failure(exc: BaseException, stage: Path, path: Path, res: Reservation | None,
                kind: str, overwrite: bool, keep: Sequence[str], expected: Sequence[str],
                rescue: Mapping[str, str]) -> GepwbError | None:
    """What :func:`staged_dir` does when writing failed: the error that says where the fit
    was kept (the reservation marked committed, the kept stage spared), or None."""
    if kind != "run" or not isinstance(exc, Exception):
        return None
    error, where = _salvage(stage, path, overwrite, keep, expected, exc, rescue)
    if error is None:
        return None
    if res is not None:
        res.committed = True
        if where == stage:
            res.stage = None  # kept: release() must not remove it
    if where != stage:
        shutil.rmtree(stage, ignore_errors=True)
    return error


def _not_committed(exc: Exception, stage: Path, path: Path, res: Reservation | None,
                   keep: Sequence[str], shown: str) -> GepwbError | None:
    """A finished stage that could not be put at ``path``: kept in sight when it holds
    ``keep`` (the error names the place), else removed (None: re-raise)."""
    kept = _keep_stage(stage, path) if keep and all((stage / k).is_file() for k in keep) \
        else None
    if kept is None:
        shutil.rmtree(stage, ignore_errors=True)
        return None
    if res is not None:
        res.committed = True
        res.stage = None  # kept where it is, or renamed: release() must not remove it
    reason = " ".join(str(exc).split()) or type(exc).__name__
    return GepwbError(f"could not put the run at {shown} ({reason}); it is kept in {kept}")


@contextlib.contextmanager
def staged_dir(
    target: str | os.PathLike[str],
    *,
    keep: Sequence[str] = (),
    expected: Sequence[str] = (),
    rescue: Mapping[str, str] | None = None,
) -> Iterator[Path]:
    """Yield a staging folder; on success its files land at ``target``, on error they vanish.

    With a :func:`reserve` reservation for ``target`` (the command line makes one), its kind,
    ``overwrite`` and staging folder are used. Without one (the Python API), ``target`` must be
    new or an earlier gepwb run folder, which is replaced. ``keep``: files that, when all are
    written before a failure, are committed anyway (the fit is not lost); the error then says
    which of ``expected`` were not written. ``rescue``: name -> text of those files, written
    beside the target or in the system's temporary folder when the stage could not hold them
    (a full disk); the error names the place, which always exists.
    """
    path = Path(os.path.abspath(target))
    res = _RESERVED.get(path)
    if res is not None and res.stage is not None and res.stage.exists():
        yield from _staged(target, path, res, res.stage, [], keep, expected, rescue)
        return
    check_target(path, kind="run", overwrite=True)
    created: list[Path] = []
    _make_dirs(path.parent, created)
    # the Python API's lock (a command line's reservation holds one already): a second
    # writer to this folder, in any process, is refused at once, naming this one's PID
    lock = None
    if res is None:
        try:
            lock = TargetLock.acquire(lock_path(path, "run"), os.fspath(target))
            check_target(path, kind="run", overwrite=True)  # now locked
        except BaseException:
            if lock is not None:
                lock.release()
            _remove_dirs(created)
            raise
    try:
        stage = _make_stage(path.parent, path.name)
        yield from _staged(target, path, None, stage, created, keep, expected, rescue)
    finally:
        if lock is not None:
            lock.release()
            _remove_dirs(created)  # the folders made for it, when left empty (the lock's)


def _remove_dirs(created: list[Path]) -> None:
    for d in reversed(created):
        with contextlib.suppress(OSError):
            d.rmdir()


def _staged(target: str | os.PathLike[str], path: Path, res: Reservation | None, stage: Path,
            created: list[Path], keep: Sequence[str], expected: Sequence[str],
            rescue: Mapping[str, str] | None) -> Iterator[Path]:
    """:func:`staged_dir`'s body: yield ``stage``, then commit it to ``path`` (the
    reservation's kind and overwrite, else a run folder replaced)."""
    kind, overwrite, inputs = (res.kind, res.overwrite, res.inputs) if res is not None \
        else ("run", True, ())
    try:
        yield stage
    except BaseException as exc:
        error = _on_failure(exc, stage, path, res, kind, overwrite, keep, expected,
                            dict(rescue or {}))
        if error is None:
            shutil.rmtree(stage, ignore_errors=True)
            _remove_dirs(created)
            raise
        raise error from None
    try:
        if kind == "files":
            _commit_files(stage, path, overwrite, inputs)
        else:
            _commit_run(stage, path, overwrite)
    except Exception as exc:
        error = _not_committed(exc, stage, path, res, keep, os.fspath(target))
        if error is None:
            raise
        raise error from None
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    if res is not None:
        res.committed = True
        res.stage = None


# ----------------------------------------------------------------------------- manifest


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
        "format": RUN_FORMAT,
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


def try_export(failed: dict[str, str], name: str, render: Any, *args: Any, **kw: Any) -> Any:
    """``render(*args, **kw)``, or None with the reason recorded in ``failed[name]``.

    An export that fails after a long fit (a formula too deep for SymPy, ...) must not lose
    the fit: the run folder is written without that file and :func:`raise_for_failed` says so.
    """
    try:
        return render(*args, **kw)
    except (Exception, RecursionError) as exc:  # noqa: BLE001 - reported, never swallowed
        text = " ".join(str(exc).split())[:200]
        failed[name] = f"{type(exc).__name__}{': ' + text if text else ''}"
        return None


def raise_for_failed(failed: Mapping[str, str], folder: str | os.PathLike[str]) -> None:
    """After writing ``folder``: one-line error naming the exports that :func:`try_export`
    could not write (``gepwb export`` can render them again from formula.json)."""
    if failed:
        first = next(iter(failed.values()))
        raise GepwbError(f"wrote {folder} without {', '.join(failed)} ({first}); the fit is in "
                         "formula.json and metrics.json")
