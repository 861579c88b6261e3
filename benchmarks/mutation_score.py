"""Mutation score per module from mutmut's results (``make mutation`` prints it).

Reads ``**/mutants/**/*.meta`` under the given folder (mutmut 3: exit code of the test run per
mutant; ``build/mutation`` holds one mutmut folder per group, benchmarks/mutation.py) and prints, per
mutated module, killed / survived (incl. "no tests": no selected test covers it) / other (timeout, crash,
not checked) and the score killed / (killed + survived).
Usage: python benchmarks/mutation_score.py [DIR]  (default build/mutation)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from mutmut.stats import status_by_exit_code  # mutmut's own reading of its exit codes

# Conservative: a mutant no selected test covers ("no tests") counts as surviving; timeouts,
# crashes and "suspicious" runs are listed but left out of the score.
KILLED, SURVIVED = {"killed", "caught by type check"}, {"survived", "no tests"}


def main(argv: list[str]) -> int:
    root = Path(argv[1]) if len(argv) > 1 else Path("build/mutation")
    metas = sorted(root.rglob("*.py.meta"))
    if not metas:
        print(f"error: no mutmut results under {root} (run `make mutation`)", file=sys.stderr)
        return 2
    total_k = total_s = 0
    print(f"{'module':<48} {'killed':>7} {'survived':>9} {'other':>6} {'score':>7}")
    for meta in metas:
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        status = [status_by_exit_code[c] for c in codes.values()]
        killed = sum(x in KILLED for x in status)
        survived = sum(x in SURVIVED for x in status)
        other = len(codes) - killed - survived
        total_k, total_s = total_k + killed, total_s + survived
        score = f"{100 * killed / (killed + survived):6.1f}%" if killed + survived else "      -"
        module = str(meta.relative_to(root)).removesuffix(".meta").rpartition("mutants/")[2]
        print(f"{module:<48} {killed:>7} {survived:>9} {other:>6} {score:>7}")
    print(f"{'all':<48} {total_k:>7} {total_s:>9} {'':>6} {100 * total_k / max(total_k + total_s, 1):>6.1f}%")
    print("survivors: cd build/mutation/GROUP && ../../../.venv/bin/mutmut results (diff: mutmut show NAME)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
