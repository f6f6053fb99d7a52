"""The `ebca` command line: check a spec's safety argument, simulate it, fly it over MAVLink.

Exit codes: 0 done (for `simulate`, also with a violation unless --fail-on-violation;
for `check`, everything holds), 1 a safety violation or a refuted obligation (or a
replay that differs), 2 bad input (nothing written), 141 stdout's reader closed the pipe.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["main", "resolve_spec_path"]


def shipped_scenarios() -> list[tuple[str, str]]:
    """(name, one-line description) of every scenario shipped in ebca/spec/scenarios."""
    import tomllib

    from ebca.spec import SCENARIOS

    out = []
    for f in sorted(SCENARIOS.glob("*.toml")):
        try:
            text = tomllib.loads(f.read_text(encoding="utf-8")).get("scenario", {}).get("description", "")
        except (OSError, tomllib.TOMLDecodeError):
            text = "(unreadable)"
        out.append((f.stem, _first_sentence(str(text))))
    return out


def _first_sentence(text: str) -> str:
    text = " ".join(text.split())
    return text.split(". ", 1)[0].rstrip(".") + "." if text else "(no description)"


def resolve_spec_path(arg: str) -> Path:
    """A path, or the name of a shipped scenario (e.g. ``paper-3``); an unknown name is an
    error that lists the shipped scenarios (and the closest one)."""
    p = Path(arg)
    if p.exists() or p.suffix == ".toml" or "/" in arg:
        return p
    from ebca.spec import SCENARIOS

    shipped = SCENARIOS / f"{arg}.toml"
    if shipped.exists():
        return shipped
    import difflib

    from ebca.model.spec import SpecError

    names = [n for n, _ in shipped_scenarios()]
    close = difflib.get_close_matches(arg, names, n=1)
    hint = f" (did you mean {close[0]}?)" if close else ""
    err = SpecError(arg, "(spec)", "a spec file or a shipped scenario", "neither")
    err.args = (f"{arg}: no such spec file or shipped scenario{hint}; shipped scenarios: "
                f"{', '.join(names)} (`ebca scenarios` describes them)",)
    raise err


# Output paths are checked before any work, and reported as the user gave them.

def _path_error(option: str, arg: str, problem: str) -> Exception:
    """A SpecError (exit 2) that reads `OPTION PATH: problem`."""
    from ebca.model.spec import SpecError

    err = SpecError(option, arg, "a usable output path", problem)
    err.args = (f"{option} {arg}: {problem}",)
    return err


def _nearest_existing(p: Path) -> Path:
    q = p
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def output_folder(arg: str, option: str = "--out") -> Path:
    """A folder to write a run into: an existing writable folder, or one that can be created."""
    import os

    p = Path(arg)
    if p.exists():
        if not p.is_dir():
            raise _path_error(option, arg, "is a file; expected a folder (existing or new)")
        if not os.access(p, os.W_OK | os.X_OK):
            raise _path_error(option, arg, "is a folder this user cannot write to")
        return p
    base = _nearest_existing(p.absolute().parent)
    if not base.is_dir():
        raise _path_error(option, arg, f"cannot be created: {base} is a file, not a folder")
    if not os.access(base, os.W_OK | os.X_OK):
        raise _path_error(option, arg, f"cannot be created: folder {base} is not writable")
    return p


def _same_path(a: Path, b: Path) -> bool:
    """Whether two paths name one file (also through links, or before either exists)."""
    try:
        if a.exists() and b.exists():
            return a.samefile(b)
        return a.resolve() == b.resolve()
    except OSError:
        return False


def output_file(arg: str, option: str, inputs: tuple[tuple[str, Path], ...] = ()) -> Path:
    """A file to write: not a folder, inside an existing writable folder, and none of the run's
    inputs (`check SPEC --json SPEC` overwrote the spec with the report); inputs are (what, path)."""
    import os

    p = Path(arg)
    if p.is_dir() or arg.endswith(("/", os.sep)):
        raise _path_error(option, arg, "is a folder; expected a file name")
    for what, q in inputs:
        if _same_path(p, Path(q)):
            raise _path_error(option, arg, f"is the {what} ({q}) of this run: ebca would overwrite it; "
                              "expected another file name")
    parent = p.absolute().parent
    if not parent.exists():
        raise _path_error(option, arg, f"folder {p.parent} does not exist (create it first)")
    if not parent.is_dir():
        raise _path_error(option, arg, f"{p.parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise _path_error(option, arg, "cannot be written by this user")
    return p


def _prepare_run_folder(arg: str) -> Path:
    """Check --out, then clear the files of an earlier run there and say which (on stderr,
    also with --quiet: deleting files is never silent)."""
    from ebca.model.outputs import clear_owned_files

    out = output_folder(arg)
    if out.is_dir():
        removed = clear_owned_files(out)
        if removed:
            print(f"ebca: {arg} held an earlier run: removed {', '.join(removed)} "
                  "(other files left as they were)", file=sys.stderr)
    return out


def _load(arg: str, method: str | None):
    from ebca.model.spec import load_spec

    spec = load_spec(resolve_spec_path(arg))
    return spec.with_method(method) if method else spec


def _count(n: int, noun: str) -> str:
    """'1 event', '2 events' (the tables read '1 events without data', 'on 1 workers')."""
    return f"{n} {noun}" + ("" if n == 1 else "s")


def _back_on_path(d: dict) -> str:
    """'never left' for a follower that kept its path, not 'back at 0.00 s'."""
    if d.get("left_path_s") is None and d["returned_to_path_s"] is not None:
        return "never left"
    if d["returned_to_path_s"] is None:
        return "never" + (f" (left at {d['left_path_s']:.2f} s)" if d.get("left_path_s") is not None
                          else "")
    return f"{d['returned_to_path_s']:.2f} s (left at {d['left_path_s']:.2f} s)"


def _print_summary(summary, elapsed_s: float, out_dir: Path | None,
                   extra_rows: list[tuple[str, str]] | None = None) -> None:
    from rich.console import Console
    from rich.table import Table

    d = summary.data
    table = Table(title=f"{d['scenario']} ({d['method']} method)", show_header=False)
    verdict = ("[green]collision-free[/]" if d["collision_free"]
               else f"[red]s(t) < s_bar from {d['first_violation_s']:.3f} s[/]")
    rows = [
        ("safety (eqn 1)", verdict),
        ("min separation", f"{d['min_separation_m']:.3f} m at {d['t_min_separation_s']:.3f} s "
                           f"(s_bar = {d['s_bar_m']} m)"),
        ("events e0 / e1 / e2", " / ".join(str(d["event_counts"][k]) for k in ("e0", "e1", "e2"))),
        ("e1 at", ", ".join(f"{t:.3f}" for t in d["e1_times_s"]) or "-"),
        ("e2 at", ", ".join(f"{t:.3f}" for t in d["e2_times_s"]) or "-"),
        ("messages sent / lost", f"{d['messages_sent']} / {d['messages_lost']} "
                                 f"{d['messages_by_kind']}"),
        ("safety argument", "[green]leader always inside the prediction set[/]"
         if d["leader_outside_set_m"] <= 1e-9 else
         f"[red]leader left the prediction set by {d['leader_outside_set_m']:.3f} m[/]"),
        ("channel vs tau_max", f"max delay {d['max_delay_s']:.3f} s; "
                               f"{d['deliveries_later_than_tau_max']} deliveries later than "
                               f"tau_max; {_count(d['events_without_data'], 'event')} without data"),
        ("back on path at", _back_on_path(d)),
        ("reached destination", "yes" if d["reached_destination"] else "no"),
        ("follower peak speed / accel", f"{d['follower_max_speed_mps']:.2f} m/s / "
                                        f"{d['follower_max_accel_mps2']:.2f} m/s^2"),
        ("wall time", f"{elapsed_s:.3f} s"),
    ]
    rows.extend(extra_rows or [])
    if out_dir is not None:
        rows.append(("outputs", str(out_dir)))
    for k, v in rows:
        table.add_row(k, v)
    Console().print(table)


def cmd_simulate(args: argparse.Namespace) -> int:
    from ebca.model import jit_warm

    warm = None
    try:
        # a cold numba cache: a child process compiles half of the kernels meanwhile
        path = resolve_spec_path(args.spec)  # (and a quadrotor's tables, when not on disk)
        warm = jit_warm.start(quad=jit_warm.uses_quadrotor(path), spec_path=path)
        from ebca.model.outputs import summarize, write_outputs
        from ebca.model.simulator import simulate

        spec = _load(args.spec, args.method)
        out = _prepare_run_folder(args.out) if args.out else None
        jit_warm.preload_outputs(warm, plots=out is not None and not args.no_plots)
    except BaseException:
        jit_warm.cancel(warm)
        raise
    jit_warm.finish(warm)
    t0 = time.perf_counter()
    run = simulate(spec)
    elapsed = time.perf_counter() - t0
    summary = write_outputs(run, out, plots=not args.no_plots) if out else summarize(run)
    if not args.quiet:
        _print_summary(summary, elapsed, out)
    if args.fail_on_violation and not summary["collision_free"]:
        return 1
    return 0


def cmd_automaton(args: argparse.Namespace) -> int:
    from ebca.model.outputs import atomic_write
    from ebca.model.protocol import build_network

    spec = _load(args.spec, args.method)
    dot = output_file(args.dot, "--dot", (("spec file", Path(spec.source)),)) if args.dot else None
    net = build_network(spec)
    print(net.describe())
    if dot is not None:
        path = dot
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, net.to_dot())
        print(f"wrote {path}")
    return 0


def format_margin(margin: float | None, unit: str) -> str:
    """A margin with its sign and a precision that suits its unit: mm, ms, mm/s; an exact
    zero reads 'tight', never '+0' or '-0'."""
    import math

    if margin is None:
        return ""
    head, _, rest = unit.partition(" ")
    rest = f" {rest}" if rest else ""
    if margin == 0.0:
        return f"0 {head}, tight{rest}"
    if not math.isfinite(margin):
        return f"{margin:+} {head}{rest}"
    scale, shown = (1e3, {"m": "mm", "s": "ms"}[head]) if head in ("m", "s") and abs(margin) < 1.0 \
        else (1.0, head)
    value = margin * scale
    text = f"{value:+.1f}" if scale > 1.0 else f"{value:+.3f}"
    if abs(value) < 0.05 * (1.0 if scale > 1.0 else 0.01):  # below the shown precision
        text = f"{value:+.2g}"
    return f"{text} {shown}{rest}"


def _certificate_rows(certs):
    for c in certs:
        margin = format_margin(c.margin, c.margin_unit)
        yield c.obligation, c.verdict, margin, f"{c.time_s * 1e3:.1f} ms", c.counterexample


def _sweep_refutation(result) -> str:
    """The sweep's part of a refutation: runs below s_bar and runs that failed otherwise (a plan
    contract, a crash) counted apart, so a contract failure does not read as a collision."""
    below = sum(1 for _, r in result.violations if r.first_violation_s is not None)
    failed = len(result.violations) - below
    parts = ([f"{below} of {result.runs} runs below s_bar"] if below else []) + (
        [f"{failed} of {result.runs} runs failed (plan contract or error)"] if failed else [])
    return "sweep: " + ", ".join(parts)


def _print_tracking_error(console, certs) -> None:
    """A quadrotor's eps in the threshold: the bound and the family's worst case, and which is used."""
    thr = next((c for c in certs if c.obligation == "threshold"), None)
    d = thr.details if thr is not None else {}
    if d.get("tracking_error_source") not in ("bound", "family"):
        return
    console.print(f"threshold eps = {d['tracking_error_m']:.4f} m ({d['tracking_error_source']} used): "
                  f"bound {d['tracking_error_bound_m']:.4f} m, escape-family worst case "
                  f"{d['tracking_error_family_m']:.4f} m; least sufficient e_bar "
                  f"{d['least_sufficient_e_bar_m']:.4f} m (with the family's: "
                  f"{d['least_sufficient_e_bar_family_m']:.4f} m); from unaccelerated flight: bound "
                  f"{d['tracking_error_bound_from_rest_m']:.4f} m, family "
                  f"{d['tracking_error_family_from_rest_m']:.4f} m, least sufficient e_bar "
                  f"{d['least_sufficient_e_bar_from_rest_m']:.4f} m",
                  highlight=False, soft_wrap=True)


def _jit_warm():
    from ebca.model import jit_warm

    return jit_warm


def _start_check_warm_up(args: argparse.Namespace):
    """On a cold numba cache, a child compiles the kernels while the obligations are discharged, so
    the local sweep workers do not each compile them all (none for --no-sweep or a remote cluster)."""
    if args.no_sweep or args.scheduler:
        return None
    return _jit_warm().start(quad=_jit_warm().uses_quadrotor(resolve_spec_path(args.spec)), spare_only=False,
                             sweep=True)


def cmd_check(args: argparse.Namespace) -> int:
    import json

    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from ebca.model.outputs import atomic_write, to_jsonable
    from ebca.model.protocol import build_network
    from ebca.proofs.exhaustive import Grid, adversaries, max_adversary_delay_s, save_counterexample, sweep
    from ebca.proofs.obligations import discharge_all, verdict_holds

    if args.spec is None:  # (a bare `ebca check` ran paper-3's whole sweep without a word of it)
        print("ebca check: no spec given: checking the shipped scenario paper-3", file=sys.stderr)
        args.spec = "paper-3"
    spec = _load(args.spec, args.method)
    _check_counts(args)
    overrides = _parse_overrides(args.set)
    box = _parse_box(args)  # bad --box input: exit 2 before any work
    # The budgeted grid before the outputs: a budget below the coarsest grid removes nothing.
    budgeted = None if args.grid or args.no_sweep else _budget_grid(args, spec, overrides)
    json_path = _check_outputs(args)
    console = Console()
    warm = _start_check_warm_up(args)
    try:
        net = build_network(spec, overrides)
        certs = discharge_all(spec, net)
        grid = Grid.quick() if args.grid == "quick" else Grid.full()
        n_runs = budgeted.runs if budgeted else len(adversaries(spec, grid))
    except BaseException:
        _jit_warm().cancel(warm)
        raise
    _jit_warm().finish(warm)  # the sweep's workers then load every kernel from numba's cache
    _note_previewing_leader(spec)  # a premise of ε_L and of every simulated deviation
    result = None
    if not args.no_sweep:
        if args.grid == "full":
            _warn_expected_time(spec, n_runs, args.workers, args.scheduler, overrides)
        with _sweep_progress(console, n_runs) as progress:
            result = sweep(spec, budgeted or grid, overrides=overrides, workers=args.workers,
                           progress=progress, scheduler=args.scheduler,
                           advs=budgeted.adversaries if budgeted else None, engine=args.engine)
    falsified = _falsify(args, spec, overrides, result)
    boxed = _decide_box(args, box, overrides)
    table = Table(title=f"ebca check: {spec.name} ({spec.method} method)")
    for col in ("obligation / property", "verdict", "margin", "time", "counterexample"):
        table.add_column(col)
    kinds = {c.obligation: c.kind for c in certs}
    for name, verdict, margin, t, cex in _certificate_rows(certs):
        colour = "green" if verdict == "proved" else "cyan" if verdict == "statistical" else \
            "yellow" if kinds[name] == "liveness" else "red"
        if kinds[name] == "liveness" and verdict != "proved":
            verdict = f"{verdict} (liveness only)"
        elif verdict == "statistical":
            verdict = "statistical (holds at the estimator's confidence)"
        elif verdict == "vacuous":
            verdict = "vacuous (premises unsatisfiable: not holding)"
        table.add_row(name, f"[{colour}]{verdict}[/]", margin, t,
                      "" if cex is None else ", ".join(f"{k}={v:.6g}" for k, v in cex.items()))
    cex_paths = []
    if result is not None:
        verdict = "holds" if result.holds else "refuted"
        colour = "green" if result.holds else "red"
        out_dir = Path(args.out)
        for i, (adv, res) in enumerate(result.violations[: args.keep]):
            cex_paths.append(save_counterexample(out_dir / f"counterexample-{i + 1}.json", spec, adv,
                                                 res, overrides))
        table.add_row(
            "exhaustive sweep: s(t) >= s_bar", f"[{colour}]{verdict}[/]",
            f"min s = {result.min_separation_m:.3f} m", f"{result.elapsed_s:.1f} s",
            f"{len(result.violations)} of {result.runs} runs violate"
            + (f"; first: {cex_paths[0]}" if cex_paths else ""))
    if falsified is not None:
        fpath = save_counterexample(Path(args.out) / "falsified-1.json", spec, falsified.best,
                                    falsified.best_run, overrides) if falsified.violated else None
        table.add_row("falsifier: min s - s_bar", "[red]refuted[/]" if falsified.violated
                      else "[green]none found[/]", f"{falsified.best_margin_m:.3f} m",
                      f"{falsified.evaluations} runs",
                      ", ".join(f"{k}={v}" for k, v in falsified.best.to_json().items() if k != "delays_s")
                      + (f"; {fpath}" if fpath else ""))
    console.print(table)
    if budgeted is not None and result is not None:
        _print_coverage(console, budgeted, result)
    elif result is not None:
        g = result.grid
        console.print(f"sweep grid: {g.describe(spec)}; delays {g.delays} "
                      f"values in [0, {max_adversary_delay_s(spec):.4g}] s; up to {g.max_losses} "
                      "lost data message(s) among the "
                      f"first {g.loss_window} (<= delta_max in a row) or one lost request; "
                      f"{result.runs} runs on "
                      f"{'the dask cluster' if result.workers < 0 else str(result.workers) + ' workers'}, "
                      f"{result.runs / max(result.elapsed_s, 1e-9):.1f} runs/s")
    if result is not None and result.tree is not None:
        _print_tree_engine(console, result)
    if result is not None:
        _print_violations(console, result, cex_paths)
    ok = verdict_holds(certs) and (result is None or result.holds) and \
        (falsified is None or not falsified.violated)
    if boxed is not None:
        _print_box(console, boxed)
        ok = ok and boxed.holds
    sep = next(c for c in certs if c.obligation == "separation")
    premises = [p for c in certs if c.kind in ("assumption", "safety", "timing")
                and c.obligation != "separation" for p in c.premises]
    if ok:
        console.print("[green]holds[/] (s(t) >= s_bar for every run the spec allows), under the premises:")
        for p in dict.fromkeys(premises):
            console.print(f"  - {escape(p)}")
        if result is None:
            console.print("  (obligations only: no adversarial sweep was run)")
    else:
        console.print("[red]refuted[/]: " + escape("; ".join(
            [f"{c.obligation}: " + "; ".join(c.details.get("broken") or c.details.get("failing_rules")
                                             or [c.claim]) for c in certs
             if not c.holds and c.kind != "liveness" and c.obligation != "separation"]
            + ([_sweep_refutation(result)] if result is not None and not result.holds else [])
            + ([f"falsifier: margin {falsified.best_margin_m:.3f} m"]
               if falsified is not None and falsified.violated else [])
            + ([f"box: {boxed.summary()}"] if boxed is not None and not boxed.holds else []))))
        failing_kinds = {c.kind for c in certs if not c.holds and c.kind != "liveness"
                         and c.obligation != "separation"}
        if failing_kinds == {"timing"} and sep.holds and (result is None or result.holds) and \
                (falsified is None or not falsified.violated) and (boxed is None or boxed.holds):
            console.print(f"  (timing only: the separation s(t) >= s_bar is {sep.verdict}; data may "
                          "arrive after their event, which the e2 escape covers - proofs/README.md 8)")
    _print_tracking_error(console, certs)
    for c in certs:
        if c.kind == "liveness" and not c.holds:
            margin = format_margin(c.margin, c.margin_unit)
            console.print(f"[yellow]liveness not guaranteed[/]: {c.obligation}: {escape(c.claim)} "
                          + (f"(margin {margin})" if margin else f"({c.verdict})")
                          + "; safety does not rest on it")
    if args.json:
        report = {"spec": spec.source, "method": spec.method, "overrides": overrides,
                  "holds": ok, "premises": premises if ok else None,
                  "separation": sep.verdict,
                  "liveness": {c.obligation: c.verdict for c in certs if c.kind == "liveness"},
                  "obligations": [c.to_json() for c in certs],
                  "sweep": None if result is None else {
                      "runs": result.runs, "violations": len(result.violations),
                      "min_separation_m": result.min_separation_m,
                      "elapsed_s": result.elapsed_s, "workers": result.workers,
                      "grid": budgeted.to_json() if budgeted else result.grid.__dict__,
                      "distinct_runs": result.runs, "counterexamples": [str(p) for p in cex_paths],
                      "engine": result.engine,
                      "tree": None if result.tree is None else result.tree.to_json()},
                  "falsifier": None if falsified is None else {
                      "lowest_margin_m": falsified.best_margin_m, "evaluations": falsified.evaluations,
                      "case": falsified.best.to_json(), "history_m": falsified.history}}
        if boxed is not None:
            report["box"] = boxed.to_json()
        atomic_write(json_path, json.dumps(to_jsonable(report), indent=2) + "\n")
    return 0 if ok else 1


def _budget_grid(args: argparse.Namespace, spec, overrides):
    """check's budgeted grid (issue 11 item 3): --budget RUNS, --budget-s SECONDS, or the default."""
    import os

    from ebca.proofs.coverage import DEFAULT_BUDGET_RUNS, budget_grid, time_per_run_s

    def timed(spec, overrides):
        print(f"ebca check: timing one plan run and one pursuit run of {spec.name} for --budget-s",
              file=sys.stderr, flush=True)
        return time_per_run_s(spec, overrides)

    if args.budget_s is not None:
        return budget_grid(spec, seconds=args.budget_s, workers=args.workers or os.cpu_count() or 1,
                           overrides=overrides, timer=timed)
    return budget_grid(spec, runs=DEFAULT_BUDGET_RUNS if args.budget is None else args.budget)


