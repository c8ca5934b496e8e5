"""Checks made before a command computes anything (issue 22): what it will write, how many
workers it starts, and the notes a user should see first.

:func:`preflight` runs in :func:`gepwb.cli.main.main` right after the command's output is
reserved (:mod:`gepwb.runfolder`: the run folder, a predict ``--out`` or a ``--json`` file are
probed and locked there), so a bad place is refused within seconds of the start:

- ``--checkpoint``: an existing checkpoint must be a regular file (a FIFO is never read), and
  the folder it goes in must be writable (``checkpoint CK: cannot write in DIR: ...``);
- ``--jobs``: capped at the number of runs (compact runs included) and of the cores this
  process may use, with a note (``--jobs 1000`` on two runs starts two workers, not 1000);
- a checkpoint that will be resumed is said so (``resumed from checkpoint CK (generation N)``);
- a population too large for the memory, a simulation of astronomic length: refused at once;
- the free space a run folder will need (:func:`gepwb.runfolder.run_folder_bytes` for the rows
  of the command's input files and its generations): every command that writes one is refused
  at once on a filesystem that has less (``gepwb evolve`` checks again once its data is read).
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from gepwb.cli.common import OUTPUT_SPEC
from gepwb.cli.console import Console
from gepwb.runfolder import OutputError, check_space, run_folder_bytes


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except (AttributeError, OSError):
        return max(os.cpu_count() or 1, 1)


def total_runs(args: argparse.Namespace) -> int | None:
    """The runs a command makes (``--runs`` plus the compact runs), None when it has none."""
    runs = getattr(args, "runs", None)
    if not isinstance(runs, int) or isinstance(runs, bool):
        return None
    if "compact_runs" in vars(args):
        from gepwb.cli.evolve import compact_runs

        return runs + compact_runs(args)
    return runs


def cap_jobs(args: argparse.Namespace, console: Console) -> None:
    """Cap ``args.jobs`` at the runs and the usable cores (joblib's negative counts resolved),
    saying so in a note when it changes."""
    jobs = getattr(args, "jobs", None)
    if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs == 1:
        return
    cores = usable_cores()
    wanted = jobs if jobs > 0 else max(cores + 1 + jobs, 1)
    remote = getattr(args, "backend", None) == "dask" and getattr(args, "scheduler", None)
    runs = total_runs(args)
    limits = [n for n in (runs, None if remote else cores) if n is not None]
    cap = max(min([wanted, *limits]), 1)
    if cap != jobs:
        why = []
        if runs is not None and cap == runs:
            why.append(f"{runs} run{'s' if runs != 1 else ''}, compact ones included")
        if not remote and cap == cores:
            why.append(f"{cores} usable core{'s' if cores != 1 else ''}")
        if jobs > 0:
            console.note(f"--jobs {jobs} capped at {cap} ({'; '.join(why) or 'joblib'})")
        args.jobs = cap


def checkpoint_files(args: argparse.Namespace) -> list[Path]:
    """The checkpoint files a GEP command will read and write (one per run, as the engine
    names them: FILE, or FILE.run0, FILE.run1, ..., and FILE.compact0, ...)."""
    ck = getattr(args, "checkpoint", None)
    if not isinstance(ck, str) or not ck:
        return []
    runs = getattr(args, "runs", 1) or 1
    compact = 0
    if "compact_runs" in vars(args):
        from gepwb.cli.evolve import compact_runs

        compact = compact_runs(args)
    names = [ck] if runs == 1 else [f"{ck}.run{k}" for k in range(runs)]
    return [Path(n) for n in names + [f"{ck}.compact{j}" for j in range(compact)]]


def _probe_folder(path: Path, shown: str) -> None:
    """Refuse ``path`` (a file to be written) unless its folder, or the nearest existing folder
    above it, is a folder gepwb can create a file in."""
    folder = Path(os.path.abspath(path)).parent
    while not os.path.lexists(folder) and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise OutputError(f"checkpoint {shown}: cannot write in {folder}: not a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".gepwb-probe.", dir=folder)
    except OSError as exc:
        raise OutputError(f"checkpoint {shown}: cannot write in {folder}: "
                          f"{exc.strerror or exc} (checked before the run)") from None
    os.close(fd)
    os.unlink(tmp)


def check_checkpoints(args: argparse.Namespace, console: Console) -> None:
    """Every checkpoint file: an existing one is a regular file (said to be resumed, with its
    generation), and its folder is writable; before any computation."""
    from gepwb.data import open_regular
    from gepwb.engine.checkpoint import saved_generation

    for path in checkpoint_files(args):
        if os.path.lexists(path):
            os.close(open_regular(path, "checkpoint"))
            gen = saved_generation(path)
            if gen is not None:
                console.note(f"resumed from checkpoint {path} (generation {gen})")
        _probe_folder(path, str(path))


#: the most samples a simulation may ask for (``--duration`` / ``--sample-time``)
MAX_SAMPLES = 10_000_000
#: share of the available memory the population arrays may take
MEMORY_SHARE = 0.5


def check_samples(args: argparse.Namespace) -> None:
    """A simulation's ``--duration`` over its step (``--sample-time`` or ``--dt``): both
    positive, and at most :data:`MAX_SAMPLES` samples (an astronomic count would exhaust the
    memory after a long wait)."""
    duration = getattr(args, "duration", None)
    flag = "--sample-time" if getattr(args, "sample_time", None) is not None else "--dt"
    step = getattr(args, "sample_time", None) or getattr(args, "dt", None)
    if not isinstance(duration, float) or not isinstance(step, float):
        return
    if duration <= 0 or step <= 0:
        raise _usage(f"--duration and {flag} must be positive, got {duration!r} and {step!r}")
    if duration / step > MAX_SAMPLES:
        raise _usage(f"--duration {duration:g} at {flag} {step:g} asks for {duration / step:.3g} "
                     f"samples, more than the limit of {MAX_SAMPLES:,}")


def _usage(message: str) -> Exception:
    from gepwb.errors import GepwbError

    return GepwbError(message)


def available_memory() -> int | None:
    """Bytes of memory available now (Linux ``MemAvailable``), None elsewhere."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_memory(args: argparse.Namespace) -> None:
    """A GEP population whose arrays (symbols and constants, parents, offspring and the
    archive: four copies) would take more than :data:`MEMORY_SHARE` of the available memory
    is refused at once, naming the flags, instead of failing with "out of memory"."""
    sizes = [getattr(args, k, None) for k in ("population", "head", "genes", "n_constants")]
    if not all(isinstance(v, int) for v in sizes):
        return
    population, head, genes, n_constants = sizes
    need = 4 * 8 * population * genes * (2 * head + 1 + n_constants)
    free = available_memory()
    if free is not None and need > MEMORY_SHARE * free:
        raise _usage(f"--population {population} x --genes {genes} x (--head {head}, "
                     f"--n-constants {n_constants}) needs about {need / 1e9:.3g} GB of memory, "
                     f"more than the {MEMORY_SHARE * free / 1e9:.3g} GB it may use here; make "
                     "them smaller")


def count_lines(path: str, chunk: int = 1 << 20) -> int:
    """Lines of a regular file (its rows, header included), read a MB at a time."""
    lines = 0
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            lines += block.count(b"\n")
    return lines


def check_run_space(args: argparse.Namespace) -> None:
    """A command that writes a run folder is refused before any computation when the folder's
    filesystem has less free space than the folder will take (its measured size for the most
    rows among the command's input files and for its generations, with a margin)."""
    spec = getattr(args, OUTPUT_SPEC, None)
    target = getattr(args, spec[1], None) if spec else None
    if not spec or spec[0] != "run" or not isinstance(target, (str, os.PathLike)):
        return
    dest = spec[1]
    files = [v for k, v in vars(args).items()
             if k != dest and isinstance(v, str) and v and os.path.isfile(v)]
    rows = max((count_lines(f) for f in files), default=0)
    generations = getattr(args, "generations", 0)
    generations = generations if isinstance(generations, int) and generations > 0 else 0
    check_space(target, run_folder_bytes(rows, generations))


def preflight(args: argparse.Namespace) -> None:
    """Every check of this module, in order (see the module docstring)."""
    console = Console.from_args(args)
    check_samples(args)
    check_memory(args)
    check_run_space(args)
    check_checkpoints(args, console)
    cap_jobs(args, console)
