"""`make bench`: run every tests/bench/bench_*.py in its own process, one after the
other (the machine is shared and noisy: never two at once), and write BENCHMARKS.md.

Each benchmark module's ``main()`` prints one Markdown section to stdout.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

from tests.bench.machine import describe

HERE = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="BENCHMARKS.md", help="Markdown file to write")
    p.add_argument("--only", action="append", help="run only bench_<NAME> (repeatable)")
    args = p.parse_args(argv)
    names = sorted(f.stem for f in HERE.glob("bench_*.py"))
    if args.only:
        names = [n for n in names if n.removeprefix("bench_") in args.only]
    sections, failed = [], []
    header = describe()
    for i, name in enumerate(names, 1):
        print(f"[{i}/{len(names)}] {name} ...", file=sys.stderr, flush=True)
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", f"tests.bench.{name}"], capture_output=True, text=True)
        took = time.monotonic() - t0
        if r.returncode != 0:
            failed.append(name)
            sections.append(f"## {name}\n\nFAILED (exit {r.returncode}) after {took:.0f} s:\n\n"
                            f"```\n{r.stderr[-3000:]}\n```\n")
        else:
            sections.append(r.stdout.strip() + f"\n\n_{name}: {took:.0f} s, on {header}._\n")
        print(f"      done in {took:.0f} s" + (" (FAILED)" if r.returncode else ""), file=sys.stderr)
    out = Path(args.out)
    previous = out.read_text() if out.exists() and args.only else ""
    body = "\n\n".join(sections)
    text = (f"# Benchmarks\n\nLatest `make bench` run. Machine: {header}.\n\n"
            "Every figure is from the same run; ratios compare against a reference measured "
            "side by side in that run.\n\n" + body + "\n")
    if previous and args.only:  # partial run: keep the other sections
        text = _merge(previous, sections, header)
    out.write_text(text)
    print(f"wrote {out} ({len(names)} benchmarks, {len(failed)} failed)", file=sys.stderr)
    return 1 if failed else 0


def _merge(previous: str, sections: list[str], header: str) -> str:
    """Replace the sections of a previous BENCHMARKS.md that this run re-measured."""
    parts = previous.split("\n## ")
    head, old = parts[0], {("## " + s).split("\n", 1)[0]: "## " + s for s in parts[1:]}
    for s in sections:
        old[s.split("\n", 1)[0]] = s
    return head.rstrip() + "\n\n" + "\n\n".join(v.strip() + "\n" for v in old.values())


if __name__ == "__main__":
    sys.exit(main())
