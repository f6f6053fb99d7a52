"""A cold numba cache compiled on both cores: a child process takes half of the kernels.

numba compiles one function at a time, holding the GIL and its compiler lock, so a first use (about
9 s of compiling in 13.5 s of CPU for `ebca simulate paper-3`) runs on one core. When the cache
lacks any of the kernels listed in `GROUPS`, `start()` spawns a child (`python -m
ebca.model.jit_warm`) and `finish()` makes both processes take groups from one list, largest first,
by creating a claim file each (O_EXCL, so a group is compiled by one process only); every compile
goes into numba's own `cache=True` cache, and the main process then loads the child's kernels from
it at their first call.

Why this cannot change a number: each kernel is compiled with the argument types its lazy
dispatch would give it (`tuple` of types, the same cache key), by the same numba, from the same
source; which process compiled it only decides who writes the cache file. Why the cache stays whole:
each function has its own index and data files, numba writes each by a temporary file and
os.replace, and a group is compiled by one process (a callee that two groups share may be compiled by
both, which writes the same key twice). A quadrotor spec adds `QUAD_GROUPS`, and, when its tables are
not in the disk cache, the task `TABLES`: the child computes them (`warm_tables`, the run's own
calls, written atomically to model/disk_cache.py's folder) while the main process compiles, and the
run reads them; a table is the same number whichever process computed it (the same code and
kernels; stored by repr, exact).

When it does nothing: no spare core (`spare_cores`; `EBCA_JIT_WARM=always` spawns anyway), numba
missing, its JIT disabled (`NUMBA_DISABLE_JIT=1`) or its cache disabled (no locator could write one:
model/_jit.py then compiles without a cache), `EBCA_JIT_WARM=0`, a cache folder that cannot be
written, or every listed kernel already cached (the check reads numba's index files: a few
milliseconds, through numba's private cache objects: if a numba version changes them, the check
raises and `start` returns None). Then the kernels compile lazily in the one process, as without
this module, and nothing is printed.

No process or claim is left behind: the claims live in a new temporary folder per run, so a claim
of a killed child (or of a killed run) cannot block a later run; the group it held is compiled
lazily by the main process. The child dies with its parent (Linux PR_SET_PDEATHSIG; elsewhere a check
of its parent between groups) and then removes the claims folder; the parent kills the child
and removes the folder on any error or Ctrl-C before or while waiting (`cancel`), or after
`_CHILD_TIMEOUT_S`. A kernel the child did not compile is compiled lazily by the main process as
before, so a failed child costs time only.
"""

from __future__ import annotations

import importlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass

__all__ = ["GROUPS", "QUAD_GROUPS", "SWEEP_GROUPS", "TABLES", "groups", "child_order", "tables_wanted",
           "warm_tables", "uses_quadrotor", "Warm", "cold_groups", "compile_group", "spare_cores", "start",
           "preload_outputs", "finish", "cancel", "argtypes"]

_CHILD_TIMEOUT_S = 300.0

