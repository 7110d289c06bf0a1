"""offboard run's log lines: while the flight loop runs a blocked stdout never holds the loop; order is kept."""

import threading

from offboard.commands.run import LogLines


def test_a_blocked_stdout_never_holds_the_flying_thread_and_nothing_is_lost_or_reordered():
    release, printed, writers = threading.Event(), [], set()

    def write(line):
        writers.add(threading.current_thread().name)
        release.wait(timeout=5)  # a file under disk writeback, a terminal nobody reads
        printed.append(line)

    lines = LogLines(write)
    lines.start_thread()
    for k in range(50):  # returns at once although the writer is stuck on line 0
        lines(f"line {k}")
    assert len(printed) == 0
    release.set()
    lines.stop_thread()
    assert printed == [f"line {k}" for k in range(50)] and writers == {"offboard-log"}


def test_outside_the_loop_a_line_is_printed_before_the_call_returns():
    printed = []
    lines = LogLines(printed.append)
    lines("before")
    assert printed == ["before"]
    lines.start_thread()
    lines.stop_thread()
    lines("after")
    assert printed == ["before", "after"]
