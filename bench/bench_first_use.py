"""A first use's time: cold runs (empty numba and table caches) beside warm ones, and the compiles.

Default: `ebca simulate paper-3 --quiet --out DIR` (or --spec NAME) run REPEAT times (3) on empty
caches with the parallel warm-up (model/jit_warm.py, EBCA_JIT_WARM=always: also when no core is
spare) and as many times without it (EBCA_JIT_WARM=0), alternating, then REPEAT times warm; each run
in a fresh process (this script with --one), printing its wall time, the CPU of the main process and
of the warm-up child (user + sys), the 1-minute load average at its start and end, and (labelled
"est.") the wall time the same CPU would take on two otherwise idle cores: max(main's CPU up to its
wait for the child, main's CPU when it spawned the child + the child's CPU) + main's CPU after the
wait. The wall time is the measurement; the estimate is only a reading of the CPU times, never a
substitute for it.
On a shared machine the measured wall is longer, and the child barely shortens it: Linux shares
the cores per session (autogroup), not per process. `--idle-below L` waits (up to --idle-wait-s,
default 600 s) before each run until the 1-minute load average is below L, to measure at a quiet
moment; the load is printed either way.

--compiles [ARGS...]: one cold run in this process without the warm-up, listening to numba's
"numba:compile" events: each dispatcher's compile time *exclusive* of the kernels it compiled on
the way (a kernel's callees compile inside its type inference), as thread CPU seconds, with the
number of specialisations. Prints nothing it did not measure; asserts nothing.

--cmd "check paper-3 --budget 24": any ebca command instead (DIR: a new folder). --one prints, besides,
each process's tasks with their thread CPU and the functions both compiled (EBCA_JIT_WARM_LOG).

Run: python bench/bench_first_use.py [--repeat N] [--spec paper-3-quad] [--idle-below 0.5]
     python bench/bench_first_use.py --repeat 1 --cmd "check paper-3 --budget 24"
     python bench/bench_first_use.py --compiles [simulate paper-3-quad --out /tmp/q]
"""

from __future__ import annotations

import json
import os
import resource
import shlex
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict


def _cold_env(serial: bool) -> None:
    os.environ["NUMBA_CACHE_DIR"] = os.environ.get("BENCH_NUMBA_CACHE_DIR") or tempfile.mkdtemp(
        prefix="ebca-numba-")
    os.environ["EBCA_CACHE_DIR"] = os.environ.get("BENCH_EBCA_CACHE_DIR") or tempfile.mkdtemp(
        prefix="ebca-tables-")
    os.environ["EBCA_JIT_WARM"] = "0" if serial else "always"  # the child even without a spare core


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def one(serial: bool, cmd: str) -> None:
    """One `ebca CMD` in this process (DIR: a new folder); prints a JSON line of its times."""
    _cold_env(serial)
    log = tempfile.mktemp(prefix="ebca-warm-log-")
    os.environ["EBCA_JIT_WARM_LOG"] = log
    load = os.getloadavg()[0]
    w0 = time.perf_counter()
    marks: dict[str, float] = {}
    from ebca.model import jit_warm

    jit_warm.log_compiles()

    start, finish = jit_warm.start, jit_warm.finish

    spawn = jit_warm._spawn

    def timed_spawn(*a, **k):  # (before numba's import on a first use: jit_warm._probably_cold)
        marks.setdefault("spawned", _cpu())
        return spawn(*a, **k)

    def timed_start(*a, **k):
        warm = start(*a, **k)
        marks.setdefault("spawned", _cpu())
        return warm

    def timed_finish(warm):
        marks["finish"] = _cpu()
        if warm is not None:
            jit_warm._work(warm.folder, warm.todo, warm.quad, spec_path=warm.spec_path, sweep=warm.sweep)
        marks["waits"] = _cpu()
        finish(warm)
        marks["waited"] = _cpu()

    mine: list = []
    compile_group, warm_tables = jit_warm.compile_group, jit_warm.warm_tables

    def timed_compile_group(i, quad=False, sweep=False):
        mine.append(i)
        compile_group(i, quad, sweep)

    def timed_warm_tables(path):
        mine.append(jit_warm.TABLES)
        warm_tables(path)

    jit_warm.start, jit_warm.finish, jit_warm._spawn = timed_start, timed_finish, timed_spawn
    jit_warm.compile_group, jit_warm.warm_tables = timed_compile_group, timed_warm_tables
    import ebca.cli

    argv = [tempfile.mkdtemp(prefix="ebca-out-") if a == "DIR" else a for a in shlex.split(cmd)]
    try:
        ebca.cli.main(argv)
    except SystemExit:
        pass
    wall, cpu, child = time.perf_counter() - w0, _cpu(), _child_cpu()
    idle = max(marks["waits"], marks["spawned"] + child) + (cpu - marks["waited"]) if child else cpu
    print(json.dumps({"wall_s": wall, "main_cpu_s": cpu, "child_cpu_s": child, "load": load,
                      "load_end": os.getloadavg()[0],
                      "idle_2core_s": idle,
                      "main_groups": mine,
                      **{f"main_cpu_{k}_s": v for k, v in marks.items()},
                      **_read_log(log, w0)}))


