# SPDX-License-Identifier: GPL-3.0-or-later
"""Mutation check: do the tests notice when the code they cover is broken on purpose?

Each mutation is one small edit (a sign flipped, an exponent changed, a cache-key field dropped,
a write made non-atomic) listed in a ``MUTATIONS.toml`` next to the code it mutates::

    [[mutation]]
    name = "aberration: sign of beta flipped"
    file = "optics.py"                    # relative to the MUTATIONS.toml's folder
    old = "a = omb - omm"                 # exact text, must occur exactly once in the file
    new = "a = -omb - omm"
    tests = ["tests/test_optics.py"]      # pytest node ids, relative to the repository root

For every mutation the repository is copied to a fresh temporary folder named ``starbow`` (so
that ``import starbow`` resolves to the copy through ``PYTHONPATH`` = its parent), the edit is
made there (never in the working tree), the named tests run with ``pytest -x``, and the
mutation is *killed* when they fail, *survived* when they pass.  A mutation whose tests cannot
run (a collection error, no test collected) is reported as ``error``; an ``old`` text that is not
found exactly once is a ``stale`` entry (the code moved: fix the list).

Usage::

    python tools/mutate.py                      # every MUTATIONS.toml in the repository
    python tools/mutate.py addon/core/MUTATIONS.toml --only doppler
    python tools/mutate.py --markdown table.md  # also write the result as a markdown table
    python tools/mutate.py --list               # the mutations and their problems, nothing run

Exit status 0 when no mutation survived (and none is stale or in error), 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: What is never copied: version control, environments, build outputs, caches.
IGNORE = shutil.ignore_patterns(".git", ".venv", ".venv-*", "__pycache__", "*.pyc", "build",
                                "dist", "out", "wheels", ".pytest_cache", ".hypothesis",
                                "*.egg-info", "*.blend1")


@dataclass
class Mutation:
    name: str
    file: Path          # absolute path in the working tree
    old: str
    new: str
    tests: list[str]
    source: Path        # the MUTATIONS.toml that lists it
    outcome: str = ""
    detail: str = ""
    failed: list[str] = field(default_factory=list)

    @property
    def rel(self):
        return self.file.relative_to(ROOT).as_posix()


def load(paths):
    """The mutations of the given MUTATIONS.toml files (all in the repository when none)."""
    if not paths:
        paths = sorted(p for p in ROOT.rglob("MUTATIONS.toml")
                       if not any(part.startswith(".") for part in p.relative_to(ROOT).parts))
    out = []
    for p in map(Path, paths):
        p = p.resolve()
        with open(p, "rb") as f:
            data = tomllib.load(f)
        for i, m in enumerate(data.get("mutation", [])):
            missing = {"name", "file", "old", "new", "tests"} - set(m)
            if missing:
                raise SystemExit(f"{p}: mutation {i + 1} lacks {', '.join(sorted(missing))}")
            if m["old"] == m["new"]:
                raise SystemExit(f"{p}: mutation {m['name']!r} changes nothing")
            out.append(Mutation(m["name"], (p.parent / m["file"]).resolve(), m["old"], m["new"],
                                list(m["tests"]), p))
    return out


def problems(mutations):
    """What keeps an entry from being checked, one line each: its ``old`` text not found
    exactly once in its file (the code moved: a *stale* entry, which would silently stop
    guarding anything), or a test it names that does not exist (a file, or a test function in
    it).  ``tests/test_mutate.py`` runs this on every list, so a refactor that orphans an
    entry fails the suite at once.
    """
    out = []
    for m in mutations:
        try:
            count = m.file.read_text(encoding="utf-8").count(m.old)
        except OSError:
            out.append(f"{m.name!r}: no file {m.file}")
            continue
        if count != 1:
            where = m.rel if m.file.is_relative_to(ROOT) else m.file
            out.append(f"{m.name!r}: old text found {count} times in {where}")
        for test in m.tests:
            path, _, name = test.partition("::")
            target = ROOT / path
            if not target.is_file():
                out.append(f"{m.name!r}: no test file {path}")
            elif name and f"def {name.split('[')[0]}(" not in target.read_text(encoding="utf-8"):
                out.append(f"{m.name!r}: no test {name} in {path}")
    return out


def run_one(m, python, timeout):
    """Apply ``m`` in a fresh copy of the repository and run its tests; set its outcome."""
    text = m.file.read_text(encoding="utf-8")
    count = text.count(m.old)
    if count != 1:
        m.outcome, m.detail = "stale", f"old text found {count} times in {m.rel}"
        return m
    with tempfile.TemporaryDirectory(prefix="starbow-mutate-") as tmp:
        copy = Path(tmp) / "starbow"
        shutil.copytree(ROOT, copy, ignore=IGNORE, symlinks=True)
        target = copy / m.rel
        target.write_text(text.replace(m.old, m.new), encoding="utf-8")
        env = dict(os.environ, PYTHONPATH=tmp, PYTHONDONTWRITEBYTECODE="1")
        cmd = [python, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "--no-header",
               "-rfE", *m.tests]
        try:
            p = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True,
                               timeout=timeout)
        except subprocess.TimeoutExpired:
            m.outcome, m.detail = "killed", f"tests ran past {timeout} s"
            return m
    tail = [line for line in p.stdout.splitlines() if line.strip()]
    m.detail = tail[-1] if tail else p.stderr.strip()[-200:]
    m.failed = [line.split(" ", 1)[1].split(" - ")[0] for line in p.stdout.splitlines()
                if line.startswith("FAILED ")]
    if p.returncode == 0:
        m.outcome = "survived"
    elif p.returncode == 1:
        m.outcome = "killed"
    else:  # 2 interrupted / collection error, 3 internal error, 4 usage, 5 nothing collected
        m.outcome = "error"
        m.detail = f"pytest exit {p.returncode}: {m.detail}"
    return m


def markdown(mutations):
    rows = ["| file | mutation | tests | result |", "|---|---|---|---|"]
    for m in mutations:
        tests = ", ".join(f"`{t.removeprefix('tests/')}`" for t in m.tests)
        result = m.outcome if not m.failed or m.outcome != "killed" else \
            f"killed by `{m.failed[0].removeprefix('tests/')}`"
        if m.outcome in ("stale", "error"):
            result = f"{m.outcome}: {m.detail}"
        rows.append(f"| `{m.rel}` | {m.name} | {tests} | {result} |")
    survivors = [m for m in mutations if m.outcome != "killed"]
    rows.append("")
    rows.append(f"{len(mutations) - len(survivors)} of {len(mutations)} mutations killed"
                + (f"; not killed: {', '.join(m.name for m in survivors)}." if survivors
                   else "; no survivor."))
    return "\n".join(rows) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("lists", nargs="*", help="MUTATIONS.toml files (default: all)")
    ap.add_argument("--only", help="run only mutations whose name contains this text")
    ap.add_argument("--python", default=sys.executable,
                    help="the interpreter that runs pytest (default: this one)")
    ap.add_argument("--timeout", type=float, default=900, help="seconds per mutation")
    ap.add_argument("--markdown", help="also write the result table to this file")
    ap.add_argument("--list", action="store_true", help="list the mutations and stop")
    args = ap.parse_args(argv)
    mutations = load(args.lists)
    if args.only:
        mutations = [m for m in mutations if args.only.lower() in m.name.lower()]
    if not mutations:
        raise SystemExit("no mutation selected")
    if args.list:
        for m in mutations:
            print(f"{m.rel}: {m.name}  [{' '.join(m.tests)}]")
        for line in problems(mutations):
            print(f"problem: {line}")
        return 0
    width = max(len(m.name) for m in mutations)
    for i, m in enumerate(mutations, 1):
        print(f"[{i}/{len(mutations)}] {m.name:<{width}} ", end="", flush=True)
        run_one(m, args.python, args.timeout)
        print(f"{m.outcome:<8} {m.detail}", flush=True)
    table = markdown(mutations)
    print()
    print(table, end="")
    if args.markdown:
        Path(args.markdown).write_text(table, encoding="utf-8")
    return 0 if all(m.outcome == "killed" for m in mutations) else 1


if __name__ == "__main__":
    sys.exit(main())
