"""What a command says on stderr while it works: one progress bar, stage lines, notes, warnings.

stdout is kept for the summary (:mod:`gepwb.cli.summary`), so scripts can read it; everything
here goes to stderr. ``--quiet`` silences it all, ``--verbose`` adds stage timings and the
library warnings in full.

- :class:`RunBar`: one bar over all the work, runs x generations. It is drawn from the first
  generation on, so numba's compilation (see :func:`numba_cache_missing`) does not spoil its
  rate and ETA, and its final line stays.
- :meth:`Console.stage`: ``gepwb: exporting the formula ... done (2.1 s)``.
- :meth:`Console.warnings`: library warnings (numpy's RuntimeWarning, numba's, ...) are caught
  and summed up once per source in our words.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

_GEPWB_DIR = str(Path(__file__).resolve().parents[1])


def numba_cache_missing() -> bool:
    """True when the compiled evaluator is used and numba has no cached build of it yet."""
    if os.environ.get("GEPWB_DISABLE_NUMBA"):
        return False
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    import gepwb.engine

    engine_dir = Path(gepwb.engine.__file__).resolve().parent
    cache_dir = os.environ.get("NUMBA_CACHE_DIR")
    places = [engine_dir / "__pycache__"]
    if cache_dir:
        places.append(Path(cache_dir))
    return not any(any(p.rglob("*.nbi")) for p in places if p.is_dir())


def compile_note(console: Console, evaluator: str) -> None:
    """Say that numba compiles the evaluator, when it will (the first run after install)."""
    if evaluator != "numpy" and numba_cache_missing():
        console.note("compiling the evaluator with numba (first run only; cached afterwards)")


class RunBar:
    """A tqdm bar over ``n_runs * generations`` generations, updated per run and generation."""

    def __init__(self, console: Console, n_runs: int, generations: int, desc: str) -> None:
        self.console = console
        self.n_runs = int(n_runs)
        self.generations = int(generations)
        self.desc = desc
        self.done: dict[int, int] = {}
        self.best: float | None = None
        self._bar: Any = None
        self._reports = 0

    @property
    def total(self) -> int:
        return self.n_runs * self.generations

    @property
    def n_done(self) -> int:
        """Generations finished over all runs (what the bar shows)."""
        return min(sum(self.done.values()), self.total)

    def _draw(self, final: bool = False) -> None:
        """Update the bar; it is created at the second report (the first generation after
        numba's compilation), starting from the work already done, so that its rate and ETA
        are those of the evolution itself."""
        if not self.console.show_progress:
            return
        n = self.n_done
        self._reports += 1
        if self._bar is None:
            if self._reports < 2 and not final:
                return
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, initial=n, unit="gen", desc=self.desc,
                             leave=True, file=self.console.stream, dynamic_ncols=True)
        if self.best is not None:
            self._bar.set_postfix_str(f"best loss {self.best:.4g}", refresh=False)
        self._bar.update(n - self._bar.n)

    def on_generation(self, run: int, generation: int, best_loss: float | None = None) -> None:
        """Run ``run`` (0-based) has finished generation ``generation`` (1-based)."""
        self.done[int(run)] = max(self.done.get(int(run), 0), int(generation))
        if best_loss is not None and (self.best is None or best_loss < self.best):
            self.best = float(best_loss)
        self._draw()

    def legacy(self, count: int) -> None:
        """The engine's plain ``progress(k)``: the generation of a single run, or the number of
        finished runs when there are several."""
        if self.n_runs == 1:
            self.on_generation(0, count)
        else:
            for k in range(count):
                self.done[k] = self.generations
            self._draw()

    def close(self, completed: bool = True) -> None:
        """Complete the bar (a run may stop early at its target) and leave its final line."""
        if completed and self._reports:
            for k in range(self.n_runs):
                self.done[k] = self.generations
            self._draw(final=True)
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class Console:
    """stderr output of one command, shaped by ``--quiet`` / ``--verbose`` / ``--no-progress``."""

    def __init__(self, *, quiet: bool = False, verbose: bool = False, progress: bool = True,
                 stream: TextIO | None = None) -> None:
        self.quiet = quiet
        self.verbose = verbose and not quiet
        self.show_progress = progress and not quiet
        self.stream = stream if stream is not None else sys.stderr
        self._bar: RunBar | None = None

    @classmethod
    def from_args(cls, args: Any) -> Console:
        return cls(quiet=bool(getattr(args, "quiet", False)),
                   verbose=bool(getattr(args, "verbose", False)),
                   progress=not getattr(args, "no_progress", False))

    def say(self, text: str) -> None:
        if not self.quiet:
            print(f"gepwb: {text}", file=self.stream, flush=True)

    def note(self, text: str) -> None:
        self.say(f"note: {text}")

    def detail(self, text: str) -> None:
        if self.verbose:
            self.say(text)

    def run_bar(self, n_runs: int, generations: int, desc: str = "evolving") -> RunBar:
        """The bar of this command's evolution; a stage line that follows closes it."""
        self._bar = RunBar(self, n_runs, generations, desc)
        return self._bar

    def close_bar(self, completed: bool = True) -> None:
        """Leave the bar's final line (``completed=False`` after a failure: as it stood)."""
        bar, self._bar = self._bar, None
        if bar is not None:
            bar.close(completed)

    @contextlib.contextmanager
    def stage(self, text: str, delay: float = 0.3) -> Iterator[None]:
        """``gepwb: TEXT ...`` on stderr when the step is still running after ``delay`` s (a
        quick step, or one that fails at once, says nothing); ``--verbose`` adds its time."""
        import threading

        self.close_bar()
        t0 = time.perf_counter()
        timer = threading.Timer(delay, self.say, args=(f"{text} ...",))
        timer.daemon = True
        if not self.quiet:
            timer.start()
        try:
            yield
        finally:
            timer.cancel()
        self.detail(f"{text}: done in {time.perf_counter() - t0:.2f} s")

    @contextlib.contextmanager
    def warnings(self) -> Iterator[None]:
        """Catch library warnings; afterwards say once per source what they were about."""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("default")
            yield
        self.report_warnings(caught)

    def report_warnings(self, caught: list[warnings.WarningMessage]) -> None:
        """One note per library; numpy's floating-point warnings raised inside gepwb (a
        candidate formula that overflows or divides by zero, which the fitness then ranks
        last) are expected and shown only with ``--verbose``."""
        groups: dict[str, list[warnings.WarningMessage]] = {}
        for w in caught:
            groups.setdefault(_source(w), []).append(w)
        for source, items in groups.items():
            first = str(items[0].message).splitlines()[0] if str(items[0].message) else ""
            more = f" (and {len(items) - 1} more)" if len(items) > 1 else ""
            if source == "gepwb arithmetic":
                self.detail(f"note: numpy reported '{first}'{more} while evaluating candidate "
                            "or rounded formulas; non-finite values are ranked last")
            else:
                self.note(f"{source} reported '{first}'{more}")
            if self.verbose:
                for w in items:
                    self.say(f"  {w.category.__name__} at {w.filename}:{w.lineno}: {w.message}")


def _source(w: warnings.WarningMessage) -> str:
    """Which library a warning came from, in words."""
    name = w.category.__name__
    path = str(w.filename)
    if "numba" in name.lower() or f"{os.sep}numba{os.sep}" in path:
        return "numba (the compiler of the evaluator)"
    if issubclass(w.category, RuntimeWarning) and path.startswith(_GEPWB_DIR):
        return "gepwb arithmetic"
    if f"{os.sep}numpy{os.sep}" in path:
        return "numpy"
    for lib in ("torch", "scipy", "sympy", "joblib", "matplotlib", "deap", "sklearn"):
        if f"{os.sep}{lib}{os.sep}" in path:
            return lib
    return "a library"
