"""The README's result tables, generated from committed results files and checked against them.

Each table in README.md sits between two markers that name its source:

    <!-- table: experiment docs/results/paper.json -->
    ...generated block...
    <!-- /table -->

`python scripts/readme_tables.py` checks every block (exit 1 and a diff when one differs, as
tests/unit/test_readme_tables.py does); `--write` regenerates them. A results file is the
`results.json` of the command recorded in its `_meta.command_line`; to refresh one, run that
command and copy its results.json over the file, then `--write`.

Kinds: `experiment` (the table `offboard experiment` prints, without the solver-time column:
that depends on the machine and its load; `offboard bench` measures it), `autopilot` (rmse after 10 s,
time at a bound per axis and limit cycles, one row per plant and controller, from several files), `real`
(flights on real autopilots: the rows `benchmarks/real_autopilots.py --markdown ... --save` merged).
"""

from __future__ import annotations

import argparse
import difflib
import json
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from offboard.experiment.report import format_table  # noqa: E402

MARKER = re.compile(r"<!-- table: (?P<kind>\w+) (?P<args>[^>]*?) -->\n(?P<body>.*?)<!-- /table -->\n", re.S)


def _load(path: str) -> dict:
    return json.loads((REPO / path).read_text())


def _experiment(args: str) -> str:
    return "```\n" + format_table(_load(args.strip()), timing=False) + "\n```\n"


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


def _real(args: str) -> str:
    """args: a merged flight table (benchmarks/real_autopilots.py --markdown ... --save FILE): one row per
    autopilot, config and controller, the median and range of rmse after 10 s over its completed flights."""
    flights = _load(args.strip())["flights"]
    cells: dict = {}
    for r in flights:
        cells.setdefault((r["autopilot"], r["config"], r["controller"]), []).append(r)

    def median(values):
        v = sorted(values)
        n = len(v)
        return (v[n // 2] + v[(n - 1) // 2]) / 2 if n else float("nan")

    done = {
        key: [r for r in rs if r.get("rmse_after_10s_m") is not None and r["exit"] == 0] for key, rs in cells.items()
    }
    nominal = {(a, c): median([r["rmse_after_10s_m"] for r in rs]) for (a, c, k), rs in done.items() if k == "nominal"}
    head = (
        "| autopilot | config | controller | flights (exit 0) | rmse after 10 s [m], median (range) | vs nominal "
        "| at bound after 10 s, worst % | limit cycle | guard flagged, longest s | solver failures |"
    )
    lines = [head, "|---|---|---|---|---|---|---|---|---|---|"]
    for (ap, cfg, ctl), rs in cells.items():
        ok = done[(ap, cfg, ctl)]
        rmse = [r["rmse_after_10s_m"] for r in ok]
        ratio = median(rmse) / nominal[(ap, cfg)] if rmse and (ap, cfg) in nominal else float("nan")
        bound = max((100 * r["residual"]["at_bound_after_10s"] for r in ok if r.get("residual")), default=0.0)
        cycles = sorted({f"{v:.2f} Hz" for r in ok for v in (r.get("limit_cycle_hz") or []) if v}) or ["none"]
        span = f"{median(rmse):.3f} ({min(rmse):.3f}-{max(rmse):.3f})" if rmse else "-"
        flagged = max((r.get("guard_longest_cycle_s") or 0.0 for r in ok), default=0.0)
        lines.append(
            f"| {ap} | {cfg} | {ctl} | {len(rs)} ({len(ok)}) | {span} | {ratio:.2f} | {bound:.1f} | "
            f"{', '.join(cycles)} | {flagged:.1f} | {sum(r.get('solver_failures') or 0 for r in ok)} |"
        )
    return "\n".join(lines) + "\n"


KINDS = {"experiment": _experiment, "autopilot": _autopilot, "real": _real}


def regenerate(text: str) -> str:
    def block(m: re.Match) -> str:
        head = m.group(0).split("\n", 1)[0]
        return f"{head}\n{KINDS[m.group('kind')](m.group('args'))}<!-- /table -->\n"

    return MARKER.sub(block, text)


def blocks(text: str) -> list[re.Match]:
    return list(MARKER.finditer(text))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="rewrite README.md's tables instead of checking them")
    ap.add_argument("--readme", type=Path, default=REPO / "README.md", help="the file holding the tables")
    args = ap.parse_args(argv)
    text = args.readme.read_text()
    fresh = regenerate(text)
    if args.write:
        args.readme.write_text(fresh)
        print(f"{args.readme}: {len(blocks(text))} tables written")
        return 0
    if fresh != text:
        sys.stdout.writelines(
            difflib.unified_diff(text.splitlines(True), fresh.splitlines(True), "README.md", "generated")
        )
        return 1
    print(f"{args.readme}: {len(blocks(text))} tables match their results files")
    return 0


if __name__ == "__main__":
    sys.exit(main())