# The simulate path's kernels, as their callers in Python dispatch them (for paper-3; the eager,
# explicitly typed helpers `_step`, `_integral`, `_finish` are compiled at import and not listed).
# A group is compiled by one process. Ordered about largest first (thread CPU of compiling,
# `python bench/bench_first_use.py --compiles`), except that a shared callee comes before its callers
# and a large group between them, so that its callers usually find it compiled (in this process or
# in the cache: a callee's compile tries numba's cache first) rather than compile it a second time.
# Type names: f8 i8 b1 scalars; "f8[:,::1]" a C-contiguous 2-d float64 array, "f8[:,:]" one of any
# layout; a trailing "ro"
# marks a readonly array (a frozen module constant). tests/test_first_use_kernels.py checks that
# a paper-3 run dispatches nothing outside this list and everything in it.
_A1, _A2, _A3 = "f8[::1]", "f8[:,::1]", "f8[:,:,::1]"
_I1, _B1 = "i8[::1]", "b1[::1]"
GROUPS: tuple[tuple[tuple[str, str, tuple[str, ...]], ...], ...] = (
    (("compiled_crossing", "_crossing",
      ("i8[:,::1]", _I1, _A2, _A1, _A1, "f8", "f8", "f8", "f8", "f8", "i8", "f8", _A2)),),
    (("trajectory_jet", "_smoothstep_jet_kernel", (_A1, _A2, _I1)),),  # a callee of the next three
    (("planner_kernels", "score_bumps",
      (_A3, _A3, "f8[:,::1]ro", _A3, _I1, _A3, _I1, _A2, _A1, _A1, "f8", "f8", _A1, _B1, _A1, "f8")),),
    (("trajectory_jet", "_ramp_rows", (_A1, "f8", "f8", "f8", _A1, "i8", _A2, _I1)),),
    (("trajectory_jet", "_straight_kernel",
      (_A1, "f8", "f8", "f8", "f8", "f8", _A1, _A1, _A1, "i8", _A2, _I1)),
     ("trajectory_jet", "_flee_kernel", (_A1, "f8", "f8", _A1, _A1, _A1, _A1, "i8", _A2, _I1))),
    (("trajectory_jet", "_bump_kernel", (_A3, _A1, "f8", "f8", "f8", "f8", _A1, _A1, _A2, _I1)),
     ("trajectory_jet", "_leibniz_kernel", (_A3, _A3, _A2, _A1, _A2)),
     ("trajectory_jet", "_leibniz_kernel", (_A3, _A3, _A2, _A1, "f8[:,:]"))),  # main's s10-speed: a view
    (("planner_kernels", "interval_bounds_into", (_A1, _A2, _A2, _A2, _A2, _A1, _A1)),),
    (("planner_kernels", "score_targets",
      (_A3, "f8[:,::1]ro", _A3, _A3, _A3, _I1, _A3, _I1, _A1, _A1, "f8", "f8", _A1, _B1, _A1)),),
    (("planner_kernels", "score_rejoin",
      (_A3, _A3, _A3, _A1, _A3, _A3, _I1, _A2, "f8[:,::1]ro", _A1, _A1, "f8", "f8", _A1, _B1, _A1, "f8")),),
    (("planner_kernels", "straight_warp_rows_into",
      ("f8[::1]ro", _A1, _A1, _A3, _I1, _A1, _A1, "f8", "f8", "f8", "f8", "f8", _A1, _A1, _A1, _A3,
       _A3, _A3)),),
    (("smooth_kernels", "integral_into", (_A1, _A1, _A1)),
     ("smooth_kernels", "integral_diff_into", (_A1, _A1, _A1, _A1)),
     ("smooth_kernels", "ramp_diff_into", (_A1, _A1, _A1, "i8", _A1)),
     ("smooth_kernels", "smoothstep_into", (_A1, _A1, "i8", _A1)),
     ("smooth_kernels", "ramp_into", (_A1, "f8", "f8", "f8", "f8", "f8", "i8", _A1, _A1, _A1)),
     # a readonly first argument: main's catch-up (planner_moves) passes a frozen time grid
     ("smooth_kernels", "ramp_into", ("f8[::1]ro", "f8", "f8", "f8", "f8", "f8", "i8", _A1, _A1, _A1))),
    (("planner_kernels", "hermite_basis_into", (_A1, _A2, _I1, _A2)),),
    (("planner_kernels", "warp_inverse_bisect", ("f8", "f8", "f8", "f8", "f8", "f8", _A1)),),
)
# A quadrotor spec (paper-3-quad) dispatches all of the above with the same types, and these.
QUAD_GROUPS: tuple[tuple[tuple[str, str, tuple[str, ...]], ...], ...] = (
    (("controller", "fly_kernel", (_A1, "f8", "i8", _A2, _A1, _A1, _A2, "f8", "f8", "f8")),),
    (("flatness", "flat_kernel", (_A2, _A2, _A2, "f8[::1]ro", "f8", "f8[:,::1]ro")),),
    (("reference_filter", "_window_sums", (_A1, _A1, _A2, _A2, _A2, _I1, "i8", "f8", "f8", "i8", _A2)),),
    (("quadrotor", "_gauss_markov", (_A2, _A1, _A1, _A2)),),
)


# A quadrotor spec's first use also computes its tables (model/disk_cache.py: the controller design,
# the tracking-error bounds, ...: about 4 s of CPU with python-control's import, on the main
# process's path before this task existed). TABLES is that task's name in a work list: the child
# takes it (and the kernels it flies, _TABLE_KERNELS) first, while the main process compiles the
# point-mass kernels; the run then reads the tables from the disk cache.
TABLES = "tables"
_TABLE_KERNELS = ("fly_kernel", "_window_sums", "_gauss_markov")  # flat_kernel: the spec's load


