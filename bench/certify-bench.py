#!/usr/bin/env python3
"""Certified 8-bit output against a plain ε = 1e-3 render (a harness, not a test): each scene
rendered both ways by the CLI, interleaved, RUNS times (default 5); the fastest of each kept.

    bench/certify-bench.py [RAYSPLIT_BINARY] > docs/bench/certified.md

The CT row needs the scan in ../shared/data beside the checkout.
"""

import os
import pathlib
import re
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENES = [
    ("Marschner–Lobb 128³ → 512² (default scene)", []),
    ("CT head → 1920×1080", [str(ROOT / "bench" / "scenes" / "ct_head.json"), "--size", "1920x1080"]),
]


def run(binary, args, out):
    r = subprocess.run([binary, "render", *args, "-q", "-o", out], capture_output=True, text=True, check=True)
    return float(re.search(r" in ([0-9.]+) s", r.stderr).group(1)), r.stderr.strip()


def main():
    binary = sys.argv[1] if len(sys.argv) > 1 else str(ROOT / "target" / "release" / "raysplit")
    runs = int(os.environ.get("RUNS", "5"))
    print(f"| scene (fastest of {runs}) | plain ε = 1e-3 (s) | certified 8-bit (s) | ratio | rays refined |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as d:
        for name, args in SCENES:
            plain, cert, note = [], [], ""
            for _ in range(runs):
                plain.append(run(binary, args, f"{d}/p.png")[0])
                t, note = run(binary, [*args, "--certify"], f"{d}/c.png")
                cert.append(t)
            refined = re.search(r"(\d+) rays refined \(([0-9.]+) %\)", note)
            print(
                f"| {name} | {min(plain):.3f} | {min(cert):.3f} | {min(cert) / min(plain):.2f}× | "
                f"{refined.group(1)} ({refined.group(2)} %) |"
            )


if __name__ == "__main__":
    main()
