"""The docs' result tables and quoted figures, generated from committed results files and checked.

README.md and every docs/**/*.md may hold two kinds of marker, each naming its source:

    <!-- table: experiment docs/results/paper.json -->
    ...generated block...
    <!-- /table -->

    the observer tracks to <!-- fig docs/results/paper.json mod.pos_rmse_after_10s_m .3f -->0.114 m

A table block is regenerated whole from its kind and arguments. A figure marker is followed by the
figure itself: KEY is a dotted path into the JSON (list items by index), FMT a format spec for a
number (`.3f`, `.2g`, `d`) or `s` for a string cell quoted as it is stored. In a merged flight
table, KEY `cell:AUTOPILOT/CONFIG/CONTROLLER/STAT` is a statistic over one cell's completed flights
(STAT: median, min, max of rmse after 10 s, or ratio to nominal's median).

`python scripts/readme_tables.py` checks every block and figure in every file (exit 1 and a diff
when one differs, as tests/unit/test_readme_tables.py and tests/unit/test_doc_figures.py do);
`--write` regenerates them. A results file holds the output of the command in its
`_meta.command_line`; to refresh one, run that command, copy its output over the file, then
`--write`.

Kinds: `experiment` (the table `offboard experiment` prints, without the solver-time column:
that depends on the machine and its load; `offboard bench` measures it), `summary` (one row per
controller: rmse after 10 s and its ratio to nominal's), `autopilot` (rmse after 10 s, time at a
bound per axis and limit cycles, one row per plant and controller, from several files), `real`
(flights on real autopilots: the rows `benchmarks/real_autopilots.py --markdown ... --save` merged,
one per cell), `real-flights` (the same file, every flight of a cell in its row), `real-short` (the
same file, one row per autopilot and vehicle file, one column per controller), `rows` (a table
stored as `columns` and `rows`), `text` (a console block stored as `lines`), `results` (the
results files under a folder, each with the command that made it).
"""

from __future__ import annotations

import argparse
import difflib
import json
import os
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from offboard.experiment.report import format_table  # noqa: E402

MARKER = re.compile(r"<!-- table: (?P<kind>[\w-]+) (?P<args>[^>]*?) -->\n(?P<body>.*?)<!-- /table -->\n", re.S)
FIGURE = re.compile(r"<!-- fig (?P<path>\S+) (?P<key>\S+) (?P<fmt>\S+) -->")
NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def doc_files() -> list[Path]:
    """Every file whose markers are checked: README.md and docs/**/*.md."""
    return [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]


def _load(path: str) -> dict:
    return json.loads((REPO / path).read_text())


def _experiment(args: str) -> str:
    return "```\n" + format_table(_load(args.strip()), timing=False) + "\n```\n"


def _summary(args: str) -> str:
    """args: FILE [controller,controller,...]: rmse after 10 s per controller, and over nominal's."""
    path, *names = args.split()
    results = _load(path)
    wanted = names[0].split(",") if names else [k for k in results if not k.startswith("_")]
    base = results["nominal"]["pos_rmse_after_10s_m"]
    lines = ["| controller | rmse after 10 s [m] | vs nominal |", "|---|---|---|"]
    for name in wanted:
        rmse = results[name]["pos_rmse_after_10s_m"]
        lines.append(f"| {name} | {rmse:.3f} | {rmse / base:.3f} |")
    return "\n".join(lines) + "\n"


def _pct(values) -> str:
    return "/".join(f"{100 * v:.2g}" if v else "0" for v in values)


def _cycle(hz) -> str:
    found = [f for f in hz if f is not None]
    if not found:
        return "none"
    lo, hi = min(found), max(found)
    return f"{lo:.2f} Hz" if abs(hi - lo) < 5e-3 else f"{lo:.2f}-{hi:.2f} Hz"


