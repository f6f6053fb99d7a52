"""The `ebca` command line: simulate, automaton (check, replay, estimate come later).

Exit codes: 0 done (for `simulate`, also with a violation unless --fail-on-violation),
1 a safety violation where asked to fail on it, 2 bad input (nothing written).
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
    return parser


def main(argv: list[str] | None = None) -> int:
    from ebca.model.spec import SpecError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except SpecError as exc:
        print(f"ebca: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