# `ebca check`'s sweep (its adversary cases, tests/test_first_use_kernels.py) dispatches these too
# (a planner path paper-3's own run does not take); compiled by check's warm-up, not by simulate's.
SWEEP_GROUPS: tuple[tuple[tuple[str, str, tuple[str, ...]], ...], ...] = (
    (("planner_kernels", "score_offset_targets",
      (_A3, "f8[:,::1]ro", _A3, _A3, _I1, _A2, _A3, _I1, _A1, _A1, "f8", "f8", _A1, _B1, _A1, "f8")),),
)


def groups(quad: bool = False, sweep: bool = False) -> tuple:
    """The groups a spec's run dispatches: the point-mass path's (with `sweep`, a check's sweep's
    after the largest three), then a quadrotor's (which the child takes first, for the tables; the
    main process reaches them last)."""
    base = GROUPS[:3] + SWEEP_GROUPS + GROUPS[3:] if sweep else GROUPS
    return base + QUAD_GROUPS if quad else base


def child_order(todo: list, quad: bool, sweep: bool = False) -> list:
    """The child's work list: for a quadrotor with TABLES to do, the kernels the tables fly, then the
    tables, then the rest as the main process takes them (largest first); else the main's list."""
    if TABLES not in todo:
        return list(todo)
    first = [i for i in todo if i != TABLES and groups(quad, sweep)[i][0][1] in _TABLE_KERNELS]
    return first + [TABLES] + [i for i in todo if i != TABLES and i not in first]


def tables_wanted(spec_path) -> bool:
    """Whether a spec's tables are worth computing in the child: a quadrotor spec whose tables the
    disk cache (model/disk_cache.py) would keep and does not yet hold. Which tables a run reads
    is known only by computing them, so this answers yes whenever the cache folder lacks a file of
    each kind `warm_tables` writes; a wrong yes costs the child the reads of a cached table."""
    from .disk_cache import cache_dir

    if spec_path is None or not uses_quadrotor(spec_path):
        return False
    folder = cache_dir()
    if folder is None:
        return False  # EBCA_CACHE_DIR=off: the child's tables would not reach the main process
    try:
        names = {f.name.split("-", 1)[0] for f in folder.glob("*-*.json")}
    except OSError:
        return True
    return not {"controller_design", "tracking_bound", "step_response_bound"} <= names


def warm_tables(spec_path) -> None:
    """Compute (or read) the disk-cached tables a run of the spec reads: the same calls, with the
    same arguments, as the run makes (so the same keys; tests/test_first_use_kernels.py checks that
    a run after this writes no new table)."""
    from .controller import design_controller, step_response_bound_s
    from .spec import load_spec
    from .vehicle import effective_tracking_error_m

    spec = load_spec(spec_path)
    effective_tracking_error_m(spec)  # the follower's tracking bound, the leader's bound, the L1 gain
    for p in (spec.follower_quadrotor, spec.leader_quadrotor):
        if p is not None:
            design_controller(p)
            step_response_bound_s(p)


def argtypes(names: tuple[str, ...]) -> tuple:
    """numba types of the short names, as a tuple: the key lazy dispatch caches a kernel under."""
    from numba import types

    scalars = {"f8": types.float64, "i8": types.int64, "b1": types.boolean}

    def one(name: str):
        if name in scalars:
            return scalars[name]
        base, _, dims = name.partition("[")
        readonly = dims.endswith("ro")
        dims = dims.removesuffix("ro")
        ndim = dims.count(",") + 1
        if base in scalars and dims == ":," * (ndim - 1) + "::1]":
            return types.Array(scalars[base], ndim, "C", readonly=readonly)
        if base in scalars and dims == ":," * (ndim - 1) + ":]":  # any layout (a strided view)
            return types.Array(scalars[base], ndim, "A", readonly=readonly)
        raise ValueError(f"unknown argument type name {name!r}")

    return tuple(one(n) for n in names)


def _dispatcher(module: str, name: str):
    return getattr(importlib.import_module(f"{__package__}.{module}"), name)


def _dispatchers_ok() -> bool:
    """numba compiles these kernels and caches them (not NUMBA_DISABLE_JIT, not a cache-less njit)."""
    from ._jit import HAVE_NUMBA

    if not HAVE_NUMBA:
        return False
    from numba.core.caching import NullCache
    from numba.core.dispatcher import Dispatcher

    d = _dispatcher(*GROUPS[0][0][:2])
    return isinstance(d, Dispatcher) and not isinstance(d._cache, NullCache)