def _print_coverage(console, budgeted, result) -> None:
    """What the sweep covered: each dimension, its resolution, its points, and for a
    continuous one whether its corners are argued to be worst cases."""
    from rich.table import Table

    table = Table(title=f"sweep coverage ({budgeted.budget}): {result.runs} distinct runs, every "
                        "combination of the rows")
    for col in ("dimension", "resolution", "points", "corners worst case?", "cases part (tree)"):
        table.add_column(col, overflow="fold")
    for d in budgeted.dimensions:
        table.add_row(d.name, d.resolution, str(d.count),
                      "(discrete: enumerated)" if d.corner_argument is None else d.corner_argument,
                      d.forks_at)
    console.print(table)
    dup = "; ".join(f"{n} removed: {why}" for why, n in budgeted.deduplicated.items())
    console.print(f"{budgeted.generated} combinations, {result.runs} distinct runs"
                  + (f" ({dup})" if dup else "") + " on "
                  + ("the dask cluster" if result.workers < 0 else _count(result.workers, "worker"))
                  + f", {result.runs / max(result.elapsed_s, 1e-9):.3g} runs/s", highlight=False)
def _print_tree_engine(console, result) -> None:
    """What the tree engine shared (proofs/tree.py): the cases, the runs they turned out to be."""
    t = result.tree
    console.print(f"tree engine: {t.cases} cases as {t.leaves} distinct runs ({t.forks_leader} leader and "
                  f"{t.forks_channel} channel forks, {t.nodes} segments, {t.tasks} tasks); "
                  f"{100 * t.saved_share:.0f} % of the "
                  f"simulated time shared instead of run again (sharing factor {t.sharing_factor:.2f}: "
                  f"{t.lone_s:.0f} s of lone runs as {t.simulated_s:.0f} s simulated; at most "
                  f"{t.sharing_bound:.2f} for these cases: each distinct run still simulates its own "
                  f"{t.leaf_tail_s / max(t.leaves, 1):.1f} s from its last fork on average)", highlight=False)


