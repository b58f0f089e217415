"""README's test command on a fresh clone: the venv, the install and the test suite, timed.

The clone is of this repository's committed HEAD (``git clone``: no untracked file, no
build output, no compilation cache); the command is the second of README.md's two, run
in phases so each is timed: ``python3 -m venv .venv``, ``.venv/bin/pip install -q -e
".[test]"``, ``.venv/bin/python -m pytest``. Pip's own download cache is the machine's
(a machine that has never downloaded the wheels adds their download time); the sphere
cache is an empty folder, as on a fresh machine. Target (issue
"Speed, round two"): the whole command <= 10 min on this 2-core CPU.

    python benchmarks/bench_suite.py
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import markdown_table, publish  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TARGET_S = 600.0


def readme_test_command() -> str:
    """The second command of README.md's opening code block."""
    with open(os.path.join(REPO, "README.md"), encoding="utf-8") as f:
        block = re.search(r"```bash\n(.*?)```", f.read(), re.S).group(1)
    return [line for line in block.splitlines() if line.strip()][1]


def phases(command: str) -> list[str]:
    """The ``&&``-joined parts of ``command``; each must be one of the three expected."""
    parts = [p.strip() for p in command.split("&&")]
    if len(parts) != 3 or not parts[2].endswith("pytest"):
        raise ValueError(f"README's test command is not venv && install && pytest: {command!r}")
    return parts


def run_phase(cmd: str, cwd: str, env: dict | None = None,
              log: str | None = None) -> tuple[float, str]:
    """Wall time [s] of ``cmd`` (a shell command) in ``cwd``, and its output's last line;
    with ``log``, its whole output appended to that file."""
    t0 = time.perf_counter()
    p = subprocess.run(cmd, shell=True, cwd=cwd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if log:
        with open(log, "a", encoding="utf-8") as f:
            f.write(f"$ {cmd}\n{p.stdout}{p.stderr}\n")
    tail = (p.stdout.strip().splitlines() or [""])[-1]
    if p.returncode != 0:
        raise RuntimeError(f"{cmd!r} failed ({p.returncode}): {p.stdout[-2000:]}"
                           f"{p.stderr[-2000:]}")
    return wall, tail


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-append", action="store_true", help="print only, do not append "
                    "to benchmarks/RESULTS.md (default: append)")
    ap.add_argument("--log", default=None, help="append each phase's whole output to this "
                    "file (pytest's list of its longest tests among it)")
    args = ap.parse_args(argv)
    load0 = "%.2f %.2f %.2f" % os.getloadavg()
    t_all = time.perf_counter()
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO,
                          capture_output=True, text=True, check=True).stdout.strip()
    command = readme_test_command()
    rows, total = [], 0.0
    with tempfile.TemporaryDirectory(prefix="chompjax-fresh-") as tmp:
        clone = os.path.join(tmp, "chompjax")
        subprocess.run(["git", "clone", "-q", REPO, clone], check=True)
        # a fresh machine's sphere cache is empty (this one's would spare the fits)
        env = {**os.environ, "CHOMPJAX_SPHERE_CACHE": os.path.join(tmp, "sphere-cache")}
        for cmd in phases(command):
            print(f"$ {cmd}", flush=True)
            wall, tail = run_phase(cmd, clone, env, args.log)
            total += wall
            print(f"  {wall:.1f} s  {tail}", flush=True)
            rows.append([f"`{cmd}`", f"{wall:.1f}", tail])
    rows.append(["all three", f"{total:.1f}", f"{total / 60:.1f} min"])
    table = markdown_table(["phase", "wall [s]", "last line"], rows)
    section = (f"README's test command on a fresh clone of HEAD ({head}), phase by phase:"
               f"\n\n{table}")
    targets = [["README's test command on a fresh clone", "<= 10 min",
                f"{total / 60:.1f} min", "yes" if total <= TARGET_S else "NO"]]
    publish("Test suite on a fresh clone (bench_suite.py)", [section],
            target_headers=["target", "goal", "measured", "met"], targets=targets,
            total_s=time.perf_counter() - t_all, load_at_start=load0,
            append=not args.no_append)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
