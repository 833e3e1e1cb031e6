"""Benchmark: cold start of a fresh install, ``cascade demo --no-viz`` cold and warm.

What a new user meets: a fresh copy of the repository, a fresh venv, ``pip install -e .``,
an empty XDG cache (the twin model cache) and an empty Numba cache. Then
``cascade demo --no-viz`` runs twice in the same venv: ``cold`` (everything compiled and
cached on first use) and ``warm`` (caches filled by the cold run). Every line the command
prints (stdout and stderr merged, progress-bar redraws included) is timestamped from the
process start.

Run: ``python benchmarks/bench_cold_start.py [ROOT] [--source head|worktree] [--warm 1]
[--json] [--lines] [--keep]`` or ``python benchmarks/bench_cold_start.py
--kernels``. ``ROOT`` is the repository root (default: this file's
parent's parent). ``--source head`` clones the committed ``HEAD``; ``--source worktree``
copies the tracked and untracked-but-not-ignored files as they are on disk (to measure
uncommitted work). Prints, per run, the time to the first goal reached (the progress bar
leaving 0/N), the time of the first-run compile notice if one was printed, and the total
[s]; beside the wall clock, the CPU time the demo process had used when its first goal was
reached (user + system, read from ``/proc/PID/stat`` as the line appears). Wall-clock
figures on a shared machine are noisy (other processes take the cores): repeat, compare
medians, and read the CPU figure, which is what the run costs on an idle machine.

``--kernels`` runs the goals of ``cascade demo --no-viz`` of the installed tree once in a
child process with an empty temporary Numba cache (with the CLI's helper process for the
late kernels, see :mod:`pneutrunk.cascade.warmup`; ``PNEUTRUNK_BACKGROUND_COMPILE=0`` for
none), and prints every project kernel this process compiled: when the compilation
started, its time including the kernels it pulled in [s] (top-level calls only), wall and
CPU (``time.process_time``), and whether it came before the first goal; the compile CPU by
owner (the resolver, ``pneutrunk.cascade.resolver``; the module level,
``pneutrunk.modules``); and every helper compiled more than once (a ``register_jitable``
helper compiles once per caller *kind*: Numba keys it on the caller's flags, and a jitable
caller has no CPython wrapper).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

# tqdm draws "goals:  17%|...| 1/6 [...]": the first goal is done when the count leaves 0.
GOAL_COUNT = re.compile(r"goals:.*?\|\s*(\d+)/(\d+)")
COMPILE_NOTICE = re.compile(r"compiling", re.IGNORECASE)


def copy_source(root: Path, dest: Path, source: str) -> None:
    """Put a copy of the repository at ``dest``: a clone of HEAD or the work tree's files."""
    if source == "head":
        subprocess.run(["git", "clone", "-q", str(root), str(dest)], check=True)
        return
    listed = subprocess.run(
        ["git", "-C", str(root), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        check=True, capture_output=True).stdout.split(b"\0")
    for raw in listed:
        if not raw:
            continue
        rel = Path(os.fsdecode(raw))
        src = root / rel
        if not src.is_file():  # deleted but still in the index
            continue
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dest / rel)


