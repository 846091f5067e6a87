"""Progress of long work: a rich progress bar on a terminal, timestamped stage lines otherwise.

Everything goes to stderr, so that the results on stdout stay clean. Off a terminal (CI logs,
``2> log``) a task prints one line when it starts and one when it ends ("done in", or
"interrupted after" / "failed after" when an exception ends it), a line at most every
``interval`` seconds as it advances, and, while it is open, a heartbeat line whenever
``interval`` seconds went by without a line, naming what is under way::

    [2026-12-16 18:40:02] deriving: 3/8 done, running guid_cwh, saa (40 s)

The heartbeat comes from one thread per open ``Progress`` (on a terminal it redraws the bar
twice a second, so that the elapsed time moves during a long step). The thread writes only under
a module lock, which a fork takes first (``os.register_at_fork``): a worker process forked while
a line or the bar is being written never inherits a held lock or half a line.
"""
from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from datetime import datetime

_LOCK = threading.RLock()


def _after_fork_in_child() -> None:
    global _LOCK
    _LOCK = threading.RLock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(before=lambda: _LOCK.acquire(), after_in_parent=lambda: _LOCK.release(),
                        after_in_child=_after_fork_in_child)

#: seconds between redraws of the bar on a terminal
_REDRAW = 0.5
#: the heartbeat comes this much before ``interval`` seconds of silence are over (the thread's
#: wake-up and the write take time too), s
_EARLY = 0.25


class _Task:
    def __init__(self, owner: "Progress", label: str, total: int | None):
        self.owner, self.label, self.total = owner, label, total
        self.n = 0
        self.under_way: tuple[str, ...] = ()
        self.t0 = self.last = owner.clock()
        self._bar = None
        if owner.bar is not None:
            with _LOCK:
                self._bar = owner.bar.add_task(label, total=total)
                owner.bar.refresh()

    def _of(self) -> str:
        return f"{self.n}/{self.total}" if self.total else f"{self.n}"

    def advance(self, what: str = "", n: int = 1) -> None:
        """``n`` more done (``what``: the piece just finished)."""
        with _LOCK:
            self.n += n
            now = self.owner.clock()
            if self._bar is not None:
                self.owner.bar.update(self._bar, advance=n, description=f"{self.label} {what}".strip())
                self.owner.bar.refresh()
            elif not self.owner.quiet and (now - self.last >= self.owner.interval or self.n == self.total):
                self.last = now
                self.owner.log(f"{self.label}: {self._of()}{f' ({what})' if what else ''} {now - self.t0:.1f} s")

    def running(self, *what: str) -> None:
        """Name the pieces under way now (the heartbeat line and the bar show them)."""
        with _LOCK:
            self.under_way = tuple(w for w in what if w)
            if self._bar is not None:
                self.owner.bar.update(self._bar, description=f"{self.label} {', '.join(self.under_way)}".strip())
                self.owner.bar.refresh()

    def status(self) -> str:
        """The heartbeat line: how many are done, what is under way, the time so far."""
        running = f", running {', '.join(self.under_way)}" if self.under_way else ""
        return f"{self.label}: {self._of()} done{running} ({self.owner.clock() - self.t0:.0f} s)"

    def close(self) -> None:
        if self._bar is not None:
            with _LOCK:
                self.owner.bar.remove_task(self._bar)


class Progress:
    """``with Progress() as p: with p.task("deriving", total=8) as t: t.running("cwh"); ... t.advance("cwh")``.

    ``quiet`` prints nothing; ``tty`` (default: whether the stream is a terminal) picks the bar;
    ``interval``: the longest silence off a terminal while a task is open, s; ``clock``: the time
    source (seconds); ``heartbeat``: whether a thread calls ``beat`` (off: only the work's own
    calls write)."""

    def __init__(self, quiet: bool = False, tty: bool | None = None, interval: float = 10.0, stream=None,
                 clock=time.monotonic, heartbeat: bool = True):
        self.quiet = quiet
        self.stream = stream or sys.stderr
        self.interval = interval
        self.clock = clock
        self.tty = (not quiet) and (self.stream.isatty() if tty is None else tty)
        self.bar = None
        self._depth = 0
        self._tasks: list[_Task] = []
        self._last = clock()  # when the last line was written
        self._heartbeat = heartbeat and not quiet
        self._stop: threading.Event | None = None
        self._thread: threading.Thread | None = None

    def __enter__(self) -> "Progress":
        self._depth += 1
        if self._depth == 1:
            if self.tty and self.bar is None:
                from rich.console import Console
                from rich.progress import BarColumn, MofNCompleteColumn, Progress as RichProgress, \
                    TextColumn, TimeElapsedColumn

                with _LOCK:
                    self.bar = RichProgress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                            TimeElapsedColumn(), console=Console(file=self.stream, force_terminal=True),
                                            auto_refresh=False, transient=True)
                    self.bar.start()
            if self._heartbeat:
                self._stop = threading.Event()
                self._thread = threading.Thread(target=self._beating, args=(self._stop,), daemon=True,
                                                name="apogen-progress")
                self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._depth -= 1
        if self._depth == 0:
            if self._thread is not None:
                self._stop.set()
                self._thread.join()
                self._thread = self._stop = None
            if self.bar is not None:
                with _LOCK:
                    self.bar.stop()
                    self.bar = None

    def _beating(self, stop: threading.Event) -> None:
        while True:
            wait = _REDRAW if self.bar is not None else self._last + self.interval - _EARLY - self.clock()
            if stop.wait(max(0.05, wait)):
                return
            try:
                self.beat()
            except (OSError, ValueError):  # the stream is gone (a closed pipe): no more beats
                return

    def beat(self) -> None:
        """The heartbeat (called by the thread): on a terminal redraw the bar; otherwise, if a task
        is open and no line was written for (about) ``interval`` seconds, the innermost task's status."""
        with _LOCK:
            if self.bar is not None:
                self.bar.refresh()
            elif self._tasks and not self.quiet and self.clock() - self._last >= self.interval - _EARLY:
                self.log(self._tasks[-1].status())

    def log(self, message: str) -> None:
        """One stage line (timestamped off a terminal)."""
        if self.quiet:
            return
        with _LOCK:
            if self.bar is not None:
                self.bar.console.print(message, highlight=False, markup=False)
            else:
                print(f"[{datetime.now():%Y-%m-%d %H:%M:%S}] {message}", file=self.stream, flush=True)
            self._last = self.clock()

    @contextlib.contextmanager
    def task(self, label: str, total: int | None = None):
        """A counted piece of work: a bar row on a terminal, start/progress/heartbeat/end lines
        otherwise. The end line says how it ended: done, interrupted (KeyboardInterrupt) or failed."""
        with self:
            lines = self.bar is None and not self.quiet
            if lines:
                self.log(f"{label}: started" + (f" ({total})" if total else ""))
            t = _Task(self, label, total)
            with _LOCK:
                self._tasks.append(t)
            end = "failed after"
            try:
                yield t
                end = "done in"
            except KeyboardInterrupt:
                end = "interrupted after"
                raise
            finally:
                with _LOCK:
                    self._tasks.remove(t)
                t.close()
                if lines:
                    self.log(f"{label}: {end} {self.clock() - t.t0:.1f} s")