DEFAULT_BOX_DEPTH = 4


def _parse_box(args: argparse.Namespace):
    """--box NAME=LO:HI items (proofs/boxes.py), checked before any work."""
    if not getattr(args, "box", None):
        return None
    from ebca.model.spec import SpecError
    from ebca.proofs.boxes import parse_box

    if args.box_depth is None:
        args.box_depth = DEFAULT_BOX_DEPTH
    if not 0 <= args.box_depth <= 12:
        raise SpecError("--box-depth", "N", "an integer in [0, 12]", str(args.box_depth))
    return parse_box(args.box)


def _decide_box(args: argparse.Namespace, box, overrides):
    if box is None:
        return None
    from ebca.proofs.boxes import decide_box

    return decide_box(resolve_spec_path(args.spec), box, method=args.method, overrides=overrides,
                      max_depth=args.box_depth)


def _print_box(console, boxed) -> None:
    """The box verdict: decided (corner-complete) or sampled, and every failing sub-box."""
    colour = "green" if boxed.holds else "red"
    console.print(f"[{colour}]box[/]: {boxed.summary()}", highlight=False, soft_wrap=True)
    for v in getattr(boxed, "symbolic", []):  # decided by z3 over the box (proofs/box_z3.py)
        engine = "z3 " if v.method.startswith("z3") else ""  # (geofence: a closed form)
        console.print(f"  {engine}{v.describe()}", highlight=False, soft_wrap=True, markup=False)
        for note in v.notes:
            console.print(f"      ({note})", highlight=False, soft_wrap=True, markup=False)
    for name, why in sorted(getattr(boxed, "sampled_only", {}).items()):
        console.print(f"  sampled {name}: no symbolic form here ({why})", highlight=False, soft_wrap=True,
                      markup=False)
    if getattr(boxed, "sub_boxes", None):
        console.print("  at corners (assumptions, and the obligations with no z3 form over the box):",
                      highlight=False, soft_wrap=True, markup=False)
    for b in boxed.sub_boxes:
        console.print(f"  {b.describe()}", highlight=False, soft_wrap=True, markup=False)
    if hasattr(boxed, "separation"):
        console.print(f"  separation over the box: {boxed.separation()}", highlight=False, soft_wrap=True,
                      markup=False)