def _cached(module: str, name: str, names: tuple[str, ...]) -> bool:
    """numba's own cache lookup without loading: the index holds this signature's key, fresh."""
    d = _dispatcher(module, name)
    cache = d._cache
    if not hasattr(cache, "_cache_file"):  # numba's NullCache: compiled without a cache
        return False
    key = cache._index_key(argtypes(names), d.targetctx.codegen())
    return key in cache._cache_file._load_index()


def cold_groups(quad: bool = False, sweep: bool = False) -> list[int]:
    """Indices (into `groups(quad, sweep)`) of the groups with a kernel missing from numba's cache."""
    return [i for i, group in enumerate(groups(quad, sweep)) if not all(_cached(*k) for k in group)]


def compile_group(i: int, quad: bool = False, sweep: bool = False) -> None:
    """Compile (or load) group i's kernels for their listed signatures, into numba's cache."""
    for module, name, names in groups(quad, sweep)[i]:
        _dispatcher(module, name).compile(argtypes(names))


def uses_quadrotor(spec_path) -> bool:
    """Whether a spec file names a quadrotor vehicle (read as TOML; False if it cannot be read:
    the spec's own loading reports any error)."""
    import tomllib

    try:
        with open(spec_path, "rb") as f:
            doc = tomllib.load(f)
    except (OSError, ValueError):  # (TOMLDecodeError and UnicodeDecodeError are ValueErrors)
        return False  # (not UTF-8, binary, NUL bytes: the loader names the file and the form)
    return any(isinstance(doc.get(side), dict) and doc[side].get("vehicle") == "quadrotor"
               for side in ("follower", "leader"))


