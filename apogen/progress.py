"""Progress of long work: a rich progress bar on a terminal, timestamped stage lines otherwise.

Everything goes to stderr, so that the results on stdout stay clean. Off a terminal (CI logs,
``2> log``) every stage prints one line when it starts and when it ends, and a counted task
prints a line at most every ``interval`` seconds, so a long run is never silent::

    [2026-12-16 18:40:02] deriving: 3/8 (guid_cwh) 12.1 s

No thread is started: the bar is redrawn when the work advances (worker processes may be
forked while it is shown).
"""
from __future__ import annotations

import contextlib
import sys
import time
from datetime import datetime


class _Task:
    def __init__(self, owner: "Progress", label: str, total: int | None):
        self.owner, self.label, self.total = owner, label, total
        self.n = 0
        self.t0 = self.last = time.monotonic()
        self._bar = None
        if owner.bar is not None:
            self._bar = owner.bar.add_task(label, total=total)
            owner.bar.refresh()

    def advance(self, what: str = "", n: int = 1) -> None:
        self.n += n
        now = time.monotonic()
        if self._bar is not None:
            self.owner.bar.update(self._bar, advance=n, description=f"{self.label} {what}".strip())
            self.owner.bar.refresh()
        elif not self.owner.quiet and (now - self.last >= self.owner.interval or self.n == self.total):
            self.last = now
            of = f"/{self.total}" if self.total else ""
            self.owner.log(f"{self.label}: {self.n}{of}{f' ({what})' if what else ''} {now - self.t0:.1f} s")

    def close(self) -> None:
        if self._bar is not None:
            self.owner.bar.remove_task(self._bar)


class Progress:
    """``with Progress() as p: with p.task("deriving", total=8) as t: ... t.advance("cwh")``.

    ``quiet`` prints nothing; ``tty`` (default: whether stderr is a terminal) picks the bar."""

    def __init__(self, quiet: bool = False, tty: bool | None = None, interval: float = 10.0, stream=None):
        self.quiet = quiet
        self.stream = stream or sys.stderr
        self.interval = interval
        self.tty = (not quiet) and (self.stream.isatty() if tty is None else tty)
        self.bar = None
        self._depth = 0

    def __enter__(self) -> "Progress":
        self._depth += 1
        if self.tty and self.bar is None:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress as RichProgress, \
                TextColumn, TimeElapsedColumn

            self.bar = RichProgress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                    TimeElapsedColumn(), console=Console(file=self.stream, force_terminal=True),
                                    auto_refresh=False, transient=True)
            self.bar.start()
        return self

    def __exit__(self, *exc) -> None:
        self._depth -= 1
        if self._depth == 0 and self.bar is not None:
            self.bar.stop()
            self.bar = None

    def log(self, message: str) -> None:
        """One stage line (timestamped off a terminal)."""
        if self.quiet:
            return
        if self.bar is not None:
            self.bar.console.print(message, highlight=False, markup=False)
        else:
            print(f"[{datetime.now():%Y-%m-%d %H:%M:%S}] {message}", file=self.stream, flush=True)

    @contextlib.contextmanager
    def task(self, label: str, total: int | None = None):
        """A counted piece of work: a bar row on a terminal, start/progress/end lines otherwise."""
        with self:
            if self.bar is None and not self.quiet:
                self.log(f"{label}: started" + (f" ({total})" if total else ""))
            t = _Task(self, label, total)
            try:
                yield t
            finally:
                t.close()
                if self.bar is None and not self.quiet:
                    self.log(f"{label}: done in {time.monotonic() - t.t0:.1f} s")
