"""Run the benchmarks and (re)write docs/BENCHMARKS.md; see benchmarks/__init__.py."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import platform
import re
import sys
import time
from pathlib import Path

import benchmarks

OUT = Path(__file__).resolve().parent.parent / "docs" / "BENCHMARKS.md"
HEADER = """# Benchmarks

Measured with `make bench` (= `python -m benchmarks`); a single area with
`python -m benchmarks NAME` (names: {names}). These machines are shared and noisy: every
figure is a median over repetitions, quoted next to a baseline measured in the same run.

"""
_BEGIN = "<!-- bench:{name} -->"
_END = "<!-- /bench:{name} -->"


def available() -> list[str]:
    return sorted(m.name[len("bench_"):] for m in pkgutil.iter_modules(benchmarks.__path__)
                  if m.name.startswith("bench_"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks")
    ap.add_argument("names", nargs="*", help="areas to run (default: all)")
    ap.add_argument("--quick", action="store_true", help="few repetitions; does not write the file")
    args = ap.parse_args(argv)
    names = available()
    chosen = args.names or names
    unknown = [n for n in chosen if n not in names]
    if unknown:
        print(f"error: unknown benchmark(s) {', '.join(unknown)}; available: {', '.join(names)}", file=sys.stderr)
        return 2
    text = OUT.read_text() if OUT.exists() else HEADER.format(names=", ".join(names))
    text = re.sub(r"\(names: [^)]*\)", f"(names: {', '.join(names)})", text, count=1)
    for name in chosen:
        t0 = time.perf_counter()
        print(f"== bench {name} ...", flush=True)
        mod = importlib.import_module(f"benchmarks.bench_{name}")
        section = mod.run(quick=args.quick).strip()
        dt = time.perf_counter() - t0
        print(section, flush=True)
        print(f"(took {dt:.1f} s)\n", flush=True)
        block = (f"{_BEGIN.format(name=name)}\n{section}\n\n_Machine: {platform.machine()}, "
                 f"Python {platform.python_version()}, {time.strftime('%Y-%m-%d')}._\n{_END.format(name=name)}")
        pat = re.compile(re.escape(_BEGIN.format(name=name)) + r".*?" + re.escape(_END.format(name=name)), re.S)
        if pat.search(text):
            text = pat.sub(lambda _m, b=block: b, text)
        else:
            text = text.rstrip() + "\n\n" + block + "\n"
    if not args.quick:
        OUT.parent.mkdir(exist_ok=True)
        OUT.write_text(text)
        print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