def _falsify(args: argparse.Namespace, spec, overrides, result):
    """The falsifier after the grid (issue 11 item 4), centred on the grid's first violation."""
    if not getattr(args, "falsify", 0):
        return None
    from ebca.proofs.falsify import SearchSettings, falsify

    start = result.violations[0][0] if result is not None and result.violations else None
    import os

    return falsify(spec, SearchSettings(iterations=args.falsify), start=start, overrides=overrides,
                   workers=args.workers or os.cpu_count() or 1)


def _check_outputs(args: argparse.Namespace) -> Path | None:
    """check's --json and --out, checked before the work; old counterexample files of the
    --out folder are removed (and named) so none of an earlier check is taken for this one's."""
    json_path = output_file(args.json, "--json", (("spec file", resolve_spec_path(args.spec)),)) \
        if args.json else None
    if not args.no_sweep:
        out = output_folder(args.out)
        if json_path is not None and _same_path(json_path, out):  # (the report would be a folder's name)
            raise _path_error("--json", args.json, f"is the --out folder {args.out}; expected a file name "
                              "beside or inside it")
        old = sorted([*out.glob("counterexample-*.json"), *out.glob("falsified-*.json")]) \
            if out.is_dir() else []
        for f in old:
            f.unlink()
        if old:
            print(f"ebca: removed {len(old)} counterexample file(s) of an earlier check from {args.out}",
                  file=sys.stderr)
    return json_path


