"""Progress on stderr for the steps a user waits on (solver compile, connect, experiment).

One helper for every command: `with progress.step("compiling the solver", estimate_s=20): ...`
says what is happening and how long it should take, then how long it took. On a terminal it
is a rich spinner with the elapsed time; piped (CI, logs) it is one plain line when a step
starts and one when it ends. Disabled (`--json` modes) it prints nothing. Never on stdout,
so tables and JSON there stay clean.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Iterator
from typing import TextIO


def _fmt_s(seconds: float) -> str:
    return f"{seconds:.1f} s" if seconds < 60 else f"{seconds // 60:.0f} min {seconds % 60:02.0f} s"


class StepOutcome:
    """What a step found out, for its closing line (e.g. "cached", "12 rows recovered")."""

    def __init__(self) -> None:
        self.text = ""


class Progress:
    """Step-by-step progress for one command; `enabled=False` makes every call a no-op."""

    def __init__(self, enabled: bool = True, stream: TextIO | None = None, prog: str = "offboard"):
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.prog = prog
        self.live = enabled and bool(getattr(self.stream, "isatty", lambda: False)())

    def note(self, text: str) -> None:
        """One line, no timing."""
        if self.enabled:
            print(f"{self.prog}: {text}", file=self.stream, flush=True)

    @contextlib.contextmanager
    def step(self, what: str, estimate_s: float | None = None, detail: str = "") -> Iterator[StepOutcome]:
        """Report `what` (with `estimate_s` when known, `detail` when there is more to say)
        while the block runs, then its duration and the outcome the block set on the yielded
        StepOutcome; a failure is reported as such and re-raised."""
        outcome = StepOutcome()
        if not self.enabled:
            yield outcome
            return
        hint = f"~{_fmt_s(estimate_s)}" if estimate_s is not None else ""
        hint = ", ".join(h for h in (hint, detail) if h)
        started = time.monotonic()
        spinner = self._spinner(what, hint) if self.live else None
        if spinner is None:
            print(f"{self.prog}: {what}{f' ({hint})' if hint else ''} ...", file=self.stream, flush=True)
        ok = False
        try:
            yield outcome
            ok = True
        finally:
            if spinner is not None:
                spinner.stop()
            took = _fmt_s(time.monotonic() - started)
            said = f"done in {took}" if ok else f"failed after {took}"
            print(
                f"{self.prog}: {what}: {said}{f' ({outcome.text})' if outcome.text else ''}",
                file=self.stream,
                flush=True,
            )

    def _spinner(self, what: str, hint: str):
        from rich.console import Console
        from rich.progress import Progress as RichProgress
        from rich.progress import SpinnerColumn, TextColumn, TimeElapsedColumn

        bar = RichProgress(
            SpinnerColumn(),
            TextColumn(f"{self.prog}: {what}"),
            TimeElapsedColumn(),
            TextColumn(f"({hint})" if hint else ""),
            transient=True,
            console=Console(file=self.stream),
        )
        bar.add_task(what, total=None)
        bar.start()
        return bar


QUIET = Progress(enabled=False)


JIT_COMPILE_ESTIMATE_S = 5.0  # gcc -O2 of the generated C, with room for a loaded host (the linearisation is a loop)


@contextlib.contextmanager
def solver_step(progress: Progress, solver: str) -> Iterator[StepOutcome]:
    """The NMPC solver's construction: for a `-jit` backend the first start compiles C
    (cached per problem afterwards), which is the longest silent wait a user meets. The
    block sets `outcome.text = build_note(solver_object)`."""
    jit = solver.endswith("-jit")
    with progress.step(
        f"preparing the NMPC solver ({solver})",
        estimate_s=JIT_COMPILE_ESTIMATE_S if jit else None,
        detail="compiled once, then loaded from the cache in < 1 s" if jit else "",
    ) as outcome:
        yield outcome


def build_note(solver) -> str:
    """'loaded from the cache' / 'compiled C in 17.2 s' from a solver's build_info (if any)."""
    info = getattr(solver, "build_info", None) or {}
    if info.get("jit_error"):
        return f"no C build, running without -jit: {info['jit_error'][:80]}"
    if not info.get("jit"):
        return ""
    return "loaded from the cache" if info.get("cached") else f"compiled C in {info.get('compile_s', 0):.1f} s"
