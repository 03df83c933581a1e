#!/usr/bin/env python3
"""Measure `pendulum fuzzy eval` against the fuzzylite 6.0 tool on the engines
of a fuzzylite checkout's `examples/` folder (every .fll and .fis).

    python3 scripts/fuzzylite-examples.py PATH/TO/fuzzylite [--pendulum target/release/pendulum] [-v]

For each engine file: fuzzylite exports it to FLL (that it loads) and
evaluates it on a grid over its inputs' ranges; we evaluate the file, and
the FLL that `pendulum fuzzy export` writes from it, on the same grid; the
fuzzylite tool also evaluates our export. Every output value must agree to
1e-6 of the output's range (NaN with NaN). Nothing of the checkout is copied:
the grid and all files live in a temporary directory.
"""
import argparse
import math
import os
import subprocess
import sys
import tempfile

TOLERANCE = 1e-6  # of each output's range
MAX_ROWS = 1000


def run(cmd):
    """(exit code, first line of its message). The fuzzylite tool exits 0 even
    when it fails, printing `[... error] ...` and `{at ...}`: that is a failure."""
    p = subprocess.run(cmd, capture_output=True, text=True)
    text = (p.stderr + p.stdout).strip()
    rc = p.returncode or int("{at " in text)
    return rc, text.splitlines()[:1] or [""]


def variables(fll_text):
    """(inputs, outputs) as [(name, lo, hi)] from an FLL file fuzzylite wrote."""
    ins, outs, cur = [], [], None
    for line in fll_text.splitlines():
        key, _, value = line.strip().partition(":")
        value = value.strip()
        if key == "InputVariable":
            cur = [value, -math.inf, math.inf]
            ins.append(cur)
        elif key == "OutputVariable":
            cur = [value, -math.inf, math.inf]
            outs.append(cur)
        elif key == "RuleBlock":
            cur = None
        elif key == "range" and cur is not None:
            lo, hi = value.split()
            cur[1], cur[2] = float(lo), float(hi)
    return ins, outs


def grid(inputs):
    k = max(2, int(MAX_ROWS ** (1.0 / max(1, len(inputs)))))
    axes = []
    for _, lo, hi in inputs:
        if not (math.isfinite(lo) and math.isfinite(hi)):
            lo, hi = -1.0, 1.0
        # k points across the range, plus two just inside it
        pts = [lo + (hi - lo) * i / (k - 1) for i in range(k)]
        axes.append(sorted(set(pts + [lo + 0.013 * (hi - lo), hi - 0.017 * (hi - lo)])))
    rows = [[]]
    for axis in axes:
        rows = [r + [v] for r in rows for v in axis]
        if len(rows) > 4 * MAX_ROWS:
            rows = rows[:: len(rows) // MAX_ROWS]
    return rows


def fuzzylite_eval(engine, rows, d):
    fld, out = os.path.join(d, "in.fld"), os.path.join(d, "ref.fld")
    with open(fld, "w") as f:
        f.writelines(" ".join(repr(v) for v in r) + "\n" for r in rows)
    rc, msg = run(["fuzzylite", "-i", engine, "-of", "fld", "-d", fld, "-o", out, "-decimals", "12", "-dheader", "false", "-dinputs", "false"])
    if rc != 0:
        return None, msg[0]
    with open(out) as f:
        return [[float(v) for v in line.split()] for line in f if line.strip()], ""


def ours_eval(pendulum, engine, names, rows, d):
    csv, out = os.path.join(d, "in.csv"), os.path.join(d, "ours.csv")
    with open(csv, "w") as f:
        f.write(",".join(names) + "\n")
        f.writelines(",".join(repr(v) for v in r) + "\n" for r in rows)
    rc, msg = run([pendulum, "fuzzy", "eval", engine, "--inputs", csv, "--csv", out])
    if rc != 0:
        return None, msg[0]
    with open(out) as f:
        lines = f.read().splitlines()[1:]
    return [[float(v) for v in line.split(",")[len(names):]] for line in lines], ""


def agree(a, b, outputs):
    """'' when every value agrees, else the first disagreement."""
    if a is None or b is None or len(a) != len(b):
        return "row count differs"
    for i, (ra, rb) in enumerate(zip(a, b)):
        for (name, lo, hi), x, y in zip(outputs, ra, rb):
            span = hi - lo if math.isfinite(hi - lo) and hi > lo else 1.0
            if math.isnan(x) and math.isnan(y):
                continue
            if not (abs(x - y) <= TOLERANCE * span):
                return f"row {i + 1} {name}: fuzzylite {x}, ours {y}"
    return ""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkout")
    ap.add_argument("--pendulum", default=os.path.join(os.path.dirname(__file__), "..", "target", "release", "pendulum"))
    ap.add_argument("-v", "--verbose", action="store_true")
    a = ap.parse_args()
    files = []
    for root, _, names in os.walk(os.path.join(a.checkout, "examples")):
        files += [os.path.join(root, n) for n in names if n.endswith((".fll", ".fis"))]
    files.sort()
    count = {"files": 0, "fuzzylite loads": 0, "we load": 0, "agree": 0, "agree after export": 0, "fuzzylite agrees on our export": 0}
    per_ext = {}
    for path in files:
        ext = path.rsplit(".", 1)[1]
        c = per_ext.setdefault(ext, dict.fromkeys(count, 0))
        rel = os.path.relpath(path, a.checkout)
        for k in (count, c):
            k["files"] += 1
        with tempfile.TemporaryDirectory() as d:
            ref_fll = os.path.join(d, "ref.fll")
            rc, msg = run(["fuzzylite", "-i", path, "-of", "fll", "-o", ref_fll])
            if rc != 0:
                a.verbose and print(f"{rel}: fuzzylite does not load it: {msg[0]}")
                continue
            with open(ref_fll) as f:
                ins, outs = variables(f.read())
            rows = grid(ins)
            want, msg = fuzzylite_eval(path, rows, d)
            if want is None:
                a.verbose and print(f"{rel}: fuzzylite does not evaluate it: {msg}")
                continue
            for k in (count, c):
                k["fuzzylite loads"] += 1
            names = [n for n, _, _ in ins]
            got, msg = ours_eval(a.pendulum, path, names, rows, d)
            if got is None:
                print(f"{rel}: we do not load it: {msg}")
                continue
            for k in (count, c):
                k["we load"] += 1
            exported = os.path.join(d, "exported.fll")
            rc, msg = run([a.pendulum, "fuzzy", "export", path, "-o", exported])
            checks = [
                ("agree", "differs", lambda: (got, "")),
                ("agree after export", "after export", lambda: ours_eval(a.pendulum, exported, names, rows, d)),
                ("fuzzylite agrees on our export", "fuzzylite on our export", lambda: fuzzylite_eval(exported, rows, d)),
            ]
            for key, label, evaluate in checks:
                values, why = evaluate() if key == "agree" or rc == 0 else (None, msg[0])
                why = agree(want, values, outs) if values is not None else why
                if why:
                    print(f"{rel}: {label}: {why}")
                else:
                    for k in (count, c):
                        k[key] += 1
    for ext, c in sorted(per_ext.items()):
        print(f".{ext}: " + ", ".join(f"{k} {v}" for k, v in c.items()))
    print("all: " + ", ".join(f"{k} {v}" for k, v in count.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