class _sweep_progress:
    """A progress bar on a terminal; otherwise a line to stderr at every ~10 % of the runs and
    at least every HEARTBEAT_S seconds (also while no result comes in: a long tree group or a
    pursuit), so a log or a CI job shows that the sweep is alive, with an ETA from the
    estimated share of the work done (the sweep's cost model, proofs/tree.py PURSUIT_COST)."""

    HEARTBEAT_S = 10.0

    def __init__(self, console, n_runs: int) -> None:
        self.console, self.n_runs = console, n_runs
        self.step = max(1, n_runs // 10)
        self.bar = None
        self.t0 = time.perf_counter()
        self.done, self.share, self.next_step = 0, 0.0, self.step
        self.last_line = self.t0
        self.stop = None
        self.lock = None
        self.first = None  # (time, share) of the first result

    def __enter__(self):
        if self.console.is_terminal:
            from rich.progress import Progress

            self.bar = Progress(console=self.console, transient=True)
            self.bar.__enter__()
            task = self.bar.add_task(f"adversarial sweep ({self.n_runs} runs)", total=self.n_runs)
            return lambda done, total, share=None: self.bar.update(task, completed=done)
        import threading

        print(f"ebca check: adversarial sweep of {self.n_runs} runs started", file=sys.stderr, flush=True)
        self.lock, self.stop = threading.Lock(), threading.Event()
        threading.Thread(target=self._heartbeat, name="ebca-check-progress", daemon=True).start()
        return self._line

    def _eta(self) -> str:
        elapsed = time.perf_counter() - self.t0
        if self.done >= self.n_runs:
            return ""
        if self.share <= 0.0:
            return ", ETA unknown until the first results"
        left = elapsed * (1.0 - self.share) / self.share
        t1, s1 = self.first
        if self.share > s1 + 1e-9:  # the rate since the first result: the workers' start-up is not work
            left = (time.perf_counter() - t1) * (1.0 - self.share) / (self.share - s1)
        left_text = f"{left:.0f} s" if left < 120 else f"{left / 60:.1f} min"
        return f", {100 * self.share:.0f} % of the estimated work, ETA ~{left_text}"

    def _print(self) -> None:
        self.last_line = time.perf_counter()
        print(f"ebca check: {self.done}/{self.n_runs} runs ({self.last_line - self.t0:.1f} s{self._eta()})",
              file=sys.stderr, flush=True)

    def _line(self, done: int, total: int, share: float | None = None) -> None:
        with self.lock:
            self.n_runs = total
            self.done = done
            self.share = done / max(total, 1) if share is None else share
            if self.first is None:
                self.first = (time.perf_counter(), self.share)
            if done >= self.next_step or done == total:
                while self.next_step <= done:
                    self.next_step += self.step
                self._print()

    def _heartbeat(self) -> None:
        while not self.stop.wait(min(1.0, self.HEARTBEAT_S / 4)):
            with self.lock:
                if time.perf_counter() - self.last_line >= self.HEARTBEAT_S and self.done < self.n_runs:
                    self._print()

    def __exit__(self, *exc) -> None:
        if self.stop is not None:
            self.stop.set()
        if self.bar is not None:
            self.bar.__exit__(*exc)


def _note_previewing_leader(spec) -> None:
    """A quadrotor leader with the centred reference previews 1.5 T of its own motion, and so do
    the sweep's deviating and pursuing leaders: a premise a leader deciding online cannot meet
    (spec/README.md; red team VIII found the holds rest on it unannounced)."""
    quad = spec.leader_quadrotor if spec.leader_vehicle == "quadrotor" else None
    if quad is not None and quad.reference_smoothing == "centred":
        print("ebca check: note: the leader is a quadrotor with [leader.quadrotor] reference = \"centred\": "
              "ε_L and the sweep's deviating and pursuing leaders preview 1.5 T of their own motion; a "
              "leader that decides online (a pursuer, a pilot) must say reference = \"causal\"",
              file=sys.stderr)


def _warn_expected_time(spec, n_runs: int, workers: int | None, scheduler: str | None,
                        overrides: dict[str, float]) -> None:
    """Time one run of the grid (the leader on its plan) and extrapolate to the sweep."""
    import math
    import os

    from ebca.proofs.exhaustive import Adversary, Grid, adversaries, run_one

    n_quick = len(adversaries(spec, Grid.quick()))
    t0 = time.perf_counter()
    run_one((0, spec, Adversary("none", math.inf), dict(overrides)))
    one_s = time.perf_counter() - t0
    if scheduler is not None:
        where = f"on the dask cluster (about {n_runs * one_s:.0f} s of compute)"
    else:
        w = workers or os.cpu_count() or 1
        where = f"about {n_runs * one_s / w / 60:.1f} min on {w} worker(s)"
    print(f"ebca check: warning: --grid full runs {n_runs} simulations at ~{one_s:.2f} s each: "
          f"expect {where} (--grid quick: {n_quick} runs)", file=sys.stderr, flush=True)


def _print_violations(console, result, cex_paths: list[Path]) -> None:
    """Each violating run: when s(t) < s_bar began, what the adversary did, and a replay
    command that can be copied as it is."""
    import shlex

    for i, (adv, res) in enumerate(result.violations):
        when = (f"s(t) < s_bar from t = {res.first_violation_s:.3f} s (min s = {res.min_separation_m:.3f} m)"
                if res.error is None else f"the run failed: {res.error}")
        console.print(f"violation {i + 1}: {when}; {describe_adversary(adv)}", highlight=False,
                      soft_wrap=True, markup=False)
        if i < len(cex_paths):
            p = str(cex_paths[i])
            console.print(f"  replay: ebca replay {shlex.quote(p)} --out "
                          f"{shlex.quote(str(Path(p).with_suffix('')) + '-replay')}",
                          highlight=False, soft_wrap=True, markup=False)
        else:
            console.print(f"  (not saved: only the first {len(cex_paths)} are; raise --keep)",
                          highlight=False, soft_wrap=True, markup=False)
        if i >= 9 and len(result.violations) > 10:
            console.print(f"... and {len(result.violations) - 10} more violating runs", highlight=False)
            break


_SCHEDULER_SCHEMES = ("tcp", "tls", "ucx", "ws", "wss")


def _check_scheduler_address(address: str) -> None:
    """A dask scheduler address, [SCHEME://]HOST:PORT, before any work: `--scheduler bogus` ended in
    dask's ValueError traceback (exit 1) after the obligations had been discharged."""
    import re

    from ebca.model.spec import SpecError

    m = re.fullmatch(r"(?:([a-z]+)://)?(\[[0-9A-Fa-f:.]+\]|[^:/\s\[\]]+):(\d+)", address.strip())
    if m is None or (m.group(1) or "tcp") not in _SCHEDULER_SCHEMES or not 1 <= int(m.group(3)) <= 65535:
        raise SpecError("--scheduler", "ADDRESS", f"[SCHEME://]HOST:PORT with SCHEME one of "
                        f"{', '.join(_SCHEDULER_SCHEMES)} and a port in 1..65535 (e.g. tcp://host:8786)",
                        address)


def _check_counts(args: argparse.Namespace) -> None:
    """check's integer options, before any work: a negative --keep would save all but the
    last counterexamples, --workers <= 0 crashed the process pool, --falsify < 0 the search."""
    from ebca.model.spec import SpecError

    for option, value, least, what in (("--workers", args.workers, 1, "a number of processes >= 1"),
                                       ("--keep", args.keep, 0, "a number of counterexamples >= 0"),
                                       ("--falsify", args.falsify, 0, "a number of iterations >= 0")):
        if value is not None and value < least:
            raise SpecError(option, option.lstrip("-").upper(), what, value)
    if args.scheduler is not None:
        _check_scheduler_address(args.scheduler)
    if args.box_depth is not None and not args.box:  # (ignored without a word: a full check ran instead)
        raise SpecError("--box-depth", "N", "--box-depth only with --box NAME=LO:HI", args.box_depth)
    if args.no_sweep:  # a sweep option beside --no-sweep did nothing, silently (a new user's trial)
        given = [o for o, v in (("--falsify", args.falsify), ("--budget", args.budget),
                                ("--budget-s", args.budget_s), ("--grid", args.grid),
                                ("--engine", args.engine), ("--scheduler", args.scheduler)) if v]
        if given:
            raise SpecError("--no-sweep", given[0], "no sweep option with --no-sweep (they need the sweep: "
                            "drop --no-sweep, or drop " + ", ".join(given) + ")", getattr(
                                args, given[0].lstrip("-").replace("-", "_")))


def _parse_overrides(items: list[str] | None) -> dict[str, float]:
    """--set NAME=NUMBER items, each name a known method parameter (with the closest one named
    for a typo), none given twice with two values; checked here, before check touches --out (a
    misspelt name was refused only when the network was built, after the old counterexample
    files of --out had been removed)."""
    import difflib
    import math

    from ebca.model.protocol import METHOD_KNOBS
    from ebca.model.spec import SpecError

    out: dict[str, float] = {}
    for item in items or []:
        key, eq, value = item.partition("=")
        key = key.strip()
        if not key or not eq:
            raise SpecError("--set", key or item, "NAME=NUMBER", item)
        if key not in METHOD_KNOBS:
            close = difflib.get_close_matches(key, METHOD_KNOBS, n=1)
            raise SpecError("--set", key, ("a known method parameter" + (f" (did you mean {close[0]}?)"
                                                                        if close else "")
                                           + f"; known: {', '.join(METHOD_KNOBS)}; the spec's own numbers "
                                           "are changed in the spec"), key)
        try:
            number = float(value)
        except ValueError:
            raise SpecError("--set", key, "NAME=NUMBER", item) from None
        if not math.isfinite(number):  # (nan / inf crashed the automaton's exact factors)
            raise SpecError("--set", key, "NAME=NUMBER with a finite number", item)
        if key in out and out[key] != number:  # (the last one silently won)
            raise SpecError("--set", key, "each parameter set once", f"{key}={out[key]:g} and {item}")
        out[key] = number
    return out


def cmd_replay(args: argparse.Namespace) -> int:
    from ebca.model.outputs import write_outputs
    from ebca.model.spec import SpecError
    from ebca.proofs.exhaustive import load_counterexample, replay_simulator

    spec, adv, fates, overrides, doc = _checked_counterexample(args.file, load_counterexample)
    try:
        simulator = replay_simulator(spec, adv, fates, overrides)  # (unknown overrides: exit 2 here)
    except SpecError as exc:  # (named as the file's field, not as a --set the user never typed)
        if exc.source != "--set":
            raise
        raise SpecError(args.file, f"method_overrides.{exc.key}", exc.expected, exc.found) from None
    out = _prepare_run_folder(args.out)  # (after the file is known good: nothing cleared for a bad one)
    t0 = time.perf_counter()
    run = simulator.run()
    elapsed = time.perf_counter() - t0
    origin = counterexample_origin(spec, adv, overrides)
    summary = write_outputs(run, out, plots=not args.no_plots, title_note=f"COUNTEREXAMPLE of {origin}")
    _print_summary(summary, elapsed, out, [("counterexample of", origin)])
    recorded, now = doc.get("first_violation_s"), summary["first_violation_s"]
    same = (recorded is None and now is None) or (
        recorded is not None and now is not None and abs(recorded - now) <= 1e-9)
    print(f"recorded first violation {recorded}, replayed {now}: "
          + ("identical" if same else "DIFFERENT"))
    found = run.world.contract_findings  # the plan contract (proofs/call_contracts.py), as the sweep ran it
    for line in found[:5]:
        print(f"plan contract violated: {line}")
    recorded_contract = str(doc.get("error") or "").startswith("plan contract")
    if recorded_contract != bool(found):
        print(f"recorded plan contract {'violation' if recorded_contract else 'none'}, replayed "
              f"{'a violation' if found else 'none'}: DIFFERENT")
        return 1
    return 0 if same else 1


def _checked_counterexample(arg: str, load):
    """A counterexample file as load_counterexample reads it, then its hand-editable numbers
    checked (a replay of a NaN delay, an unknown leader kind or a negative message number ran
    without a word, a non-numeric t_dev_s ended in a traceback after clearing --out). An error in
    the embedded spec names this file and its spec_toml field (the spec's own path may not exist)."""
    import math

    from ebca.model.leader_smooth import SWEEP_MANOEUVRES
    from ebca.model.spec import SpecError

    _check_counterexample_fields(arg)
    try:
        spec, adv, fates, overrides, doc = load(Path(arg))
    except SpecError as exc:
        if exc.key == "format":  # (a file of another version: say so, and what to do)
            raise SpecError(arg, "format", f"{exc.expected}, the only counterexample format this ebca "
                            "replays (a file of another ebca version: run the check that wrote it again "
                            "with this one)", exc.found) from None
        if exc.source == str(Path(arg)):
            raise
        raise SpecError(arg, f"spec_toml (the embedded spec of {exc.source}) {exc.key}", exc.expected,
                        exc.found) from None

    def bad(key: str, expected: str, found) -> SpecError:
        return SpecError(arg, key, expected, found)

    def number(x) -> bool:
        return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)

    kinds = ("none", "spec", "switch", "pursuit", "smooth")
    if adv.deviation not in kinds:
        raise bad("adversary.deviation", "one of " + ", ".join(kinds), adv.deviation)
    if not (isinstance(adv.t_dev_s, int | float) and not isinstance(adv.t_dev_s, bool)
            and (adv.t_dev_s == math.inf or number(adv.t_dev_s)) and adv.t_dev_s >= 0):
        raise bad("adversary.t_dev_s", "a time >= 0 s or null (never)", adv.t_dev_s)
    if not number(adv.heading_deg):
        raise bad("adversary.heading_deg", "a finite number (deg)", adv.heading_deg)
    for key, x in [("adversary.delay_s", adv.delay_s)] + [
            (f"adversary.delays_s[{i}]", x) for i, x in enumerate(adv.delays_s)]:
        if not number(x) or x < 0:
            raise bad(key, "a delay >= 0 s", x)
    for field in ("lost_data", "lost_requests"):
        for i, n in enumerate(getattr(adv, field)):
            if not isinstance(n, int) or isinstance(n, bool) or n < 1:
                raise bad(f"adversary.{field}[{i}]", "a message number >= 1 (1: the first)", n)
    if adv.speed_mps is not None and (not number(adv.speed_mps) or adv.speed_mps <= 0):
        raise bad("adversary.speed_mps", "a speed > 0 m/s or no key (v_L,max)", adv.speed_mps)
    if adv.deviation == "smooth" and adv.manoeuvre not in SWEEP_MANOEUVRES:
        raise bad("adversary.manoeuvre", "one of " + ", ".join(SWEEP_MANOEUVRES), adv.manoeuvre)
    for i, f in enumerate(fates):  # (a lost message's delay is never used: any number >= 0)
        if not (number(f.delay_s) or (not f.delivered and f.delay_s == math.inf)) or f.delay_s < 0:
            raise bad(f"fates[{i}][1]", "a delay >= 0 s (finite for a delivered message)", f.delay_s)
    recorded = doc.get("first_violation_s")
    if recorded is not None and not number(recorded):
        raise bad("first_violation_s", "a time (s) or null (no violation)", recorded)
    return spec, adv, fates, overrides, doc