def install(repo: Path, venv: Path) -> float:
    """Create ``venv``, ``pip install -e repo`` into it; returns the time taken [s]."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    log = venv.parent / "install.log"
    with log.open("w") as out:
        done = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q",
                               "-e", str(repo)], stdout=out, stderr=subprocess.STDOUT)
    if done.returncode != 0:
        sys.exit("pip install failed:\n" + "".join(log.read_text().splitlines(True)[-5:]))
    return time.perf_counter() - t0


def process_cpu_s(pid: int) -> float | None:
    """User + system CPU time [s] the process ``pid`` has used so far (Linux ``/proc``)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # Fields after the command name (which may hold spaces, inside parentheses).
    fields = stat.rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def timed_run(command: list[str], env: dict[str, str], cwd: Path) -> dict:
    """Run ``command``, timestamp each output line; returns the figures and the lines."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            env=env, cwd=cwd, bufsize=0)
    lines: list[tuple[float, str]] = []
    first_goal_s = None
    first_goal_cpu_s = None
    notice_s = None
    buf = bytearray()
    while True:
        ch = proc.stdout.read(1)
        if not ch:
            break
        if ch in b"\r\n":
            text = buf.decode(errors="replace").strip()
            buf.clear()
            if not text:
                continue
            now = time.perf_counter() - t0
            lines.append((now, text))
            match = GOAL_COUNT.search(text)
            if first_goal_s is None and match and int(match.group(1)) >= 1:
                first_goal_s = now
                first_goal_cpu_s = process_cpu_s(proc.pid)
            if notice_s is None and COMPILE_NOTICE.search(text):
                notice_s = now
        else:
            buf += ch
    proc.wait()
    return {"exit": proc.returncode, "first_goal_s": first_goal_s,
            "first_goal_cpu_s": first_goal_cpu_s, "notice_s": notice_s,
            "total_s": time.perf_counter() - t0, "lines": lines}


def count_cache_files(*dirs: Path) -> int:
    """Numba cache index files (``*.nbi``) under ``dirs``."""
    return sum(1 for d in dirs if d.exists() for _ in d.rglob("*.nbi"))


def bench(root: Path, source: str, warm_runs: int, keep: bool) -> dict:
    """Fresh copy + venv + install in a temporary directory, then cold and warm demo runs."""
    tmp = Path(tempfile.mkdtemp(prefix="pneutrunk-cold-"))
    try:
        repo, venv = tmp / "repo", tmp / "venv"
        copy_source(root, repo, source)
        install_s = install(repo, venv)
        env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
        env.update(XDG_CACHE_HOME=str(tmp / "xdg"), NUMBA_CACHE_DIR=str(tmp / "numba"),
                   PATH=f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}",
                   VIRTUAL_ENV=str(venv))
        for inherited in ("PYTHONPATH", "PYTHONDONTWRITEBYTECODE", "PYTHONHOME"):
            env.pop(inherited, None)
        before = count_cache_files(tmp / "numba", repo)
        if before:
            sys.exit(f"the Numba cache is not empty before the cold run ({before} index files)")
        runs = []
        for label in ["cold"] + ["warm"] * warm_runs:
            run = timed_run([str(venv / "bin" / "cascade"), "demo", "--no-viz"], env, tmp)
            run["label"] = label
            run["cache_index_files"] = count_cache_files(Path(env["NUMBA_CACHE_DIR"]), repo)
            runs.append(run)
        return {"source": source, "install_s": round(install_s, 2), "runs": runs,
                "tmp": str(tmp) if keep else None}
    finally:
        if not keep:
            shutil.rmtree(tmp, ignore_errors=True)


#: Who owns a kernel, by module prefix (the first that matches).
KERNEL_OWNERS = (("pneutrunk.cascade.resolver.", "resolver"), ("pneutrunk.modules.", "modules"),
                 ("pneutrunk.", "other"))


@dataclass(frozen=True)
class KernelCompile:
    """One top-level compilation (a kernel called from Python, with what it pulled in).

    Attributes:
        name: ``module.qualname`` of the kernel.
        start_s: When it started, from the demo's start [s].
        wall_s: Its wall-clock time [s].
        cpu_s: Its CPU time (this process) [s].
        before_first_goal: It started before the first goal was reached.
    """

    name: str
    start_s: float
    wall_s: float
    cpu_s: float
    before_first_goal: bool


def owner_of(name: str) -> str:
    """The owner label of a kernel (:data:`KERNEL_OWNERS`)."""
    return next((label for prefix, label in KERNEL_OWNERS if name.startswith(prefix)), "numba")


def run_demo_recording_compiles() -> tuple[list[KernelCompile], dict[str, float]]:
    """Run the demo's goals as ``cascade demo --no-viz`` does, recording every compile.

    Returns:
        The top-level compilations, and the wall/CPU times [s] of the first goal and the
        whole run (``first_goal_s``, ``first_goal_cpu_s``, ``total_s``, ``total_cpu_s``).
    """
    from numba.core import event

    t0, c0 = time.perf_counter(), time.process_time()
    marks: dict[str, float] = {}
    open_compiles: list[tuple[str, float, float]] = []
    top_level: list[KernelCompile] = []

    class Recorder(event.Listener):
        def on_start(self, ev: event.Event) -> None:
            func = ev.data["dispatcher"].py_func
            open_compiles.append((f"{func.__module__}.{func.__qualname__}",
                                  time.perf_counter(), time.process_time()))

        def on_end(self, ev: event.Event) -> None:
            name, start, cpu = open_compiles.pop()
            if not open_compiles:
                top_level.append(KernelCompile(
                    name, start - t0, time.perf_counter() - start, time.process_time() - cpu,
                    "first_goal_s" not in marks))

    def progress(index: int, total: int, goal: object) -> None:
        if index == 1:
            marks["first_goal_s"] = time.perf_counter() - t0
            marks["first_goal_cpu_s"] = time.process_time() - c0

    event.register("numba:compile", Recorder())
    from pneutrunk.cascade.config import default_config
    from pneutrunk.cascade.demo import run_demo
    from pneutrunk.cascade.runtime.runtime import Chain
    from pneutrunk.cascade.warmup import KernelWarmup

    # As the CLI: the helper process takes the late kernels (unless switched off).
    with KernelWarmup(command_name="cascade demo", background=True), \
            Chain(default_config(), seed=0) as chain:
        run_demo(chain, progress=progress)
    marks["total_s"] = time.perf_counter() - t0
    marks["total_cpu_s"] = time.process_time() - c0
    return top_level, marks


def compiled_more_than_once() -> dict[str, int]:
    """Project functions compiled more than once in this process: name -> compilations.

    Counts every signature of every dispatcher, the hidden ones Numba makes for
    ``register_jitable`` helpers included (one per caller kind, see ``--kernels``).
    """
    import gc

    from numba.core.registry import CPUDispatcher

    counts: dict[str, int] = {}
    for d in gc.get_objects():
        if isinstance(d, CPUDispatcher) and d.py_func.__module__.startswith("pneutrunk."):
            name = f"{d.py_func.__module__}.{d.py_func.__qualname__}"
            counts[name] = counts.get(name, 0) + len(d.signatures)
    return {name: n for name, n in sorted(counts.items()) if n > 1}


def kernel_compiles() -> None:
    """In this process: run the demo, then print the compile table (see ``--kernels``)."""
    compiles, marks = run_demo_recording_compiles()
    print(f"demo {marks['total_s']:.1f} s wall, {marks['total_cpu_s']:.1f} s CPU; first goal "
          f"at {marks.get('first_goal_s', math.nan):.1f} s wall, "
          f"{marks.get('first_goal_cpu_s', math.nan):.1f} s CPU")
    print("start [s]  wall [s]  CPU [s]  before 1st goal  kernel (top-level call)")
    for k in compiles:
        print(f"{k.start_s:9.2f}  {k.wall_s:8.2f}  {k.cpu_s:7.2f}  "
              f"{'yes' if k.before_first_goal else 'no':>15s}  {k.name}")
    print("CPU [s] of compilation by owner: before the first goal / in all")
    for _, label in KERNEL_OWNERS:
        mine = [k for k in compiles if owner_of(k.name) == label]
        early = sum(k.cpu_s for k in mine if k.before_first_goal)
        print(f"  {label:9s} {early:6.2f} / {sum(k.cpu_s for k in mine):6.2f}"
              f"  ({len(mine)} kernels)")
    twice = compiled_more_than_once()
    print("compiled more than once: " + (", ".join(f"{n} x{c}" for n, c in twice.items())
                                          if twice else "none"))


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def main() -> None:
    """Command-line entry."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", nargs="?", type=Path,
                        default=Path(__file__).resolve().parent.parent)
    parser.add_argument("--source", choices=("head", "worktree"), default="head")
    parser.add_argument("--warm", type=int, default=1, help="number of warm runs")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--lines", action="store_true", help="print every timestamped line")
    parser.add_argument("--keep", action="store_true", help="keep the temporary directory")
    parser.add_argument("--kernels", action="store_true",
                        help="per-kernel compile table of the installed tree instead")
    parser.add_argument("--kernels-here", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.kernels_here:
        kernel_compiles()
        return
    if args.kernels:
        with tempfile.TemporaryDirectory(prefix="pneutrunk-kernels-") as tmp:
            env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
            env.update(NUMBA_CACHE_DIR=tmp)
            subprocess.run([sys.executable, __file__, "--kernels-here"], env=env, check=True)
        return
    result = bench(args.root.resolve(), args.source, args.warm, args.keep)
    if args.json:
        for run in result["runs"]:
            run["lines"] = [[round(t, 3), text] for t, text in run["lines"]]
            for key in ("first_goal_s", "first_goal_cpu_s", "notice_s", "total_s"):
                if run[key] is not None:
                    run[key] = round(run[key], 3)
        print(json.dumps(result, indent=2))
        return
    print(f"source {result['source']}, install {result['install_s']:.1f} s"
          + (f", kept in {result['tmp']}" if result["tmp"] else ""))
    print("run          exit  first goal [s]  first goal CPU [s]  compile notice [s]  "
          "total [s]  cache index files")
    for run in result["runs"]:
        print(f"{run['label']:11s}  {run['exit']:4d}  {_fmt(run['first_goal_s']):>14s}  "
              f"{_fmt(run['first_goal_cpu_s']):>18s}  "
              f"{_fmt(run['notice_s']):>18s}  {run['total_s']:9.2f}  "
              f"{run['cache_index_files']:17d}")
        if args.lines:
            for t, text in run["lines"]:
                print(f"    [{t:6.2f}s] {text[:150]}")


if __name__ == "__main__":
    main()
