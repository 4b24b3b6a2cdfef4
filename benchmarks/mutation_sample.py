"""A seeded mutation sample: one-token mutants of a module, each run against the module's
focused test files (the map of docs/testing.md), in a scratch copy of the tree.

Python and C alike (mutmut does not reach the C loop or the FMUs' shim): a mutant swaps one
comparison, arithmetic or logical operator, or changes one number, on a line of code (not
in a comment or a docstring). For each module ``N`` mutants are drawn with a seed from
all its candidates; a mutant is *killed* when its focused tests fail (``pytest -x``) or
time out, and *survives* when they pass; the unmutated tree must pass them first. Not part of CI::

    python benchmarks/mutation_sample.py --per-module 10 --seed 2026 --out mutation.json

Prints one line per mutant and a table of the scores; writes every mutant's diff line,
its outcome and its test time to ``--out``.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tokenize
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TREE = ("pyproject.toml", "paramspec", "plant", "task", "cosim", "regulator", "tests")

#: module -> (its files, its focused test files): the map of docs/testing.md.
MODULES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "plant/tether_dynamic.py": (("plant/tether_dynamic.py",), ("tests/test_tether_dynamic.py",)),
    "cosim/master": (("cosim/master/steploop.c", "cosim/master/loop.py", "cosim/master/run.py"),
                     ("tests/test_closed_loop.py", "tests/test_fast_path.py")),
    "cosim/campaign": (("cosim/campaign/run.py", "cosim/campaign/execution.py",
                        "cosim/campaign/store.py", "cosim/campaign/sampling.py"),
                       ("tests/test_campaign.py", "tests/test_store_security.py")),
    "cosim/outputs.py": (("cosim/outputs.py",),
                         ("tests/test_lock_security.py", "tests/test_reliability.py")),
    "cosim/stopping.py": (("cosim/stopping.py",), ("tests/test_signals.py",)),
    "shim fast path": (("cosim/fmi/shim/fmu_shim.c", "paramspec/slave_support.py"),
                       ("tests/test_fast_path.py",)),
}
#: Lines (first, last) a file's mutants are drawn from, where a module is part of a file.
LINES: dict[str, tuple[tuple[int, int], ...]] = {
    "cosim/fmi/shim/fmu_shim.c": ((244, 511), (723, 773), (972, 997)),
    "paramspec/slave_support.py": ((288, 396),),
}

SWAPS = {"<": "<=", "<=": "<", ">": ">=", ">=": ">", "==": "!=", "!=": "==", "+": "-",
         "-": "+", "*": "/", "/": "*", "and": "or", "or": "and", "&&": "||", "||": "&&",
         "True": "False", "False": "True", "+=": "-=", "-=": "+="}


@dataclass
class Mutant:
    """One mutant: ``path``'s line ``line`` (1-based) with ``old`` at column ``col``
    replaced by ``new``."""

    module: str
    path: str
    line: int
    col: int
    old: str
    new: str
    outcome: str = ""
    seconds: float = 0.0

    def describe(self) -> str:
        return f"{self.path}:{self.line}: {self.old!r} -> {self.new!r}"


def _number(text: str) -> str:
    """Another value: a whole number plus one, a decimal one doubled (0 becomes 1)."""
    if text.isdigit():
        return str(int(text) + 1)
    try:
        value = float(text)
    except ValueError:
        return text  # hexadecimal, a suffix: left as it is (not a mutant)
    return "1.0" if value == 0.0 else repr(2.0 * value)


def python_candidates(path: str, text: str) -> list[tuple[int, int, str, str]]:
    out, prev = [], ""
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        s, before = tok.string, prev
        if tok.type not in (tokenize.NL, tokenize.NEWLINE, tokenize.COMMENT):
            prev = s
        if tok.type == tokenize.OP and s in ("*", "/") and before in ("(", ",", "["):
            continue  # a star of arguments or the keyword-only marker: not arithmetic
        if tok.type == tokenize.OP and s in SWAPS:
            out.append((tok.start[0], tok.start[1], s, SWAPS[s]))
        elif tok.type == tokenize.NAME and s in ("and", "or", "True", "False"):
            out.append((tok.start[0], tok.start[1], s, SWAPS[s]))
        elif tok.type == tokenize.NUMBER and _number(s) != s:
            out.append((tok.start[0], tok.start[1], s, _number(s)))
    return out


#: C operators with a space either side (so never a pointer's star, a sign or ``->``),
#: and whole decimal numbers.
_C_TOKEN = re.compile(r"&&|\|\||<=|>=|==|!=|\+=|-=|(?<= )[<>+\-*/](?= )|\b\d+(?:\.\d+)?\b")


def c_candidates(path: str, text: str) -> list[tuple[int, int, str, str]]:
    out, in_comment = [], False
    for n, line in enumerate(text.splitlines(), 1):
        code = line
        if in_comment:
            if "*/" not in code:
                continue
            code, in_comment = " " * (code.index("*/") + 2) + code[code.index("*/") + 2:], False
        if "/*" in code:
            start = code.index("/*")
            end = code.find("*/", start)
            if end < 0:
                code, in_comment = code[:start], True
            else:
                code = code[:start] + " " * (end + 2 - start) + code[end + 2:]
        if code.lstrip().startswith(("#", "//")) or '"' in code:
            continue  # preprocessor lines and strings: not the loop's arithmetic
        for m in _C_TOKEN.finditer(code):
            s = m.group(0)
            new = SWAPS.get(s) or (_number(s) if s[0].isdigit() else None)
            if new is not None and new != s:
                out.append((n, m.start(), s, new))
    return out


def candidates(tree: Path, module: str) -> list[Mutant]:
    """Every mutant of ``module`` in the copy ``tree``."""
    files, _ = MODULES[module]
    out = []
    for path in files:
        text = (tree / path).read_text()
        found = c_candidates(path, text) if path.endswith(".c") else python_candidates(path, text)
        ranges = LINES.get(path, ((1, len(text.splitlines())),))
        out += [Mutant(module, path, *c) for c in found
                if any(a <= c[0] <= b for a, b in ranges)]
    return out


def apply(tree: Path, m: Mutant) -> str:
    """Write the mutant into ``tree``; return the original text."""
    target = tree / m.path
    text = target.read_text()
    lines = text.splitlines(keepends=True)
    line = lines[m.line - 1]
    assert line[m.col:m.col + len(m.old)] == m.old, m.describe()
    lines[m.line - 1] = line[:m.col] + m.new + line[m.col + len(m.old):]
    target.write_text("".join(lines))
    return text


def run_tests(tree: Path, tests: tuple[str, ...], timeout: float) -> tuple[str, float]:
    env = os.environ | {"PYTHONPATH": str(tree), "ROV_LFM_CACHE_DIR": str(tree / ".cache")}
    start = time.monotonic()
    try:
        proc = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p",
                               "no:cacheprovider", "-n", "0", *tests], cwd=tree, env=env,
                              capture_output=True, text=True, timeout=timeout,
                              start_new_session=True)
        outcome = "survived" if proc.returncode == 0 else "killed"
        if proc.returncode not in (0, 1):
            outcome = f"killed (pytest exit {proc.returncode})"
        failed = [line for line in proc.stdout.splitlines() if line.startswith(("FAILED", "ERROR"))]
        if failed:
            outcome += f" by {failed[0].split()[1]}"
    except subprocess.TimeoutExpired:
        outcome = "killed (timeout)"
    return outcome, time.monotonic() - start


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--per-module", type=int, default=10, help="mutants drawn per module")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--module", action="append", choices=sorted(MODULES),
                    help="only these modules (repeatable; default: all)")
    ap.add_argument("--timeout", type=float, default=900.0,
                    help="a mutant's test run longer than this is killed (s)")
    ap.add_argument("--out", type=Path, default=Path("mutation.json"))
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    results: list[Mutant] = []
    with tempfile.TemporaryDirectory(prefix="rov-mutation-") as scratch:
        tree = Path(scratch)
        for name in TREE:
            src = ROOT / name
            if src.is_dir():
                shutil.copytree(src, tree / name, ignore=shutil.ignore_patterns(
                    "__pycache__", "*.so", "*.fmu"))
            else:
                shutil.copy2(src, tree / name)
        for module in args.module or list(MODULES):
            # The unmutated tree must pass the module's tests, or no outcome means anything.
            baseline, seconds = run_tests(tree, MODULES[module][1], args.timeout)
            print(f"baseline   {seconds:6.1f} s  {module}: {baseline}", flush=True)
            if baseline != "survived":  # a flaky test: say which
                print(f"error: the focused tests of {module} fail without a mutant",
                      file=sys.stderr)
                return 1
            pool = candidates(tree, module)
            for m in rng.sample(pool, min(args.per_module, len(pool))):
                original = apply(tree, m)
                try:
                    m.outcome, m.seconds = run_tests(tree, MODULES[module][1], args.timeout)
                finally:
                    (tree / m.path).write_text(original)
                results.append(m)
                print(f"{m.outcome:<10} {m.seconds:6.1f} s  {m.describe()}", flush=True)
                args.out.write_text(json.dumps([asdict(r) for r in results], indent=1))
    print("\n| module | mutants | killed | survived |\n|---|---|---|---|")
    for module in args.module or list(MODULES):
        ms = [r for r in results if r.module == module]
        killed = sum(r.outcome.startswith("killed") for r in ms)
        print(f"| {module} | {len(ms)} | {killed} | {len(ms) - killed} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