def _claim(folder: str, i: int | str) -> bool:
    """Whether this process took group i (False if the other did, or the folder is gone)."""
    try:
        os.close(os.open(os.path.join(folder, f"group-{i}"), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except OSError:  # FileExistsError: claimed; FileNotFoundError: the run was cancelled
        return False
    return True


_LOG_ENV = "EBCA_JIT_WARM_LOG"  # a file: each process appends a JSON line per task and per numba compile


def _log(**row) -> None:
    """For bench/bench_first_use.py: who did what, when, at what thread CPU (nothing if unset)."""
    path = os.environ.get(_LOG_ENV)
    if path:
        import json

        with open(path, "a") as f:
            f.write(json.dumps({"pid": os.getpid(), **row}) + "\n")


def log_compiles() -> None:
    """With EBCA_JIT_WARM_LOG set, log every numba compile of this process (name, thread CPU s)."""
    if not os.environ.get(_LOG_ENV):
        return
    import time

    from numba.core import event

    stack: list[float] = []

    class Listener(event.Listener):
        def on_start(self, ev) -> None:
            stack.append(time.thread_time())

        def on_end(self, ev) -> None:
            fn = ev.data["dispatcher"].py_func
            _log(compile=f"{fn.__module__}.{fn.__qualname__}", cpu_s=time.thread_time() - stack.pop(),
                 nested=len(stack))

    event.register("numba:compile", Listener())


def _work(folder: str, todo: list, quad: bool, parent_alive=lambda: True, spec_path=None,
          sweep: bool = False) -> None:
    import time

    for i in todo:
        if not parent_alive():
            return
        if _claim(folder, i):
            t0, c0 = time.time(), time.thread_time()
            try:
                if i == TABLES:
                    warm_tables(spec_path)
                else:
                    compile_group(i, quad, sweep)
            except Exception:  # noqa: BLE001 - e.g. a kernel whose types changed, a bad spec: the
                pass  # run computes it lazily and reports any real error there
            _log(task=i, start=t0, end=time.time(), cpu_s=time.thread_time() - c0)


@dataclass
class Warm:
    """A running warm-up: the claims folder, the groups to compile and the child compiling too."""

    folder: str
    todo: list  # group indices, and TABLES
    quad: bool
    child: subprocess.Popen
    spec_path: str | None = None
    sweep: bool = False


def _writable(path: str) -> bool:
    """numba's own test of a cache folder (its locators write a temporary file there)."""
    try:
        tempfile.TemporaryFile(dir=path).close()
    except OSError:
        return False
    return True


def spare_cores() -> float:
    """Cores idle besides the one this process runs on: the CPUs it may use less the other tasks
    running now (/proc/loadavg's runnable count, which includes this process: the median of 5 reads
    2 ms apart), or less the 1-minute load average where that file is missing."""
    import time

    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        counts = []
        for _ in range(5):
            with open("/proc/loadavg") as f:
                counts.append(int(f.read().split()[3].split("/")[0]))
            time.sleep(0.002)
        others = sorted(counts)[2] - 1
    except (OSError, ValueError, IndexError):
        others = os.getloadavg()[0]
    return n - 1 - others


_STAMPS_KEPT = 32  # stamps of other sources (every edit of the model is a new key) beyond these go


def _stamp(quad: bool, sweep: bool):
    """A file in the disk cache folder (model/disk_cache.py) saying that every group of this kind was
    found in numba's cache for this source of the model, this Python and this NUMBA_CACHE_DIR; None
    without a disk cache. A hint only: it decides whether the child is spawned before numba's import
    (missing: a first use, likely cold) or after the exact check of numba's index (present)."""
    import hashlib

    from .disk_cache import cache_dir, code_digest

    folder = cache_dir()
    if folder is None:
        return None
    kind = f"{'quad' if quad else 'point'}{'+sweep' if sweep else ''}"
    parts = (code_digest(), sys.version, sys.executable, os.environ.get("NUMBA_CACHE_DIR", ""), kind)
    return folder / f"jit-warm-{hashlib.sha256(chr(0).join(parts).encode()).hexdigest()[:32]}.stamp"


def _mark_warm(quad: bool, sweep: bool) -> None:
    """Write this kind's stamp (and remove the oldest beyond _STAMPS_KEPT); errors are ignored."""
    try:
        path = _stamp(quad, sweep)
        if path is None or path.exists():
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        path.touch()
        old = sorted(path.parent.glob("jit-warm-*.stamp"), key=lambda f: f.stat().st_mtime)
        for f in old[: max(0, len(old) - _STAMPS_KEPT)]:
            f.unlink(missing_ok=True)
    except OSError:
        pass


def _probably_cold(quad: bool, sweep: bool) -> bool:
    """No stamp for this kind (and numba's JIT not disabled): spawn the child at once."""
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        return False
    try:
        path = _stamp(quad, sweep)
    except OSError:
        return False
    return path is not None and not path.exists()


def _spawn(order: str, quad: bool, sweep: bool, spec_arg: list[str]) -> Warm | None:
    """Start the child on a new claims folder with its work list `order` ("auto": its own check)."""
    folder = tempfile.mkdtemp(prefix="ebca-jit-warm-")
    try:
        env = dict(os.environ, EBCA_JIT_WARM="0", PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        child = subprocess.Popen(
            [sys.executable, "-m", f"{__package__}.jit_warm", folder, str(os.getpid()), __file__, order,
             ("quad" if quad else "point") + ("+sweep" if sweep else ""), *spec_arg],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    except BaseException as e:
        shutil.rmtree(folder, ignore_errors=True)
        if isinstance(e, Exception):
            return None
        raise
    return Warm(folder, [], quad, child, spec_arg[0] if spec_arg else None, sweep)


def start(quad: bool = False, only: list[int] | None = None, spare_only: bool = True,
          spec_path=None, sweep: bool = False) -> Warm | None:
    """Spawn the child if the cache is cold and (`spare_only`) a core is spare (else None, having
    cost a few ms of index reads); `quad` adds a quadrotor's kernels, `spec_path` (a quadrotor spec
    whose tables are not on disk: `tables_wanted`) adds TABLES, `only` restricts the warm-up to those
    groups (for tests), `sweep` adds SWEEP_GROUPS. EBCA_JIT_WARM=0: never; =always: even without a
    spare core. Measured (README, first use): with the other core busy, main and child share one core
    and the child's imports make a first `simulate` 1.5 s slower than serial. `check` passes
    spare_only=False and sweep=True: its child compiles while the obligations are discharged, and
    saves every sweep worker the compile (and no spec_path: its obligations compute the tables in
    the main process meanwhile). Without this kind's stamp (`_stamp`: a first use) the child is
    spawned before numba's import (~0.9 s of CPU on a cold cache, which both processes need) and
    checks the cache itself; the main process's exact check follows, and stops the child if nothing
    is cold (then writes the stamp)."""
    mode = os.environ.get("EBCA_JIT_WARM", "1")
    if mode == "0" or (spare_only and mode != "always" and spare_cores() < 1):
        return None
    try:
        tables = bool(only is None and quad and tables_wanted(spec_path))
    except Exception:  # noqa: BLE001 - an unreadable cache folder: no tables task
        tables = False
    spec_arg = [os.path.abspath(str(spec_path))] if tables else []
    warm = _spawn("auto", quad, sweep, spec_arg) if only is None and _probably_cold(quad, sweep) else None
    try:
        ok = _dispatchers_ok()
        todo: list = [i for i in cold_groups(quad, sweep) if only is None or i in only] if ok else []
        if ok and not todo and only is None:
            _mark_warm(quad, sweep)
        if not todo or not _writable(_dispatcher(*GROUPS[0][0][:2])._cache.cache_path):
            cancel(warm)
            return None
    except Exception:  # noqa: BLE001 - a warm-up that cannot start leaves the lazy compile to work
        cancel(warm)
        return None
    except BaseException:
        cancel(warm)
        raise
    if tables:
        todo.append(TABLES)  # the main process takes it last, the child early (child_order)
    if warm is None:
        warm = _spawn(",".join(map(str, child_order(todo, quad, sweep))), quad, sweep, spec_arg)
        if warm is None:
            return None
    warm.todo = todo
    return warm


def preload_outputs(warm: Warm | None, *, plots: bool) -> None:
    """On a cold cache, import what the run's outputs import later (matplotlib: ~1 s of CPU, and
    scipy.optimize) before compiling: the child then claims more kernels, so about half of this
    time comes off the first use. Nothing when warm (the imports stay where they were)."""
    if warm is None:
        return
    importlib.import_module("scipy.optimize")
    if plots:
        importlib.import_module(f"{__package__}.plots")
        if warm.quad:  # rotors.png, path3d.png (pyplot: ~0.2 s of CPU)
            importlib.import_module(f"{__package__}.plots_quadrotor")


def finish(warm: Warm | None) -> None:
    """Compile the groups the child has not claimed, then wait for the child (killed if it hangs)."""
    if warm is None:
        return
    try:
        _work(warm.folder, warm.todo, warm.quad, spec_path=warm.spec_path, sweep=warm.sweep)
        warm.child.wait(timeout=_CHILD_TIMEOUT_S)
        if not cold_groups(warm.quad, warm.sweep):
            _mark_warm(warm.quad, warm.sweep)
    except subprocess.TimeoutExpired:
        pass
    finally:
        cancel(warm)


def cancel(warm: Warm | None) -> None:
    """Stop the child (if still running) and remove the claims: for a command that fails early."""
    if warm is None:
        return
    try:
        if warm.child.poll() is None:
            warm.child.kill()
            warm.child.wait()
    finally:
        shutil.rmtree(warm.folder, ignore_errors=True)  # the child may have removed it already


_TERMINATED: list[int] = []  # the signal that stopped the child, if one did


def _die_with_parent() -> None:
    """Linux: SIGTERM when the parent dies, even in the middle of a compile; SIGTERM exits through
    the `finally` clauses (numba writes each cache file by a temporary file and a rename). (The
    signal comes when the thread that spawned the child ends: `start` is called from the CLI's
    main thread; anywhere else a child stopped early costs time only.)"""

    def stop(signum, frame):
        _TERMINATED.append(signum)
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, stop)
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass  # not Linux: the check between groups remains


def _child(argv: list[str]) -> int:
    folder, parent, expected_file, todo, kind, *spec = argv
    if os.path.realpath(expected_file) != os.path.realpath(__file__):
        return 3  # another copy of ebca on this interpreter's path: its cache would not be ours

    def parent_alive() -> bool:
        return os.getppid() == int(parent)

    quad, sweep = kind.startswith("quad"), kind.endswith("+sweep")
    try:
        if todo == "auto":  # spawned before the parent's check: this process checks the cache itself
            if not _dispatchers_ok() or not _writable(_dispatcher(*GROUPS[0][0][:2])._cache.cache_path):
                return 0
            order = child_order(cold_groups(quad, sweep) + ([TABLES] if spec else []), quad, sweep)
        else:
            order = [i if i == TABLES else int(i) for i in todo.split(",")]
        _work(folder, order, quad, parent_alive, spec[0] if spec else None, sweep)
    finally:
        # No one else will remove the claims once the parent is gone. After SIGTERM, getppid() may
        # still name the parent: a dying parent's last threads adopt its children for a moment.
        if _TERMINATED or not parent_alive():
            shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    _die_with_parent()
    if os.environ.get(_LOG_ENV):
        _log(child_started=__import__("time").time())
        log_compiles()
    sys.exit(_child(sys.argv[1:]))