def _autopilot(args: str) -> str:
    """args: PLANT=FILE:controller,controller ... (plant names may use '_' for spaces)."""
    lines = [
        "| plant | controller | rmse after 10 s [m] | at bound % x/y/z/yaw | limit cycle |",
        "|---|---|---|---|---|",
    ]
    for item in args.split():
        plant, _, rest = item.partition("=")
        path, _, names = rest.partition(":")
        results = _load(path)
        for name in names.split(","):
            r = results[name]
            lines.append(
                f"| {plant.replace('_', ' ')} | {name} | {r['pos_rmse_after_10s_m']:.3f} | "
                f"{_pct(r['chatter']['at_bound_fraction'])} | {_cycle(r['chatter']['limit_cycle_hz'])} |"
            )
    return "\n".join(lines) + "\n"


def _median(values):
    v = sorted(values)
    n = len(v)
    return (v[n // 2] + v[(n - 1) // 2]) / 2 if n else float("nan")


def _cells(flights: list[dict]) -> dict:
    cells: dict = {}
    for r in flights:
        cells.setdefault((r["autopilot"], r["config"], r["controller"]), []).append(r)
    return cells


def _completed(rs: list[dict]) -> list[dict]:
    return [r for r in rs if r.get("rmse_after_10s_m") is not None and r["exit"] == 0]


def _nominal_medians(cells: dict) -> dict:
    return {
        (a, c): _median([r["rmse_after_10s_m"] for r in _completed(rs)])
        for (a, c, k), rs in cells.items()
        if k == "nominal"
    }


def _real(args: str) -> str:
    """args: a merged flight table (benchmarks/real_autopilots.py --markdown ... --save FILE): one row per
    autopilot, config and controller, the median and range of rmse after 10 s over its completed flights."""
    cells = _cells(_load(args.strip())["flights"])
    nominal = _nominal_medians(cells)
    head = (
        "| autopilot | config | controller | flights (exit 0) | rmse after 10 s [m], median (range) | vs nominal "
        "| at bound after 10 s, worst % | limit cycle | guard flagged, longest s | solver failures |"
    )
    lines = [head, "|---|---|---|---|---|---|---|---|---|---|"]
    for (ap, cfg, ctl), rs in cells.items():
        ok = _completed(rs)
        rmse = [r["rmse_after_10s_m"] for r in ok]
        ratio = _median(rmse) / nominal[(ap, cfg)] if rmse and (ap, cfg) in nominal else float("nan")
        bound = max((100 * r["residual"]["at_bound_after_10s"] for r in ok if r.get("residual")), default=0.0)
        cycles = sorted({f"{v:.2f} Hz" for r in ok for v in (r.get("limit_cycle_hz") or []) if v}) or ["none"]
        span = f"{_median(rmse):.3f} ({min(rmse):.3f}-{max(rmse):.3f})" if rmse else "-"
        flagged = max((r.get("guard_longest_cycle_s") or 0.0 for r in ok), default=0.0)
        lines.append(
            f"| {ap} | {cfg} | {ctl} | {len(rs)} ({len(ok)}) | {span} | {ratio:.2f} | {bound:.1f} | "
            f"{', '.join(cycles)} | {flagged:.1f} | {sum(r.get('solver_failures') or 0 for r in ok)} |"
        )
    return "\n".join(lines) + "\n"


def _real_flights(args: str) -> str:
    """args: the same merged flight table; one row per cell with every flight's figures in turn."""
    cells = _cells(_load(args.strip())["flights"])
    nominal = _nominal_medians(cells)
    head = (
        "| autopilot | config | controller | flights | rmse after 10 s [m] | vs nominal "
        "| at bound, worst axis % (after 10 s) | limit cycle | guard (longest flagged s) | solver failures "
        "| loop p99 [ms] | longest step gap [s] | exit |"
    )
    lines = [head, "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for (ap, cfg, ctl), rs in cells.items():
        ok = _completed(rs)
        rmse = [r["rmse_after_10s_m"] for r in ok]
        ratio = _median(rmse) / nominal[(ap, cfg)] if rmse and (ap, cfg) in nominal else float("nan")
        cycles = sorted({f"{v:.2f} Hz" for r in rs for v in (r.get("limit_cycle_hz") or []) if v}) or ["none"]

        def each(fmt, rows=rs):
            return " / ".join(fmt(r) for r in rows)

        def bound(r):
            return f"{100 * r['at_bound_max']:.1f} ({100 * r['residual']['at_bound_after_10s']:.1f})"

        cells_out = [
            ap,
            cfg,
            ctl,
            str(len(rs)),
            each(lambda r: f"{r['rmse_after_10s_m']:.3f}", ok),
            f"{ratio:.2f}",
            each(bound),
            ", ".join(cycles),
            ", ".join(f"{r['guard_level']} ({r['guard_longest_cycle_s'] or 0.0:.1f})" for r in rs),
            str(sum(r.get("solver_failures") or 0 for r in rs)),
            each(lambda r: f"{r['loop_p99_ms']:.0f}"),
            each(lambda r: f"{r['residual']['max_gap_s']:.2f}"),
            " ".join(str(r["exit"]) for r in rs),
        ]
        lines.append("| " + " | ".join(cells_out) + " |")
    return "\n".join(lines) + "\n"


def _real_short(args: str) -> str:
    """args: the merged flight table; one row per autopilot and vehicle file, the median rmse after 10 s
    of each controller and, for the others, its ratio to nominal's."""
    cells = _cells(_load(args.strip())["flights"])
    nominal = _nominal_medians(cells)
    names = list(dict.fromkeys(k for (_, _, k) in cells))
    lines = [
        "| autopilot | vehicle file | " + " | ".join(names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for ap, cfg in dict.fromkeys((a, c) for (a, c, _) in cells):
        row = []
        for name in names:
            rmse = _median([r["rmse_after_10s_m"] for r in _completed(cells.get((ap, cfg, name), []))])
            base = nominal[(ap, cfg)]
            row.append(f"{rmse:.3f}" if name == "nominal" else f"{rmse:.3f} ({rmse / base:.2f}x)")
        lines.append(f"| {ap} | {cfg} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def cell_figure(flights: list[dict], query: str) -> float:
    """`AUTOPILOT/CONFIG/CONTROLLER/STAT` over a cell's completed flights: STAT is median, min, max
    (of rmse after 10 s) or ratio (median over nominal's median on the same autopilot and file)."""
    ap, cfg, ctl, stat = query.split("/")
    cells = _cells(flights)
    rmse = [r["rmse_after_10s_m"] for r in _completed(cells[(ap, cfg, ctl)])]
    if stat == "ratio":
        return _median(rmse) / _nominal_medians(cells)[(ap, cfg)]
    return {"median": _median, "min": min, "max": max}[stat](rmse)


def _rows(args: str) -> str:
    """args: FILE holding `columns` (header cells) and `rows` (lists of cells, stored as printed)."""
    table = _load(args.strip())
    cols = table["columns"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in table["rows"]:
        assert len(row) == len(cols), (args, row)
        lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |")
    return "\n".join(lines) + "\n"


def _text(args: str) -> str:
    """args: FILE holding `lines`, a console block as the command printed it."""
    return "```\n" + "\n".join(_load(args.strip())["lines"]) + "\n```\n"


def _shown_in(path: Path, here: Path) -> str:
    """Links, relative to `here`, to every doc whose table or figure markers name `path`."""
    rel = path.relative_to(REPO).as_posix()
    pages = []
    for doc in doc_files():
        text = doc.read_text()
        named = [m["args"] for m in MARKER.finditer(text)] + [m["path"] for m in FIGURE.finditer(text)]
        if any(rel in args for args in named):
            link = Path(os.path.relpath(doc, here)).as_posix()
            pages.append(f"[{doc.relative_to(REPO).as_posix()}]({link})")
    return ", ".join(pages) or "-"


def _results(args: str) -> str:
    """args: a folder; every results file under it, the command that made it and where it is shown."""
    folder = REPO / args.strip()
    lines = ["| file | made by | shown in |", "|---|---|---|"]
    for path in sorted(folder.rglob("*.json")):
        rel = path.relative_to(folder).as_posix()
        command = json.loads(path.read_text())["_meta"]["command_line"]
        command = command.replace("|", "\\|")  # a pipe would end the table cell
        lines.append(f"| [{rel}]({rel}) | `{command}` | {_shown_in(path, folder)} |")
    return "\n".join(lines) + "\n"


KINDS = {
    "experiment": _experiment,
    "summary": _summary,
    "autopilot": _autopilot,
    "real": _real,
    "real-flights": _real_flights,
    "real-short": _real_short,
    "rows": _rows,
    "text": _text,
    "results": _results,
}


def figure(path: str, key: str, fmt: str) -> str:
    """The figure a `<!-- fig PATH KEY FMT -->` marker stands for, as it must be written."""
    value = _load(path)
    if key.startswith("cell:"):
        return format(cell_figure(value["flights"], key[len("cell:") :]), fmt)
    for part in key.split("."):
        value = value[int(part)] if isinstance(value, list) else value[part]
    return str(value) if fmt == "s" else format(value, fmt)


def figures(text: str) -> list[tuple[re.Match, str, str]]:
    """Every figure marker in `text`: (marker, the text written after it, the figure it must be)."""
    found = []
    for m in FIGURE.finditer(text):
        want = figure(m["path"], m["key"], m["fmt"])
        rest = text[m.end() :]
        if m["fmt"] == "s":
            written = rest[: len(want)]
        else:
            number = NUMBER.match(rest)
            written = number.group(0) if number else rest[:10]
        found.append((m, written, want))
    return found


def regenerate(text: str) -> str:
    def block(m: re.Match) -> str:
        head = m.group(0).split("\n", 1)[0]
        return f"{head}\n{KINDS[m.group('kind')](m.group('args'))}<!-- /table -->\n"

    text = MARKER.sub(block, text)
    out, at = [], 0
    for m, written, want in figures(text):
        if written == want:
            continue
        if m["fmt"] == "s" or not NUMBER.fullmatch(written):
            raise ValueError(f"{m.group(0)} is followed by {written!r}, not {want!r}: edit it by hand")
        out.append(text[at : m.end()] + want)
        at = m.end() + len(written)
    return "".join(out) + text[at:]


def blocks(text: str) -> list[re.Match]:
    return list(MARKER.finditer(text))


def check(path: Path, write: bool) -> bool:
    """True when `path`'s blocks and figures match their results files (after writing them, with `write`)."""
    text = path.read_text()
    name = path.relative_to(REPO).as_posix() if path.is_relative_to(REPO) else str(path)
    try:
        fresh = regenerate(text)
    except ValueError as e:
        print(f"{name}: {e}")
        return False
    counts = f"{len(blocks(text))} tables, {len(figures(text))} figures"
    if write:
        if fresh != text:
            path.write_text(fresh)
        print(f"{name}: {counts} written")
        return True
    if fresh != text:
        sys.stdout.writelines(difflib.unified_diff(text.splitlines(True), fresh.splitlines(True), name, "generated"))
        return False
    if blocks(text) or figures(text):
        print(f"{name}: {counts} match their results files")
    return True


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="rewrite the tables and figures instead of checking them")
    ap.add_argument(
        "--readme",
        type=Path,
        action="append",
        help="check only this file (repeatable; default: README.md and docs/**/*.md)",
    )
    args = ap.parse_args(argv)
    ok = [check(path, args.write) for path in (args.readme or doc_files())]
    return 0 if all(ok) else 1


if __name__ == "__main__":
    sys.exit(main())
