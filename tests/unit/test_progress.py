"""The progress helper: a start line with the estimate, an end line with the duration and the
outcome, a failure said as such; nothing at all when disabled (--json modes)."""

from __future__ import annotations

import io

import pytest

from offboard.progress import Progress, build_note, solver_step


def test_a_step_says_what_how_long_and_how_it_ended():
    out = io.StringIO()
    p = Progress(stream=out)
    with p.step("compiling", estimate_s=20, detail="once") as outcome:
        outcome.text = "cached"
    lines = out.getvalue().splitlines()
    assert lines[0] == "offboard: compiling (~20.0 s, once) ..."
    assert lines[1].startswith("offboard: compiling: done in ") and lines[1].endswith(" s (cached)")


def test_a_failed_step_is_reported_and_the_error_kept():
    out = io.StringIO()
    with pytest.raises(RuntimeError), Progress(stream=out).step("waiting"):
        raise RuntimeError("no vehicle")
    assert "offboard: waiting: failed after" in out.getvalue()


def test_disabled_progress_prints_nothing():
    out = io.StringIO()
    p = Progress(enabled=False, stream=out)
    with solver_step(p, "rti-jit"):
        pass
    p.note("x")
    assert out.getvalue() == ""


def test_build_note_reads_the_solver_build_info():
    class Solver:
        build_info = {"jit": True, "cached": False, "compile_s": 17.2}

    assert build_note(Solver()) == "compiled C in 17.2 s"
    Solver.build_info = {"jit": True, "cached": True}
    assert build_note(Solver()) == "loaded from the cache"
    assert build_note(object()) == ""