def _read_log(path: str, w0: float) -> dict:
    """The warm-up log (model/jit_warm.py EBCA_JIT_WARM_LOG): each process's tasks with their thread
    CPU, its numba compiling, and the functions both processes compiled (work done twice, or two
    specialisations of one function: the log names functions, not signatures)."""
    if not os.path.exists(path):
        return {}
    rows = [json.loads(line) for line in open(path)]
    os.unlink(path)
    me = os.getpid()
    out: dict = {}
    compiled: dict[str, dict[str, float]] = {"main": defaultdict(float), "child": defaultdict(float)}
    for r in rows:
        who = "main" if r["pid"] == me else "child"
        if "task" in r:
            out.setdefault(f"{who}_tasks", []).append([r["task"], round(r["cpu_s"], 2)])
        elif "compile" in r and not r["nested"]:
            compiled[who][r["compile"]] += r["cpu_s"]
        elif "child_started" in r:
            out["child_started_s"] = round(r["child_started"] - (time.time() - (time.perf_counter() - w0)), 2)
    for who, d in compiled.items():
        out[f"{who}_compile_cpu_s"] = round(sum(d.values()), 2)
    out["twice"] = {k: round(min(compiled["main"][k], compiled["child"][k]), 2)
                    for k in compiled["main"] if k in compiled["child"]}
    return out


def _quiet_moment(below: float | None, wait_s: float) -> None:
    """Wait until the 1-minute load average is below `below` (or `wait_s` has passed)."""
    end = time.monotonic() + wait_s
    while below is not None and os.getloadavg()[0] >= below and time.monotonic() < end:
        time.sleep(5.0)


def bench(repeat: int, cmd: str, below: float | None = None, wait_s: float = 600.0) -> None:
    rows = []
    env = dict(os.environ)
    for i in range(2 * repeat):
        serial = i % 2 == 1
        env = dict(os.environ, BENCH_NUMBA_CACHE_DIR=tempfile.mkdtemp(prefix="ebca-numba-"),
                   BENCH_EBCA_CACHE_DIR=tempfile.mkdtemp(prefix="ebca-tables-"))
        _quiet_moment(below, wait_s)
        rows.append(("cold, serial" if serial else "cold, parallel", _run(serial, env, cmd)))
    for _ in range(repeat):  # on the caches the last cold run filled
        _quiet_moment(below, wait_s)
        rows.append(("warm", _run(False, env, cmd)))
    print(f"ebca {cmd}, each in a fresh process (CPU = user + sys, child = the warm-up child and any "
          "sweep workers; "
          "load = 1-min load average at start -> end; est. = the same CPU laid on 2 idle cores, "
          "not a measurement):")
    for kind, r in rows:
        print(f"  {kind:15s} {r['wall_s']:6.1f} s wall at load {r['load']:4.1f} -> {r['load_end']:4.1f}; "
              f"CPU main {r['main_cpu_s']:5.1f} + child {r['child_cpu_s']:4.1f} s; "
              f"est. {r['idle_2core_s']:5.1f} s"
              + (f"; compiled twice: {r['twice']}" if r.get("twice") else ""))


def _run(serial: bool, env: dict, cmd: str) -> dict:
    argv = [sys.executable, __file__, "--one", "--cmd", cmd] + (["--serial"] if serial else [])
    out = subprocess.run(argv, env=env, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def compiles(argv: list[str]) -> None:
    _cold_env(serial=True)
    args = argv or ["simulate", "paper-3", "--out", tempfile.mkdtemp(prefix="ebca-out-")]
    c0, w0 = time.process_time(), time.perf_counter()
    from numba.core import event

    excl: dict[str, float] = defaultdict(float)
    count: Counter = Counter()
    stack: list[tuple[str, float]] = []

    def name_of(ev) -> str:
        fn = ev.data["dispatcher"].py_func
        return f"{fn.__module__}.{fn.__qualname__}"

    class Listener(event.Listener):
        def on_start(self, ev) -> None:
            stack.append((name_of(ev), time.thread_time()))

        def on_end(self, ev) -> None:
            name, t0 = stack.pop()
            dt = time.thread_time() - t0
            excl[name] += dt
            count[name] += 1
            if stack:
                excl[stack[-1][0]] -= dt

    event.register("numba:compile", Listener())
    import ebca.cli

    c_imp = time.process_time() - c0
    try:
        ebca.cli.main(args)
    except SystemExit:
        pass
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    total = sum(excl.values())
    print(f"ebca {' '.join(args)} on empty caches, serial: {wall:.1f} s wall, {cpu:.1f} s CPU; importing "
          f"ebca.cli {c_imp:.2f} s CPU; numba compiling {total:.1f} s thread CPU ({sum(count.values())} "
          f"compiles of {len(count)} functions); the rest {cpu - total:.1f} s")
    by_mod: dict[str, float] = defaultdict(float)
    for name, t in excl.items():
        by_mod[name.rsplit(".", 1)[0]] += t
    print("by module (thread CPU s):")
    for mod, t in sorted(by_mod.items(), key=lambda kv: -kv[1]):
        print(f"  {t:6.2f}  {mod}")
    print("by function (exclusive thread CPU s, x specialisations):")
    for name, t in sorted(excl.items(), key=lambda kv: -kv[1]):
        if t >= 0.02:
            print(f"  {t:6.2f}  x{count[name]:<3d} {name}")


def main(argv: list[str]) -> None:
    name = argv[argv.index("--spec") + 1] if "--spec" in argv else "paper-3"
    cmd = argv[argv.index("--cmd") + 1] if "--cmd" in argv else f"simulate {name} --quiet --out DIR"
    if argv[:1] == ["--one"]:
        one("--serial" in argv, cmd)
    elif argv[:1] == ["--compiles"]:
        compiles(argv[1:])
    else:
        below = float(argv[argv.index("--idle-below") + 1]) if "--idle-below" in argv else None
        wait_s = float(argv[argv.index("--idle-wait-s") + 1]) if "--idle-wait-s" in argv else 600.0
        bench(int(argv[argv.index("--repeat") + 1]) if "--repeat" in argv else 3, cmd, below, wait_s)


if __name__ == "__main__":
    main(sys.argv[1:])
