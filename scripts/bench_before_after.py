#!/usr/bin/env python3
"""Every criterion benchmark of the workspace at two commits, side by side:
each commit checked out in its own worktree under --work and built there
(`cargo bench --workspace --no-run`, a target directory of its own), then the bench binaries
run crate by crate, one commit after the other, for --rounds rounds, so
that both see the same state of a noisy machine. Prints a Markdown table:
per benchmark the median of each commit's medians and the median (range)
of the pairs' ratios, after / before.

    python3 scripts/bench_before_after.py --before a431a68 [--after HEAD]
        [--rounds 3] [--filter REGEX] [--work /tmp/bench-before-after]
        [--json out.json]

--filter is passed to every bench binary (criterion's name filter). A
benchmark present at one commit only is listed with a dash. The JSON
(schema_version 1) keeps every run's median in seconds and is rewritten
after every bench binary, so a run that stops keeps what it measured
(`rounds_done`: the rounds complete). The worktrees and
their builds stay under --work and are reused by the next run (`git
worktree remove` them when done). Progress goes to stderr.
"""
import argparse
import json
import os
import re
import statistics
import subprocess
import sys

from results_json import write_json

UNITS = {"ps": 1e-12, "ns": 1e-9, "µs": 1e-6, "us": 1e-6, "ms": 1e-3, "s": 1.0}
TIME = re.compile(r"time:\s+\[\S+ \S+ (\S+) (\S+) \S+ \S+\]")


def sh(*cmd, cwd=None, capture=False):
    r = subprocess.run(cmd, cwd=cwd, check=True, text=True, stdout=subprocess.PIPE if capture else None)
    return r.stdout


def build(repo, commit, work):
    """The worktree of `commit` under `work`, its bench binaries built: a list
    of (crate directory, binary)."""
    tree = os.path.join(work, commit)
    if not os.path.isdir(tree):
        sh("git", "-C", repo, "worktree", "add", "--quiet", "--detach", tree, commit)
    target = os.path.join(work, commit + "-target")
    out = sh("cargo", "bench", "--workspace", "--no-run", "--message-format=json", "--target-dir", target,
             cwd=tree, capture=True)
    binaries = []
    for line in out.splitlines():
        if not line.startswith("{"):
            continue
        m = json.loads(line)
        if m.get("reason") == "compiler-artifact" and m.get("executable") and "bench" in m["target"]["kind"]:
            binaries.append((os.path.dirname(m["manifest_path"]), m["executable"], m["target"]["name"]))
    if not binaries:
        raise RuntimeError(f"no bench binaries built at {commit}")
    return {name: (crate, exe) for crate, exe, name in binaries}


def medians(text):
    """Criterion's output: {benchmark: median seconds}."""
    found, name = {}, None
    for line in text.splitlines():
        m = TIME.search(line)
        if m:
            head = line.split("time:")[0].strip()
            name = head or name
            found[name] = float(m.group(1)) * UNITS[m.group(2)]
        elif line and not line.startswith((" ", "Benchmarking", "Found", "Warning")) and "change" not in line:
            name = line.strip()
    return found


def fmt(v):
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6), ("ns", 1e-9)):
        if v >= scale:
            return f"{v / scale:.3g} {unit}"
    return f"{v / 1e-12:.3g} ps"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--before", required=True)
    ap.add_argument("--after", default="HEAD")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--filter", default="")
    ap.add_argument("--work", default="/tmp/bench-before-after")
    ap.add_argument("--json")
    a = ap.parse_args()
    if a.rounds < 1:
        ap.error("--rounds must be >= 1")
    repo = sh("git", "rev-parse", "--show-toplevel", capture=True).strip()
    commits = {w: sh("git", "-C", repo, "rev-parse", "--short", c, capture=True).strip()
               for w, c in (("before", a.before), ("after", a.after))}
    os.makedirs(a.work, exist_ok=True)
    bins = {w: build(repo, c, a.work) for w, c in commits.items()}
    runs = {w: {} for w in commits}
    order = []
    for r in range(a.rounds):
        for name in sorted(set(bins["before"]) | set(bins["after"])):
            for w in ("before", "after"):
                if name not in bins[w]:
                    continue
                crate, exe = bins[w][name]
                print(f"round {r + 1}: {w} {name}", file=sys.stderr, flush=True)
                args = [exe, "--bench", "--warm-up-time", "1", "--measurement-time", "4"]
                text = sh(*(args + ([a.filter] if a.filter else [])), cwd=crate, capture=True)
                for bench, v in medians(text).items():
                    runs[w].setdefault(bench, []).append(v)
                    if bench not in order:
                        order.append(bench)
                if a.json:
                    write_json(a.json, {"commits": commits, "rounds": a.rounds, "rounds_done": r,
                                        "filter": a.filter, "median_seconds": runs})
    print("| benchmark | before | after | ratio |\n|---|---|---|---|")
    for bench in order:
        b, f = runs["before"].get(bench, []), runs["after"].get(bench, [])
        cells = [fmt(statistics.median(v)) if v else "-" for v in (b, f)]
        ratios = [y / x for x, y in zip(b, f)]
        ratio = f"{statistics.median(ratios):.2f} ({min(ratios):.2f}-{max(ratios):.2f})" if ratios else "-"
        print(f"| {bench} | {cells[0]} | {cells[1]} | {ratio} |")
    if a.json:
        write_json(a.json, {"commits": commits, "rounds": a.rounds, "rounds_done": a.rounds,
                            "filter": a.filter, "median_seconds": runs})


if __name__ == "__main__":
    sys.exit(main())