# what `ebca check` writes at the top of a counterexample file, and the adversary's keys it always
# writes (Adversary.to_json; the others are Adversary's optional fields)
_CEX_FIELDS = ("format", "spec_source", "spec_toml", "method", "method_overrides", "adversary", "fates",
               "first_violation_s", "min_separation_m", "error")
_ADV_REQUIRED = ("deviation", "t_dev_s", "heading_deg", "delay_s", "lost_data", "lost_requests")


def _check_counterexample_fields(arg: str) -> None:
    """A counterexample file's shape, field by field, before it is read as one: an adversary key
    this version does not know (a file of another version, or a typo) was ignored and the run
    replayed without it; a missing key, a fate that is not [delivered, delay_s] or a bad `method`
    were named only as the whole table (or as the embedded spec's scenario.method). Files that do
    not parse, or are not of the format, are left to load_counterexample (which names them)."""
    import dataclasses
    import json

    from ebca.model.spec import SpecError
    from ebca.proofs.exhaustive import Adversary

    try:
        doc = json.loads(Path(arg).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return
    if not isinstance(doc, dict) or doc.get("format") != "ebca-counterexample/1":
        return
    extra = [k for k in doc if k not in _CEX_FIELDS]
    if extra:  # (no effect on the run: said, not refused)
        print(f"ebca: {arg}: ignored field(s) {', '.join(map(repr, extra))}: not written by this ebca "
              f"(it writes {', '.join(_CEX_FIELDS)})", file=sys.stderr)
    if doc.get("method") not in ("earlier", "proposed"):
        raise SpecError(arg, "method", "'earlier' or 'proposed' (the method the check ran)",
                        doc.get("method", "no such key"))
    if "method_overrides" in doc and not isinstance(doc["method_overrides"], dict):
        raise SpecError(arg, "method_overrides", "a table NAME = NUMBER ({} for none)",
                        doc["method_overrides"])
    adv = doc.get("adversary")
    if not isinstance(adv, dict):
        raise SpecError(arg, "adversary", "a table of the adversary's fields (" + ", ".join(_ADV_REQUIRED)
                        + ")", "no such key" if adv is None else adv)
    known = [f.name for f in dataclasses.fields(Adversary)]
    for key in adv:
        if key not in known:
            raise SpecError(arg, f"adversary.{key}", "only the adversary fields this ebca replays ("
                            + ", ".join(known) + "; a file of another version or a typo)", key)
    for key in _ADV_REQUIRED:
        if key not in adv:
            raise SpecError(arg, f"adversary.{key}", "the key (as `ebca check` writes it)", "no such key")
    for key in ("lost_data", "lost_requests", "delays_s"):
        if key in adv and not isinstance(adv[key], list):
            raise SpecError(arg, f"adversary.{key}", "a list (of message numbers or delays)", adv[key])
    fates = doc.get("fates")
    if not isinstance(fates, list):
        raise SpecError(arg, "fates", "a list of [delivered, delay_s] per message sent",
                        "no such key" if fates is None else fates)
    for i, f in enumerate(fates):
        if not (isinstance(f, list) and len(f) == 2 and isinstance(f[0], bool)
                and isinstance(f[1], int | float) and not isinstance(f[1], bool)):
            raise SpecError(arg, f"fates[{i}]", "[delivered (true or false), delay_s (a number)]", f)


def describe_adversary(adv) -> str:
    """An adversary of the sweep in words: leader, delays, losses."""
    if adv.deviation == "switch":
        speed = "v_L,max" if getattr(adv, "speed_mps", None) is None else f"{adv.speed_mps:g} m/s"
        leader = f"leader switches at {adv.t_dev_s:g} s to heading {adv.heading_deg:g} deg at {speed}"
    elif adv.deviation == "pursuit":
        leader = f"leader pursues from {adv.t_dev_s:g} s at v_L,max"
    else:
        leader = "leader keeps its plan"
    parts = [leader, f"every delay {adv.delay_s:.4g} s"]
    if getattr(adv, "delays_s", ()):  # the falsifier's per-message delays
        parts[1] = (f"delays of messages 1-{len(adv.delays_s)}: "
                    + ", ".join(f"{x:.4g}" for x in adv.delays_s) + f" s, later {adv.delay_s:.4g} s")
    if adv.lost_data:
        parts.append("leader data no. " + ", ".join(map(str, adv.lost_data)) + " lost")
    if adv.lost_requests:
        parts.append("request no. " + ", ".join(map(str, adv.lost_requests)) + " lost")
    if not adv.lost_data and not adv.lost_requests:
        parts.append("no loss")
    return "; ".join(parts)


def counterexample_origin(spec, adv, overrides: dict[str, float]) -> str:
    """Which check found a counterexample: the command, then the adversary."""
    import shlex

    from ebca.spec import SCENARIOS

    src = Path(spec.source)
    name = src.stem if src.parent.resolve() == SCENARIOS and src.exists() else shlex.quote(spec.source)
    sets = "".join(f" --set {k}={v:g}" for k, v in overrides.items())
    return f"ebca check {name} --method {spec.method}{sets} ({describe_adversary(adv)})"


def cmd_scenarios(args: argparse.Namespace) -> int:
    rows = shipped_scenarios()
    width = max(len(n) for n, _ in rows)
    for name, text in rows:
        print(f"{name:<{width}}  {text}")
    return 0


def _plot_file(arg: str, inputs: tuple[tuple[str, Path], ...]) -> Path:
    """estimate's --plot: a writable file whose suffix names an image format matplotlib writes
    (`--plot x.csv` was a traceback after the --out CSV was written)."""
    from matplotlib.backend_bases import FigureCanvasBase

    p = output_file(arg, "--plot", inputs)
    kinds = sorted(FigureCanvasBase.get_supported_filetypes())
    if p.suffix.lower().lstrip(".") not in kinds:
        raise _path_error("--plot", arg, f"expected an image file name ending in one of "
                          f"{', '.join('.' + k for k in kinds)} (e.g. tau.png), found suffix "
                          f"{p.suffix or '(none)'!r}")
    return p


def cmd_estimate(args: argparse.Namespace) -> int:
    from ebca.model.estimate_offline import estimate_file
    from ebca.model.outputs import atomic_write
    from ebca.model.spec import SpecError

    # Without --spec nothing about the radio is assumed: the estimator learns it all.
    radio, tau_c, bits, vrel = None, 0.0, {"request": 64, "data": 2400, "ack": 64, "nack": 64}, None
    confidence = args.confidence
    if args.spec:
        spec = _load(args.spec, None)
        net = spec.network
        radio = net.radio
        tau_c, bits = net.tau_c_s, dict(net.bits)
        vrel = spec.leader_v_max_mps + spec.follower_v_max_mps
        if confidence is None and net.estimator is not None:
            confidence = net.estimator.confidence
    confidence = 0.999 if confidence is None else confidence
    if not 0.5 < confidence < 1.0:
        raise SpecError("--confidence", "confidence", "a number in (0.5, 1)", confidence)
    inputs = (("measurement file", Path(args.csv)),)
    if args.spec:
        inputs += (("spec file", Path(spec.source)),)
    out = output_file(args.out, "--out", inputs)
    plot = _plot_file(args.plot, inputs + (("--out file", out),)) if args.plot else None
    res = estimate_file(Path(args.csv), radio, tau_c, bits, vrel, confidence)
    atomic_write(out, res.text)
    c = res.counts
    print(f"{c['rows']} rows ({c['delivered']} delivered, {c['lost']} lost), {c['used']} used, "
          f"{c['rejected']} rejected; confidence {confidence}; delay model: {c['delay_model']}; wrote {out}")
    if args.spec and radio is None:  # (the help reads "spec whose [network.radio] describes the channel")
        print(f"  --spec {args.spec} has no [network.radio]: no radio prior, the channel is learnt from the "
              f"data alone; its tau_c_s = {tau_c:g} s, data message = {bits['data']} bits and v_L,max + "
              f"v_F,max = {vrel:g} m/s are used")
    for reason, n in {**c["rejected_by"], **c["notes"]}.items():
        if reason.startswith("WARNING "):  # an assumption the result rests on (e.g. where the GCS is)
            print(f"  warning ({n} rows): {reason[len('WARNING '):]}")
        else:
            print(f"  {n} {reason}")
    if c["tau_coverage"] is not None:
        print(f"  coverage of tau_max over measured one-way delays: {c['tau_coverage']:.4f}")
    if c["delta_coverage"] is not None:
        print(f"  coverage of delta_max over loss runs: {c['delta_coverage']:.4f}")
    if c["tau_inf_rows"]:
        print(f"  {c['tau_inf_rows']} rows with no finite tau_max (column bound_note: an outage predicted "
              "at the look-ahead distance, or too few delays yet without a radio prior)")
    if plot is not None:
        from ebca.model.estimate_plot import estimate_plot

        estimate_plot(res, plot)
        print(f"  plot: {args.plot}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ebca", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("simulate", help="simulate a spec and write trace, events, summary, plots")
    p.add_argument("spec", nargs="?", default="paper-3",
                   help="spec file or shipped scenario name (default: paper-3)")
    p.add_argument("--out", help="output directory (nothing is written without it)")
    p.add_argument("--method", choices=("earlier", "proposed"), help="override scenario.method")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no terminal summary")
    p.add_argument("--fail-on-violation", action="store_true",
                   help="exit 1 when s(t) < s_bar at any time")
    p.set_defaults(func=cmd_simulate)
    p = sub.add_parser("automaton", help="print the automaton network; optionally write DOT")
    p.add_argument("spec", nargs="?", default="paper-3",
                   help="spec file or shipped scenario name (default: paper-3)")
    p.add_argument("--method", choices=("earlier", "proposed"))
    p.add_argument("--dot", help="write Graphviz DOT to this file")
    p.set_defaults(func=cmd_automaton)
    p = sub.add_parser("check", help="discharge the proof obligations and run the adversarial sweep")
    p.add_argument("spec", nargs="?", default=None,
                   help="spec file or shipped scenario name (default: paper-3; its default sweep of 648 "
                        "runs takes ~110 s on 2 cores)")
    p.add_argument("--method", choices=("earlier", "proposed"))
    size = p.add_mutually_exclusive_group()
    size.add_argument("--grid", choices=("quick", "full"), default=None,
                      help="a fixed sample grid instead of the budgeted one (quick: ~100 runs; full: ~1,000)")
    size.add_argument("--budget", type=int, metavar="RUNS",
                      help="the finest budgeted grid of at most RUNS distinct runs (default: 650)")
    size.add_argument("--budget-s", type=float, metavar="SECONDS",
                      help="the finest budgeted grid expected to take at most SECONDS (timed on this spec)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--no-sweep", action="store_true", help="obligations only")
    p.add_argument("--engine", choices=("plain", "tree"), default=None,
                   help="the sweep's engine: every case alone (plain) or the cases' common prefixes run "
                        "once (tree, proofs/tree.py); the same results (default: proofs.exhaustive."
                        "DEFAULT_ENGINE)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the sweep on a dask.distributed cluster (e.g. tcp://host:8786)")
    p.add_argument("--json", help="write the full report here")
    p.add_argument("--out", default="check-out", help="where counterexamples go")
    p.add_argument("--keep", type=int, default=3, help="counterexamples to save")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a method parameter (e.g. request_lead_tau=0): a mutation")
    p.add_argument("--falsify", type=int, default=0, metavar="ITERATIONS",
                   help="after the sweep, a cross-entropy search for the lowest margin min s - s_bar "
                        "(this many iterations of 16 runs; 0: off)")
    p.add_argument("--box", action="append", metavar="NAME=LO:HI",
                   help="decide the obligations for every value in [LO, HI] of a spec number "
                        "(repeatable; proofs/boxes.py): tau_max_s, delta_max, e_bar_m, s_bar_m, "
                        "deviation_tolerance_m, leader_v_max_mps, follower_v_max_mps, follower_a_max_mps2")
    p.add_argument("--box-depth", type=int, default=None, metavar="N",
                   help="with --box: halvings of each box side at most (resolution (HI - LO) / 2^N; "
                        f"default {DEFAULT_BOX_DEPTH})")
    p.set_defaults(func=cmd_check)
    p = sub.add_parser("estimate", help="run the network estimator on recorded measurements")
    p.add_argument("csv", help="CSV (columns t, distance_m, rtt_s, delivered[, snr_db, delay_s]) "
                   "or a MAVLink .tlog")
    p.add_argument("--out", required=True, help="output CSV: per row the bounds in force before it")
    p.add_argument("--plot", metavar="FILE.png", help="draw tau_max(t) over the delays, delta_max(t) "
                   "over the loss runs")
    p.add_argument("--confidence", type=float, default=None, help="default: the spec's, or 0.999")
    p.add_argument("--spec", help="spec whose [network.radio] describes the channel")
    p.set_defaults(func=cmd_estimate)
    p = sub.add_parser("replay", help="re-run a saved counterexample with the simulate outputs")
    p.add_argument("file", help="a counterexample-N.json written by `ebca check`")
    p.add_argument("--out", required=True, help="output directory (a fresh run's files)")
    p.add_argument("--no-plots", action="store_true", help="write no PNGs")
    p.set_defaults(func=cmd_replay)
    _add_general_commands(parser, sub)
    from ebca.mavlink_bridge.cli import register as register_bridge  # stream, sitl, replay-tlog

    register_bridge(sub)
    return parser


def _add_general_commands(parser: argparse.ArgumentParser, sub) -> None:
    """`ebca --version` and `ebca scenarios`."""
    from ebca import __version__

    parser.add_argument("--version", action="version", version=f"ebca {__version__}")
    p = sub.add_parser("scenarios", help="list the shipped scenarios with one-line descriptions")
    p.set_defaults(func=cmd_scenarios)


def _refuse_empty_paths(args: argparse.Namespace) -> None:
    """An empty path (`--out ""`, `--json ""`) read as "not given": the run wrote nothing and
    exited 0. It is bad input (exit 2), named as the option the user typed."""
    from ebca.model.spec import SpecError

    for attr in ("spec", "file", "csv", "out", "json", "dot", "plot", "tlog", "signing_key"):
        if isinstance(getattr(args, attr, None), str) and not getattr(args, attr).strip():
            option = attr if attr in ("spec", "file", "csv") else "--" + attr.replace("_", "-")
            raise SpecError(option, "(path)", "a file or folder name", "an empty string")


EXIT_READER_GONE = 141  # 128 + SIGPIPE: what a process the closed pipe's signal ends returns


def _reader_gone() -> int:
    """stdout's reader went away (`ebca scenarios | head -2`): not bad input, nothing to say.
    stdout points at /dev/null from here on, so the interpreter's last flush does not fail too."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass  # (stdout replaced by something without a descriptor: nothing to redirect)
    return EXIT_READER_GONE


def main(argv: list[str] | None = None) -> int:
    from ebca.model.spec import SpecError

    args = build_parser().parse_args(argv)
    try:
        _refuse_empty_paths(args)
        code = int(args.func(args))
        sys.stdout.flush()  # (here, not at exit: a closed pipe is then caught below)
        return code
    except BrokenPipeError:
        return _reader_gone()
    except SpecError as exc:
        print(f"ebca: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. an output folder that cannot be written
        print(f"ebca: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
