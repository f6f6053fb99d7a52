"""The `ebca` command line: simulate, automaton, check, replay, estimate.

Exit codes: 0 done (for `simulate`, also with a violation unless --fail-on-violation;
for `check`, everything holds), 1 a safety violation or a refuted obligation (or a
replay that differs), 2 bad input (nothing written).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["main", "resolve_spec_path"]


def resolve_spec_path(arg: str) -> Path:
    """A path, or the name of a shipped scenario (e.g. ``paper-3``)."""
    p = Path(arg)
    if p.exists() or p.suffix == ".toml" or "/" in arg:
        return p
    from ebca.spec import SCENARIOS

    return SCENARIOS / f"{arg}.toml"


def _load(arg: str, method: str | None):
    from ebca.model.spec import load_spec

    spec = load_spec(resolve_spec_path(arg))
    return spec.with_method(method) if method else spec


def _print_summary(summary, elapsed_s: float, out_dir: Path | None) -> None:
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
                               f"tau_max; {d['events_without_data']} events without data"),
        ("back on path at", f"{d['returned_to_path_s']:.2f} s" if d["returned_to_path_s"]
         is not None else "never"),
        ("reached destination", "yes" if d["reached_destination"] else "no"),
        ("follower peak speed / accel", f"{d['follower_max_speed_mps']:.2f} m/s / "
                                        f"{d['follower_max_accel_mps2']:.2f} m/s^2"),
        ("wall time", f"{elapsed_s:.3f} s"),
    ]
    if out_dir is not None:
        rows.append(("outputs", str(out_dir)))
    for k, v in rows:
        table.add_row(k, v)
    Console().print(table)


def cmd_simulate(args: argparse.Namespace) -> int:
    from ebca.model.outputs import summarize, write_outputs
    from ebca.model.simulator import simulate

    spec = _load(args.spec, args.method)
    t0 = time.perf_counter()
    run = simulate(spec)
    elapsed = time.perf_counter() - t0
    out = Path(args.out) if args.out else None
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
    net = build_network(spec)
    print(net.describe())
    if args.dot:
        path = Path(args.dot)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, net.to_dot())
        print(f"wrote {path}")
    return 0


def _certificate_rows(certs):
    for c in certs:
        margin = "" if c.margin is None else f"{c.margin:+.4g} {c.margin_unit}"
        yield c.obligation, c.verdict, margin, f"{c.time_s * 1e3:.1f} ms", c.counterexample


def cmd_check(args: argparse.Namespace) -> int:
    import json

    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table

    from ebca.model.outputs import atomic_write, to_jsonable
    from ebca.model.protocol import build_network
    from ebca.proofs.exhaustive import Grid, adversaries, max_adversary_delay_s, save_counterexample, sweep
    from ebca.proofs.obligations import discharge_all

    spec = _load(args.spec, args.method)
    overrides = _parse_overrides(args.set)
    console = Console()
    net = build_network(spec, overrides)
    certs = discharge_all(spec, net)
    grid = Grid.quick() if args.grid == "quick" else Grid()
    n_runs = len(adversaries(spec, grid))
    result = None
    if not args.no_sweep:
        with Progress(console=console, transient=True) as prog:
            task = prog.add_task(f"adversarial sweep ({n_runs} runs)", total=n_runs)
            result = sweep(spec, grid, overrides=overrides, workers=args.workers,
                           progress=lambda done, total: prog.update(task, completed=done),
                           scheduler=args.scheduler)
    table = Table(title=f"ebca check: {spec.name} ({spec.method} method)")
    for col in ("obligation / property", "verdict", "margin", "time", "counterexample"):
        table.add_column(col)
    for name, verdict, margin, t, cex in _certificate_rows(certs):
        colour = "green" if verdict == "proved" else "red"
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
    console.print(table)
    if result is not None:
        g = result.grid
        console.print(f"sweep grid: leader none / switch at {list(g.deviation_times_s)} s to "
                      f"{g.headings} headings at v_L,max / pursuit={g.pursuit}; delays {g.delays} "
                      f"values in [0, {max_adversary_delay_s(spec):.4g}] s; up to {g.max_losses} "
                      "lost data message(s) among the "
                      f"first {g.loss_window} (<= delta_max in a row) or one lost request; "
                      f"{result.runs} runs on "
                      f"{'the dask cluster' if result.workers < 0 else str(result.workers) + ' workers'}, "
                      f"{result.runs / max(result.elapsed_s, 1e-9):.1f} runs/s")
    for p in cex_paths:
        console.print(f"counterexample: {p}  (ebca replay {p} --out DIR)")
    ok = all(c.holds for c in certs) and (result is None or result.holds)
    if args.json:
        report = {"spec": spec.source, "method": spec.method, "overrides": overrides,
                  "holds": ok, "obligations": [c.to_json() for c in certs],
                  "sweep": None if result is None else {
                      "runs": result.runs, "violations": len(result.violations),
                      "min_separation_m": result.min_separation_m,
                      "elapsed_s": result.elapsed_s, "workers": result.workers,
                      "grid": result.grid.__dict__, "counterexamples": [str(p) for p in cex_paths]}}
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, json.dumps(to_jsonable(report), indent=2) + "\n")
    return 0 if ok else 1


def _parse_overrides(items: list[str] | None) -> dict[str, float]:
    from ebca.model.spec import SpecError

    out: dict[str, float] = {}
    for item in items or []:
        key, _, value = item.partition("=")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            raise SpecError("--set", key.strip() or item, "NAME=NUMBER", item) from None
    return out


def cmd_replay(args: argparse.Namespace) -> int:
    from ebca.model.outputs import write_outputs
    from ebca.proofs.exhaustive import load_counterexample, replay_simulator

    spec, adv, fates, overrides, doc = load_counterexample(Path(args.file))
    run = replay_simulator(spec, adv, fates, overrides).run()
    out = Path(args.out)
    summary = write_outputs(run, out, plots=not args.no_plots)
    _print_summary(summary, 0.0, out)
    recorded, now = doc.get("first_violation_s"), summary["first_violation_s"]
    same = (recorded is None and now is None) or (
        recorded is not None and now is not None and abs(recorded - now) <= 1e-9)
    print(f"recorded first violation {recorded}, replayed {now}: "
          + ("identical" if same else "DIFFERENT"))
    return 0 if same else 1


def cmd_estimate(args: argparse.Namespace) -> int:
    from ebca.model.estimate_offline import estimate_csv
    from ebca.model.outputs import atomic_write
    from ebca.model.radio import RadioSpec

    radio, tau_c, bits, vrel = RadioSpec(), 0.09, {"request": 64, "data": 2400, "ack": 64,
                                                  "nack": 64}, 2.0
    confidence = args.confidence
    if args.spec:
        spec = _load(args.spec, None)
        net = spec.network
        radio = net.radio or radio
        tau_c, bits = net.tau_c_s, dict(net.bits)
        vrel = spec.leader_v_max_mps + spec.follower_v_max_mps
        if confidence is None and net.estimator is not None:
            confidence = net.estimator.confidence
    confidence = 0.999 if confidence is None else confidence
    if not 0.5 < confidence < 1.0:
        from ebca.model.spec import SpecError

        raise SpecError("--confidence", "confidence", "a number in (0.5, 1)", confidence)
    text, counts = estimate_csv(Path(args.csv), radio, tau_c, bits, vrel, confidence)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(out, text)
    print(f"{counts['rows']} rows, {counts['used']} used, {counts['rejected']} rejected; "
          f"confidence {confidence}; wrote {out}")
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
    p.add_argument("spec", nargs="?", default="paper-3")
    p.add_argument("--method", choices=("earlier", "proposed"))
    p.add_argument("--dot", help="write Graphviz DOT to this file")
    p.set_defaults(func=cmd_automaton)
    p = sub.add_parser("check", help="discharge the proof obligations and run the adversarial sweep")
    p.add_argument("spec", nargs="?", default="paper-3")
    p.add_argument("--method", choices=("earlier", "proposed"))
    p.add_argument("--grid", choices=("quick", "full"), default="quick",
                   help="adversary grid (quick: ~100 runs; full: ~1,000)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--no-sweep", action="store_true", help="obligations only")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the sweep on a dask.distributed cluster (e.g. tcp://host:8786)")
    p.add_argument("--json", help="write the full report here")
    p.add_argument("--out", default="check-out", help="where counterexamples go")
    p.add_argument("--keep", type=int, default=3, help="counterexamples to save")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a method parameter (e.g. request_lead_tau=0): a mutation")
    p.set_defaults(func=cmd_check)
    p = sub.add_parser("estimate", help="run the network estimator on recorded measurements")
    p.add_argument("csv", help="columns t, distance_m, rtt_s, delivered[, snr_db]")
    p.add_argument("--out", required=True, help="output CSV: t, tau_max_s, delta_max, filter state")
    p.add_argument("--confidence", type=float, default=None, help="default: the spec's, or 0.999")
    p.add_argument("--spec", help="spec whose [network.radio] describes the channel")
    p.set_defaults(func=cmd_estimate)
    p = sub.add_parser("replay", help="re-run a saved counterexample with the simulate outputs")
    p.add_argument("file")
    p.add_argument("--out", required=True)
    p.add_argument("--no-plots", action="store_true")
    p.set_defaults(func=cmd_replay)
    from ebca.mavlink_bridge.cli import register as register_bridge  # stream, sitl, replay-tlog

    register_bridge(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from ebca.model.spec import SpecError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except SpecError as exc:
        print(f"ebca: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. an output folder that cannot be written
        print(f"ebca: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
