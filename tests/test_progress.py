"""Progress as docs/usage.md promises it: off a terminal a line at least every ``interval`` seconds
while a task is open (the heartbeat names what is under way), on a terminal a bar that keeps
moving, and an end line that says how the task ended (never "done" for an interrupted run)."""
import io
import re
import threading
import time

import pytest

from apogen.progress import Progress


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


class Stamped(io.StringIO):
    """A stream that keeps the monotonic time of every line written."""

    def __init__(self):
        super().__init__()
        self.times: list[float] = []
        self.lock = threading.Lock()

    def write(self, s):
        with self.lock:
            if s.strip():
                self.times.append(time.monotonic())
            return super().write(s)

    def lines(self):
        return [re.sub(r"^\[[\d:\- ]+\] ", "", x) for x in self.getvalue().splitlines()]


def test_the_heartbeat_names_what_is_under_way_after_interval_seconds_of_silence():
    clock, out = Clock(), io.StringIO()
    p = Progress(tty=False, stream=out, interval=10.0, clock=clock, heartbeat=False)
    with p.task("deriving", total=3) as t:
        t.running("guid_cwh", "saa")
        clock.t += 9.5
        p.beat()  # not yet: the start line is 9.5 s old
        clock.t += 0.5
        p.beat()
        t.advance("guid_cwh")  # the first advance after interval seconds gets its own line
        t.running("saa", "ell")
        clock.t += 25.0
        p.beat()
        p.beat()  # once per silence
    lines = [re.sub(r"^\[[\d:\- ]+\] ", "", x) for x in out.getvalue().splitlines()]
    assert lines == ["deriving: started (3)",
                     "deriving: 0/3 done, running guid_cwh, saa (10 s)",
                     "deriving: 1/3 (guid_cwh) 10.0 s",
                     "deriving: 1/3 done, running saa, ell (35 s)",
                     "deriving: done in 35.0 s"]


@pytest.mark.parametrize("exc,word", [(KeyboardInterrupt, "interrupted after"), (RuntimeError, "failed after")])
def test_an_interrupted_or_failed_task_does_not_say_done(exc, word):
    clock, out = Clock(), io.StringIO()
    p = Progress(tty=False, stream=out, clock=clock, heartbeat=False)
    with pytest.raises(exc):
        with p.task("validating", total=5) as t:
            t.advance()
            clock.t += 4.25
            raise exc()
    last = out.getvalue().splitlines()[-1]
    assert last.endswith(f"validating: {word} 4.2 s") and "done" not in out.getvalue()


def test_the_heartbeat_thread_keeps_a_log_from_going_silent():
    out = Stamped()
    interval = 0.2
    with Progress(tty=False, stream=out, interval=interval) as p:
        with p.task("building", total=1) as t:
            t.running("the C")
            time.sleep(1.0)  # one blocking step, no advance
            t.advance()
    lines = out.lines()
    beats = [x for x in lines if x.startswith("building: 0/1 done, running the C (")]
    assert len(beats) >= 3, lines
    gaps = [b - a for a, b in zip(out.times, out.times[1:])]
    assert max(gaps) < interval + 0.3, gaps
    assert lines[-1].startswith("building: done in")


def test_quiet_prints_nothing_and_starts_no_thread():
    out = io.StringIO()
    with Progress(quiet=True, stream=out, interval=0.05) as p:
        with p.task("x", total=2) as t:
            assert not any(x.name == "apogen-progress" for x in threading.enumerate())
            time.sleep(0.15)
            t.advance()
    assert out.getvalue() == ""


def test_the_bar_keeps_moving_during_a_long_step():
    out = io.StringIO()
    with Progress(tty=True, stream=out) as p:
        with p.task("validating", total=4) as t:
            t.running("double: building the C")
            time.sleep(1.7)  # no advance: the elapsed time is redrawn all the same
    text = out.getvalue()
    assert "validating double: building the C" in text and "0/4" in text
    assert "0:00:01" in text, text[-400:]


def test_a_cold_generation_shows_a_line_within_the_interval(tmp_path, monkeypatch):
    """The parent waits on worker processes (a pool of 2): the heartbeat names the entries under
    way (slow stand-ins for the registry's entries)."""
    from apogen import pipeline
    from apogen.config import Config

    monkeypatch.setenv("APOGEN_CACHE", str(tmp_path))
    names = ["slow_a", "slow_b", "slow_c"]
    monkeypatch.setattr(pipeline, "registry", lambda: dict.fromkeys(names))

    def slow(config, name):
        time.sleep(0.7)
        return []

    monkeypatch.setattr(pipeline, "_lower_entry", slow)
    out = Stamped()
    interval = 0.3
    with Progress(tty=False, stream=out, interval=interval) as p:
        assert pipeline.lowered(Config(), progress=p, jobs=2) == []
    lines = out.lines()
    assert any(re.fullmatch(r"deriving: 0/3 done, running slow_a, slow_b \(\d s\)", x) for x in lines), lines
    assert any(re.fullmatch(r"deriving: 2/3 done, running slow_c \(\d s\)", x) for x in lines), lines
    gaps = [b - a for a, b in zip(out.times, out.times[1:])]
    assert max(gaps) < interval + 0.3, (gaps, lines)
    assert lines[-1].startswith("deriving: done in")


def test_validate_reports_its_steps_and_is_never_silent(monkeypatch, lib):
    """A short ``apogen validate`` sweep (3 cases; the LQ and guidance rows stand-ins) as one
    task: a step per generation, build and sweep, and a line within every interval."""
    from apogen.harness.check import validate as V
    from conftest import GENERATED

    monkeypatch.setattr(V, "lq_rows", lambda lib: [])
    monkeypatch.setattr(V, "guidance_rows", lambda lib, seed: [])
    out = Stamped()
    interval = 0.3
    with Progress(tty=False, stream=out, interval=interval) as p:
        rows = V.run(("double",), 3, 2011, GENERATED, extra_saa=False, progress=p)
    assert {r.function for r in rows} >= {"cwh_stm", "ell_tpbvp", "saa_vprofile"} and all(r.ok for r in rows)
    lines = out.lines()
    assert lines[0] == "validating: started (8)" and lines[-1].startswith("validating: done in"), lines
    gaps = [b - a for a, b in zip(out.times, out.times[1:])]
    assert max(gaps) < interval + 0.3, (gaps, lines)
