"""Shared helpers for the benchmarks: timing, markdown tables, and ``RESULTS.md``.

Timing: :func:`time_call` runs a callable a few times to warm it up, then repeats it and
reports the median (and min) wall-clock time. The callable must block until its result
is ready (call ``jax.block_until_ready`` inside it for JAX work).

Results: :func:`append_results` appends one dated section (command line, machine info,
the table) to ``benchmarks/RESULTS.md``. The file is rewritten atomically (temp file in
the same folder, then ``os.replace``) under an advisory lock on the folder, so concurrent benchmark
runs neither lose each other's sections nor leave a half-written file.
"""

from __future__ import annotations

import contextlib
import datetime
import fcntl
import importlib.metadata
import os
import platform
import shlex
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Callable

RESULTS_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "RESULTS.md")


@dataclass(frozen=True)
class Timing:
    """Wall-clock times of repeated calls [s]."""

    median: float
    min: float
    repeats: int
    first: float | None = None  # the first (cold) call, when measured

    @property
    def compile(self) -> float | None:
        """First call minus the warm median: the one-time (e.g. jit compile) cost [s]."""
        return None if self.first is None else self.first - self.median


def time_call(fn: Callable[[], object], *, repeats: int | None = None, warmup: int = 1,
              min_time: float = 0.5, max_repeats: int = 200, max_time: float | None = None,
              measure_first: bool = False) -> Timing:
    """Time ``fn()`` (which must block until done): warm-up calls, then repeats.

    Args:
      fn: the call to time.
      repeats: number of timed calls; None picks enough for about ``min_time`` seconds
        (at least 5, at most ``max_repeats``) from the warm-up timing.
      warmup: untimed calls first (the first one is timed as ``first`` if
        ``measure_first``; it counts as a warm-up call).
      min_time: target total timed duration when ``repeats`` is None [s].
      max_time: when ``repeats`` is None, at most about this long in total [s] (fewer
        repeats, but at least 3, for slow calls).

    Returns:
      :class:`Timing` with the median and min of the timed calls.
    """
    first = None
    last = 0.0
    for i in range(warmup):
        t0 = time.perf_counter()
        fn()
        last = time.perf_counter() - t0
        if i == 0 and measure_first:
            first = last
    if repeats is None:
        repeats = int(min(max_repeats, max(5, min_time / max(last, 1e-9))))
        if max_time is not None:
            repeats = max(3, min(repeats, int(max_time / max(last, 1e-9))))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return Timing(median=statistics.median(times), min=min(times), repeats=repeats, first=first)


def markdown_table(headers: list[str], rows: list[list[object]]) -> str:
    """A GitHub markdown table; cells are str()-ed."""
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    for r in rows:
        out.append("| " + " | ".join(str(c) for c in r) + " |")
    return "\n".join(out)


def machine_info() -> dict:
    """CPU count, load, platform, Python and library versions, JAX backend."""
    info = {
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "python": platform.python_version(),
    }
    try:
        info["load_avg_1_5_15"] = "%.2f %.2f %.2f" % os.getloadavg()
    except OSError:
        pass
    try:
        import jax

        info["jax"] = jax.__version__
        info["jax_backend"] = jax.default_backend()
        info["jax_devices"] = ", ".join(str(d) for d in jax.devices())
        info["jax_x64"] = bool(jax.config.jax_enable_x64)
    except Exception as err:  # noqa: BLE001 - info only
        info["jax"] = f"unavailable ({err})"
    for mod in ("torch", "pytorch_kinematics", "mujoco"):
        if mod in sys.modules:
            m = sys.modules[mod]
            ver = getattr(m, "__version__", None)
            if ver is None:
                try:
                    ver = importlib.metadata.version(mod.replace("_", "-"))
                except importlib.metadata.PackageNotFoundError:
                    ver = "?"
            info[mod] = ver
            if mod == "torch":
                info["torch_threads"] = m.get_num_threads()
    return info


@contextlib.contextmanager
def _locked(folder: str):
    """Exclusive advisory lock on a folder (no lock file left behind)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _repo_relative(argv: list[str]) -> list[str]:
    """The command line with paths inside the repository written relative to its root
    (the record names no folder of the machine that ran it)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = []
    for a in argv:
        full = os.path.abspath(a) if os.path.exists(a) else None
        inside = full is not None and os.path.commonpath([full, root]) == root
        out.append(os.path.relpath(full, root) if inside else a)
    return out


def append_results(title: str, table_markdown: str, *, path: str = RESULTS_PATH,
                   extra_info: dict | None = None) -> str:
    """Append a section to ``RESULTS.md``: title, date, command line, machine info, table.

    The file is rewritten atomically (temp file then ``os.replace``). Returns the section.
    """
    info = machine_info()
    info.update(extra_info or {})
    now = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M:%S %Z")
    cmd = "python " + " ".join(shlex.quote(a) for a in _repo_relative(sys.argv))
    lines = [f"## {title}", "", f"- Date: {now}", f"- Command: `{cmd}`",
             "- Machine: " + ", ".join(f"{k}={v}" for k, v in info.items()), "",
             table_markdown.strip(), "", ""]
    section = "\n".join(lines)
    folder = os.path.dirname(os.path.abspath(path))
    with _locked(folder):
        old = ""
        if os.path.exists(path):
            with open(path, encoding="utf-8") as f:
                old = f.read()
        if not old:
            old = "# Benchmark results\n\nAppended by the scripts in `benchmarks/`.\n\n"
        elif not old.endswith("\n\n"):
            old += "\n" if old.endswith("\n") else "\n\n"
        fd, tmp = tempfile.mkstemp(prefix=".RESULTS.", suffix=".tmp", dir=folder)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(old + section)
            os.chmod(tmp, 0o644)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    return section


def publish(title: str, sections: list[str], *, target_headers: list[str], targets: list,
            after_targets: list[str] = (), total_s: float, load_at_start: str,
            load_note: str = "", append: bool = True, extra_info: dict | None = None) -> str:
    """The common end of every benchmark: the sections, the targets table (then
    ``after_targets``), the wall time and load averages; printed, and appended to
    ``RESULTS.md`` unless ``append`` is False. Returns the markdown."""
    load_end = "%.2f %.2f %.2f" % os.getloadavg()
    md = "\n\n".join([*sections, "**Targets**", markdown_table(target_headers, targets),
                       *after_targets,
                       f"Total benchmark wall time {total_s:.0f} s; load average at start "
                       f"{load_at_start}, at end {load_end}{load_note}."])
    print()
    print(md)
    if append:
        append_results(title, md, extra_info=extra_info)
        print("\nappended to benchmarks/RESULTS.md")
    return md
