"""Run every benchmark (``make bench``): each ``benchmarks/bench_*.py`` defines ``main() -> None``
and prints its own figures.  ``python benchmarks/run.py quest`` runs only ``bench_quest.py``; the
coverage benchmark (:data:`ON_REQUEST`) runs only when named (``make coverage``)."""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: Benchmarks that only run when named (too long for every ``make bench``), with how to run them.
ON_REQUEST = {"bench_coverage": "`make coverage` (or `python benchmarks/run.py coverage`): 100 simulated panels, "
                                "over an hour on 2 cores (2 x 2-session panels: 34 minutes)",
              "bench_masking_frequencies": "`python benchmarks/run.py masking_frequencies`: the false-positive rate and "
                                           "power of the masking-frequencies test, 2 x 40 simulated panels, about "
                                           "40 minutes on 2 cores"}


def main(argv: list[str]) -> int:
    wanted = set(argv)
    scripts = sorted(HERE.glob("bench_*.py"))
    if wanted:
        scripts = [s for s in scripts if s.stem.removeprefix("bench_") in wanted]
        if not scripts:
            print(f"benchmarks/run.py: no benchmark named {sorted(wanted)}", file=sys.stderr)
            return 2
    for script in scripts:
        if not wanted and script.stem in ON_REQUEST:
            print(f"== {script.stem} == not run by default: {ON_REQUEST[script.stem]}\n", flush=True)
            continue
        print(f"== {script.stem} ==", flush=True)
        spec = importlib.util.spec_from_file_location(script.stem, script)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        start = time.perf_counter()
        module.main()
        print(f"({script.stem} took {time.perf_counter() - start:.1f} s)\n", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
