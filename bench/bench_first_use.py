"""Where a first use's time goes: numba's compile time per kernel (its event API), per module.

Runs one `ebca` command in this process on an empty numba cache and an empty table cache
(NUMBA_CACHE_DIR and EBCA_CACHE_DIR new folders, set before numba is imported), listening to
numba's "numba:compile" events: each dispatcher's compile time *exclusive* of the kernels it
compiled on the way (a kernel's callees are compiled inside its type inference), as thread CPU
seconds, with the number of specialisations (a count above 1 is a kernel compiled once per
argument-type combination its callers used). Prints nothing it did not measure; asserts nothing.

Run: python bench/bench_first_use.py [ARGS...]   (default: simulate paper-3 --out a new folder)
e.g. python bench/bench_first_use.py simulate paper-3-quad --out /tmp/q
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from collections import Counter, defaultdict


def main(argv: list[str]) -> None:
    os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="ebca-numba-")
    os.environ["EBCA_CACHE_DIR"] = tempfile.mkdtemp(prefix="ebca-tables-")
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
    print(f"ebca {' '.join(args)} on empty caches: {wall:.1f} s wall, {cpu:.1f} s CPU; importing ebca.cli "
          f"{c_imp:.2f} s CPU; numba compiling {total:.1f} s thread CPU ({sum(count.values())} compiles of "
          f"{len(count)} functions); the rest {cpu - total:.1f} s")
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


if __name__ == "__main__":
    main(sys.argv[1:])
