"""Outputs that do not mislead: path rules, the reused --out folder, error messages,
`ebca scenarios`, `--version`, replay, check's printing and the readable DOT."""

from __future__ import annotations

import io
import json
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from ebca.model.outputs import OWNED_FILES, summarize, write_outputs
from ebca.model.protocol import build_network
from ebca.model.simulator import Simulator, simulate
from ebca.model.spec import SpecError, load_spec, parse_spec
from ebca.proofs.exhaustive import (
    Adversary,
    AdversaryChannel,
    RunResult,
    save_counterexample,
    spec_with_adversary,
)
from ebca.spec import SCENARIOS
from hypothesis import given
from hypothesis import strategies as st

import ebca
from ebca import cli
from ebca.cli import format_margin, main, output_file, output_folder

ROOT = Path(__file__).resolve().parents[1]


def _forbid(monkeypatch, module: str, name: str) -> None:
    """Make `module.name` fail the test if it is called: the work must not start."""
    import importlib

    def boom(*a, **k):
        raise AssertionError(f"{module}.{name} ran although the output path was bad")

    monkeypatch.setattr(importlib.import_module(module), name, boom)


# ------------------------------------------------------------------ output paths, before the work

def test_out_naming_a_file_fails_before_the_simulation(tmp_path, monkeypatch, capsys):
    f = tmp_path / "results.txt"
    f.write_text("keep me")
    _forbid(monkeypatch, "ebca.model.simulator", "simulate")
    assert main(["simulate", "paper-3", "--out", str(f), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"--out {f}: is a file" in err and ".tmp" not in err
    assert f.read_text() == "keep me"


def test_check_json_into_a_missing_folder_fails_before_the_work(tmp_path, monkeypatch, capsys):
    target = tmp_path / "missing" / "report.json"
    _forbid(monkeypatch, "ebca.proofs.obligations", "discharge_all")
    assert main(["check", "paper-3", "--json", str(target), "--out", str(tmp_path / "cx")]) == 2
    err = capsys.readouterr().err
    assert f"--json {target}" in err and "does not exist" in err
    assert not target.parent.exists() and not (tmp_path / "cx").exists()


def test_check_out_naming_a_file_fails_before_the_work(tmp_path, monkeypatch, capsys):
    f = tmp_path / "cx"
    f.write_text("")
    _forbid(monkeypatch, "ebca.proofs.obligations", "discharge_all")
    assert main(["check", "paper-3", "--out", str(f)]) == 2
    assert f"--out {f}: is a file" in capsys.readouterr().err


def test_estimate_out_naming_a_folder_fails_before_the_work(tmp_path, monkeypatch, capsys):
    csv = tmp_path / "m.csv"
    csv.write_text("t,distance_m,rtt_s,delivered\n0,1,0.1,1\n")
    _forbid(monkeypatch, "ebca.model.estimate_offline", "estimate_csv")
    assert main(["estimate", str(csv), "--out", str(tmp_path)]) == 2
    assert f"--out {tmp_path}: is a folder" in capsys.readouterr().err


def test_dot_into_a_missing_folder_fails_before_the_work(tmp_path, capsys):
    target = tmp_path / "no" / "a.dot"
    assert main(["automaton", "paper-3", "--dot", str(target)]) == 2
    out = capsys.readouterr()
    assert f"--dot {target}" in out.err and "network (" not in out.out


# One layout of files and folders per case: each name is a file (F) or a folder (D) or absent.
layouts = st.lists(st.sampled_from(["F", "D", "-"]), min_size=1, max_size=3)


@given(layout=layouts, as_file=st.booleans())
def test_output_path_rules_over_generated_layouts(tmp_path_factory, layout, as_file):
    """A folder option is refused iff the path or one of its ancestors is a file; a file
    option iff the path is a folder or its folder does not exist (or is a file)."""
    base = tmp_path_factory.mktemp("layout")
    p = base
    kinds = []
    for i, kind in enumerate(layout):
        p = p / f"n{i}"
        if kinds and kinds[-1] != "D":
            kind = "-"  # nothing can exist below a file or a missing name
        if kind == "F":
            p.write_text("")
        elif kind == "D":
            p.mkdir()
        kinds.append(kind)
    try:
        (output_file if as_file else output_folder)(str(p), "--x")
        refused = False
    except SpecError as exc:
        refused = True
        assert str(exc).startswith(f"--x {p}: ")
    if as_file:
        parent_ok = len(kinds) == 1 or kinds[-2] == "D"
        assert refused == (kinds[-1] == "D" or not parent_ok)
    else:
        assert refused == ("F" in kinds)


def test_atomic_write_errors_name_the_requested_file_not_the_temp_file(tmp_path):
    from ebca.model.outputs import atomic_write

    target = tmp_path / "gone" / "x.json"
    with pytest.raises(OSError) as info:
        atomic_write(target, "{}")
    assert info.value.filename == str(target)


# ------------------------------------------------------------------ a reused --out folder

def test_reused_out_folder_is_cleared_of_ebca_files_and_says_so(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    for name in ("channel.png", "paths.png", "summary.json"):
        (out / name).write_text("old")
    (out / "notes.txt").write_text("mine")
    assert main(["simulate", "paper-1", "--out", str(out), "--no-plots", "--quiet"]) == 0
    left = {p.name for p in out.iterdir()}
    assert left == {"trace.csv", "events.json", "summary.json", "notes.txt"}
    assert json.loads((out / "summary.json").read_text())["scenario"] == "paper-1"
    assert (out / "notes.txt").read_text() == "mine"
    err = capsys.readouterr().err
    assert "channel.png" in err and "paths.png" in err and "notes.txt" not in err


def test_write_outputs_clears_owned_files_for_library_callers_too(tmp_path, scenario_runs):
    _, run, _ = scenario_runs["paper-1"]
    for name in OWNED_FILES:
        (tmp_path / name).write_text("old")
    write_outputs(run, tmp_path, plots=False)
    assert not (tmp_path / "paths.png").exists() and not (tmp_path / "channel.png").exists()
    assert (tmp_path / "trace.csv").read_text().startswith("t,")


# ------------------------------------------------------------------ names, scenarios, version

def test_misspelled_scenario_lists_the_shipped_ones(capsys):
    assert main(["simulate", "papr-3", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "did you mean paper-3" in err
    for f in SCENARIOS.glob("*.toml"):
        assert f.stem in err


def test_scenarios_lists_every_shipped_scenario_with_its_description(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    shipped = sorted(SCENARIOS.glob("*.toml"))
    assert len(lines) == len(shipped)
    for f, line in zip(shipped, lines, strict=True):
        desc = tomllib.loads(f.read_text())["scenario"]["description"]
        name, text = line.split(None, 1)
        assert name == f.stem and text and desc.startswith(text.rstrip("."))


def test_version_matches_the_package_metadata(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"ebca {ebca.__version__}" == f"ebca {version('ebca')}"


def test_python_dash_m_ebca_runs_the_cli():
    res = subprocess.run([sys.executable, "-m", "ebca", "scenarios"], capture_output=True, text=True,
                         timeout=60, check=False)
    assert res.returncode == 0 and "paper-3" in res.stdout


@pytest.mark.parametrize("argv", [["scenarios"], ["automaton", "paper-1"]])
def test_a_reader_that_stops_early_is_not_an_error(argv):
    """`ebca scenarios | head -2` printed `ebca: error: : Broken pipe` and exited 2 (bad input):
    a closed pipe is the reader's choice. Quiet, exit 141 as a process SIGPIPE ends (128 + 13)."""
    import os

    r, w = os.pipe()
    os.close(r)  # the reader is gone before the first line: every write meets EPIPE
    try:
        res = subprocess.run([sys.executable, "-m", "ebca", *argv], stdout=w, stderr=subprocess.PIPE,
                             text=True, timeout=120, check=False)
    finally:
        os.close(w)
    assert res.returncode == 141 and res.stderr == "", (res.returncode, res.stderr)


def test_estimate_says_when_its_spec_gives_no_radio_prior(tmp_path, capsys):
    """`ebca estimate --spec paper-3` ran as if the spec's radio were the prior, but paper-3 has no
    [network.radio]: the output now says no prior was used and which of the spec's numbers were."""
    src = tmp_path / "m.csv"
    src.write_text("t,distance_m,rtt_s,delivered\n" + "".join(f"{i * 0.1:.1f},3,0.2,1\n" for i in range(30)))
    assert main(["estimate", str(src), "--out", str(tmp_path / "o.csv"), "--spec", "paper-3"]) == 0
    out = capsys.readouterr().out
    assert "--spec paper-3 has no [network.radio]: no radio prior" in out and "tau_c_s = 0.09 s" in out
    assert main(["estimate", str(src), "--out", str(tmp_path / "o.csv"), "--spec", "channel-degrading"]) == 0
    assert "no radio prior" not in capsys.readouterr().out


@given(n=st.integers(0, 10_000))
def test_counts_agree_with_their_number(n):
    """The summary read '1 events without data' and the sweep 'on 1 workers'."""
    text = cli._count(n, "event")
    assert text == (f"{n} event" if n == 1 else f"{n} events")


def test_the_summary_table_says_one_event_without_data(capsys):
    run = simulate(load_spec(SCENARIOS / "paper-3.toml"))
    cli._print_summary(summarize(run), 0.1, None)
    out = capsys.readouterr().out
    assert "1 event without data" in out and "1 events" not in out


def test_every_shipped_scenario_is_in_the_readme():
    readme = (ROOT / "README.md").read_text()
    for f in SCENARIOS.glob("*.toml"):
        assert f"`{f.stem}`" in readme, f.stem


def test_specs_cite_only_documents_the_repository_contains():
    for f in [*SCENARIOS.glob("*.toml"), SCENARIOS.parent / "README.md"]:
        text = f.read_text()
        assert "method-notes" not in text, f  # a document outside the repository
        for ref in re.findall(r"\b((?:proofs|spec|model)/[\w./-]+\.(?:md|py|toml))", text):
            assert (ROOT / ref).exists(), (f, ref)


# ------------------------------------------------------------------ summary truths

def test_assumed_data_events_of_the_earlier_method_are_not_events_without_data(scenario_runs):
    spec, run, s = scenario_runs["paper-1"]
    assert spec.network.perfect and any(ev.get("assumed") for ev in run.events if ev["kind"] == "e0")
    assert s["events_without_data"] == 0
    # where data really are missing (paper-3: the data for the 2.0 s event are lost) they count
    assert scenario_runs["paper-3"][2]["events_without_data"] >= 1


def test_a_follower_that_never_left_its_path_reads_never_left():
    text = (SCENARIOS / "paper-3.toml").read_text()
    data = tomllib.loads(text)
    data["leader"]["start_m"] = [40.0, -40.0, 1.0]  # far away: no conflict, no detour
    data["leader"].pop("actual")
    data["network"].pop("losses")
    data["scenario"]["horizon_s"] = 4.0
    run = simulate(parse_spec(data, "far-leader"))
    s = summarize(run)
    assert s["left_path_s"] is None and s["returned_to_path_s"] == 0.0
    assert cli._back_on_path(s.data) == "never left"


def test_a_follower_that_left_reports_when(scenario_runs):
    s = scenario_runs["paper-3"][2]
    assert s["left_path_s"] is not None and s["left_path_s"] < s["returned_to_path_s"]
    assert cli._back_on_path(s.data).startswith(f"{s['returned_to_path_s']:.2f} s (left at")


# ------------------------------------------------------------------ replay and check's printing

def _counterexample(tmp_path: Path) -> tuple[Path, RunResult, Adversary]:
    """A real saved run of paper-2 (the earlier method; the leader turns, two replies lost)."""
    spec = load_spec(SCENARIOS / "paper-2.toml")
    adv = Adversary("switch", 1.5, -105.0, 0.15, (2, 3), ())
    s = spec_with_adversary(spec, adv)
    run = Simulator(s, AdversaryChannel(adv), network=build_network(s)).run()
    summ = summarize(run)
    res = RunResult(0, summ["collision_free"], summ["first_violation_s"], summ["min_separation_m"],
                    list(run.world.fates))
    return save_counterexample(tmp_path / "cx" / "counterexample-1.json", spec, adv, res), res, adv


def test_printed_replay_command_runs_as_copied_and_labels_the_figures(tmp_path, monkeypatch, capsys):
    from rich.console import Console

    path, res, adv = _counterexample(tmp_path)
    assert not res.collision_free

    class Result:
        violations = [(adv, res)]

    buf = io.StringIO()
    cli._print_violations(Console(file=buf, width=80), Result, [path])
    text = buf.getvalue()
    assert f"t = {res.first_violation_s:.3f} s" in text and "leader data no. 2, 3 lost" in text
    line = next(ln for ln in text.splitlines() if "replay:" in ln)
    argv = shlex.split(line.split("replay:", 1)[1])
    assert argv[:2] == ["ebca", "replay"]
    notes = []
    import ebca.model.plots as plots

    monkeypatch.setattr(plots, "write_plots", lambda run, summary, out, title_note=None:
                        notes.append(title_note))
    capsys.readouterr()
    assert main(argv[1:]) == 0
    out = capsys.readouterr().out
    assert "identical" in out
    wall = float(re.search(r"wall time\s*│\s*([0-9.]+) s", out).group(1))
    assert wall > 0.0
    assert notes and notes[0].startswith("COUNTEREXAMPLE of ebca check paper-2 --method earlier")
    assert "leader data no. 2, 3 lost" in notes[0]


@given(m=st.floats(-1e3, 1e3, allow_nan=False).filter(lambda x: x != 0.0),
       unit=st.sampled_from(["m", "s", "m/s", "m (worst radius shortfall)"]))
def test_margins_show_their_sign_and_never_a_bare_zero(m, unit):
    text = format_margin(m, unit)
    number, shown = text.split()[:2]
    assert number[0] == ("+" if m > 0 else "-")
    value = float(number)
    assert value != 0.0
    scale = 1e3 if shown in ("mm", "ms") else 1.0
    step = 0.05 if scale > 1.0 else 0.0005  # half the last shown digit
    assert abs(value - m * scale) <= max(step, 0.05 * abs(m * scale))


def test_a_zero_margin_reads_tight():
    assert format_margin(0.0, "s") == "0 s, tight" and format_margin(-0.0, "m") == "0 m, tight"
    assert format_margin(None, "m") == ""


def test_sweep_progress_goes_to_stderr_off_a_terminal(capsys):
    from rich.console import Console

    console = Console(file=io.StringIO())
    assert not console.is_terminal
    with cli._sweep_progress(console, 37) as progress:
        for done in range(1, 38):
            progress(done, 37)
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].endswith("37 runs started") and lines[-1].startswith("ebca check: 37/37 runs")
    assert 5 <= len(lines) <= 14


def test_full_grid_warns_with_the_expected_time(monkeypatch, capsys):
    import time

    import ebca.proofs.exhaustive as ex

    monkeypatch.setattr(ex, "run_one", lambda args: time.sleep(0.05))
    cli._warn_expected_time(load_spec(SCENARIOS / "paper-3.toml"), 1200, 2, None, {})
    err = capsys.readouterr().err
    minutes = float(re.search(r"about ([0-9.]+) min on 2 worker", err).group(1))
    assert "--grid full runs 1200 simulations" in err and 0.4 <= minutes <= 2.0


# ------------------------------------------------------------------ the readable DOT

@pytest.mark.parametrize("method", ["proposed", "earlier"])
def test_dot_groups_edges_and_names_every_long_guard_once(method):
    spec = load_spec(SCENARIOS / "paper-3.toml").with_method(method)
    net = build_network(spec)
    dot = net.to_dot()
    arrows = re.findall(r'^  "([^"]+)" -> "([^"]+)" \[label="(.*)"\];$', dot, flags=re.M)
    pairs = [(a, b) for a, b, _ in arrows]
    assert len(pairs) == len(set(pairs))  # one arrow per pair of locations, self-loops included
    legend = dict(re.findall(r"(G\d+) := (.*?)\\l(?=G\d+ := |\")",
                             dot.split("legend [", 1)[1].replace("\\l      ", " ")))
    assert len(arrows) >= 10 and len(legend) >= 3
    labels = {(a, b): lab for a, b, lab in arrows}
    for auto in net.automata:
        for e in auto.edges:
            lab = labels[(f"{auto.name}.{e.source}", f"{auto.name}.{e.target}")]
            lines = [ln for ln in lab.split("\\l") if ln.startswith(e.label + " ") or ln == e.label]
            if str(e.guard) == "True":
                continue
            shown = {re.sub(r"^.*\[(.*)\].*$", r"\1", ln) for ln in lines}
            expanded = {legend.get(x, x) for x in shown}
            assert str(e.guard) in expanded, (e.label, e.guard, lines)
    for name, text in legend.items():
        assert len(text) > 28 and dot.count(f"[{name}]") >= 1
    assert max(len(line) for lab in labels.values() for line in lab.split("\\l")) <= 80


# ------------------------------------------------------------------ documented defaults

def _documented_defaults() -> list[tuple[str, str]]:
    """(key, TOML literal) of every spec/README.md row whose default is a single `literal`."""
    text = (SCENARIOS.parent / "README.md").read_text()
    table = text.split("## Required keys and defaults", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^\| `([a-z0-9_.]+)` \| `([^`]+)`", table, flags=re.M)


def test_every_documented_default_is_the_loaders_default():
    """Leaving a key out and setting it to the documented default give the same Spec."""
    import copy

    rows = _documented_defaults()
    assert len(rows) >= 41
    base = tomllib.loads((SCENARIOS / "channel-degrading.toml").read_text())  # radio + estimator
    for key, literal in rows:
        *tables, leaf = key.split(".")
        value = tomllib.loads(f"v = {literal}")["v"]
        without = copy.deepcopy(base)
        node = without
        for t in tables:
            node = node.setdefault(t, {})
        node.pop(leaf, None)
        with_default = copy.deepcopy(without)
        node = with_default
        for t in tables:
            node = node[t]
        node[leaf] = value
        assert parse_spec(without, "s") == parse_spec(with_default, "s"), (key, literal)


# ------------------------------------------------------------------ red team II (session 6)

@pytest.mark.parametrize("argv, option", [
    (["--workers", "0"], "--workers"), (["--workers", "-1"], "--workers"),
    (["--keep", "-1"], "--keep"), (["--falsify", "-2"], "--falsify"),
    (["--set", "request_lead_tau=nan"], "--set"), (["--set", "send_lead_tau=inf"], "--set"),
    (["--set", "request_lead_tua=0"], "--set"),
])
def test_bad_check_options_are_exit_2_before_the_work(monkeypatch, capsys, argv, option):
    """Found as a new user: --workers -1 crashed the process pool, --falsify -2 an assertion,
    --set NAME=nan the automaton's exact factors (tracebacks, exit 1), --keep -1 saved all but
    the last counterexample."""
    _forbid(monkeypatch, "ebca.proofs.obligations", "discharge_all")
    assert main(["check", "paper-3", "--no-sweep", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"ebca: error: {option}") and "expected" in err and "Traceback" not in err


@pytest.mark.parametrize("argv, option", [
    (["--scheduler", "bogus"], "--scheduler"),  # was: dask's ValueError traceback after the obligations
    (["--scheduler", "tcp://host"], "--scheduler"), (["--scheduler", "tcp://host:99999"], "--scheduler"),
    (["--scheduler", "http://host:8786"], "--scheduler"),
    (["--box-depth", "-1"], "--box-depth"),  # was: ignored without --box, the default sweep ran
    (["--box-depth", "3"], "--box-depth"),
])
def test_bad_sweep_options_are_exit_2_before_the_work(monkeypatch, capsys, argv, option):
    _forbid(monkeypatch, "ebca.proofs.obligations", "discharge_all")
    assert main(["check", "paper-3", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"ebca: error: {option}") and "expected" in err and "Traceback" not in err


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:8786", "localhost:8786", "tls://sched.example:8786",
                                     "tcp://[::1]:8786"])
def test_scheduler_addresses_dask_takes_pass_the_check(address):
    cli._check_scheduler_address(address)  # no error


@pytest.mark.parametrize("argv", [["--falsify", "1"], ["--budget", "5"], ["--grid", "quick"],
                                  ["--engine", "tree"], ["--budget-s", "30"]])
def test_a_sweep_option_beside_no_sweep_is_exit_2_not_silently_dropped(monkeypatch, capsys, argv):
    """Found as a new user (red team III): `check --no-sweep --falsify 1` ran no falsifier and
    printed no word of it; every sweep option beside --no-sweep is now an error naming both."""
    _forbid(monkeypatch, "ebca.proofs.obligations", "discharge_all")
    assert main(["check", "paper-3", "--no-sweep", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ebca: error: --no-sweep") and argv[0] in err and "Traceback" not in err


@pytest.fixture(scope="module")
def saved_counterexample(tmp_path_factory) -> dict:
    path, _, _ = _counterexample(tmp_path_factory.mktemp("cx"))
    return json.loads(path.read_text())


@pytest.mark.parametrize("damage, field", [
    (lambda d: [d], "format"), (lambda d: "text", "format"),
    (lambda d: {**d, "spec_toml": "[scenario"}, "spec_toml"),
    (lambda d: {k: v for k, v in d.items() if k != "adversary"}, "adversary"),
    (lambda d: {**d, "adversary": {"deviation": "switch"}}, "adversary"),
    (lambda d: {k: v for k, v in d.items() if k != "fates"}, "fates"),
    (lambda d: {**d, "fates": [[True]]}, "fates"),
    (lambda d: {**d, "fates": 3}, "fates"),
    (lambda d: {**d, "method_overrides": {"request_lead_tau": "x"}}, "method_overrides"),
    (lambda d: {k: v for k, v in d.items() if k != "method"}, "method"),
])
def test_a_damaged_counterexample_file_is_exit_2_naming_the_field(tmp_path, capsys, saved_counterexample,
                                                                 damage, field):
    """Found as a new user: `ebca replay` of a JSON list crashed with AttributeError; a file
    without `adversary` or `fates` with KeyError. Nothing is written into --out."""
    p = tmp_path / "cx.json"
    p.write_text(json.dumps(damage(saved_counterexample)))
    out = tmp_path / "replay"
    assert main(["replay", str(p), "--out", str(out), "--no-plots"]) == 2
    err = capsys.readouterr().err
    # (the field, or since session 11 the key or the item of it: adversary.t_dev_s, fates[0])
    assert re.search(rf"ebca: error: {re.escape(str(p))}: {field}(\.\w+|\[\d+\])?: expected", err)
    assert "Traceback" not in err and not out.exists()


def test_check_out_folder_loses_an_earlier_falsified_counterexample_too(tmp_path, capsys):
    """An earlier `check --falsify` left falsified-1.json; a later check that finds nothing
    kept it beside its own results, read as this check's counterexample."""
    import argparse

    out = tmp_path / "check-out"
    out.mkdir()
    for name in ("counterexample-1.json", "falsified-1.json", "notes.txt"):
        (out / name).write_text("old")
    cli._check_outputs(argparse.Namespace(json=None, no_sweep=False, out=str(out)))
    assert {p.name for p in out.iterdir()} == {"notes.txt"}
    assert "removed 2 counterexample file(s)" in capsys.readouterr().err


def test_a_quadrotor_runs_figures_do_not_outlive_it_in_a_reused_folder(tmp_path, capsys):
    """rotors.png and path3d.png (quadrotor followers) and bridge.json / setpoints.csv (ebca
    stream) were not among the files a run clears: a point-mass run into the folder of a
    quadrotor run kept the old rotor figure beside its own results."""
    out = tmp_path / "run"
    out.mkdir()
    for name in ("rotors.png", "path3d.png", "bridge.json", "setpoints.csv"):
        (out / name).write_text("old")
    assert main(["simulate", "paper-1", "--out", str(out), "--no-plots", "--quiet"]) == 0
    assert {p.name for p in out.iterdir()} == {"trace.csv", "events.json", "summary.json"}
    assert "rotors.png" in capsys.readouterr().err


def test_the_simulate_path_imports_no_estimator_jit_or_solver_libraries():
    """Issue 11 item 7: `ebca simulate`'s imports (the CLI, outputs, simulator) stay light:
    filterpy / scipy.stats only where the estimator runs, numba at the first kernel call
    (model/plan_limits.py imported it through trajectory_jet at import, ~0.4 s of CPU),
    z3 / matplotlib / python-control / pymavlink only where checked, drawn, flown or bridged."""
    code = ("import sys, ebca.cli; from ebca.model.outputs import summarize, write_outputs; "
            "from ebca.model.simulator import simulate; print(' '.join(sorted(sys.modules)))")
    mods = set(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                              cwd=ROOT).stdout.split())
    heavy = {m.split(".")[0] if not m.startswith("scipy.stats") else "scipy.stats" for m in mods}
    assert not heavy & {"filterpy", "scipy.stats", "numba", "z3", "matplotlib", "control", "pymavlink"}
    # scipy.optimize (~0.4 s): imported where a root or a minimum is searched, not at import
    assert not any(m.startswith("scipy.optimize") for m in mods)


@pytest.mark.parametrize("argv, option", [
    (["--connect", "bogus://"], "--connect"), (["--connect", "udpin:127.0.0.1:99999"], "--connect"),
    (["--connect", "udp:14540"], "--connect"), (["--leader-connect", "tcp:localhost"], "--leader-connect"),
])
def test_a_bad_mavlink_url_is_exit_2_before_connecting(tmp_path, monkeypatch, capsys, argv, option):
    """Found as a new user: `ebca stream paper-3 --connect bogus://` crashed inside pymavlink
    (ValueError traceback, exit 1) after creating --out."""
    _forbid(monkeypatch, "ebca.mavlink_bridge.mission", "run_mission")
    out = tmp_path / "s"
    assert main(["stream", "paper-3", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"ebca: error: {option}: URL: expected SCHEME:HOST:PORT") and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("url", ["udpin:127.0.0.1:14540", "tcp:127.0.0.1:5760", "udpin:0.0.0.0:14540",
                                 "udpout:localhost:14550", "/dev/ttyACM0", "/dev/ttyUSB0:57600", None])
def test_the_documented_mavlink_urls_pass_the_check(url):
    from ebca.mavlink_bridge.cli import check_mavlink_url

    check_mavlink_url("--connect", url)


def test_stream_out_naming_a_file_fails_before_connecting(tmp_path, monkeypatch, capsys):
    _forbid(monkeypatch, "ebca.mavlink_bridge.mission", "run_mission")
    f = tmp_path / "results.txt"
    f.write_text("keep me")
    assert main(["stream", "paper-3", "--out", str(f)]) == 2
    assert f"--out {f}: is a file" in capsys.readouterr().err and f.read_text() == "keep me"


@pytest.mark.parametrize("argv, option", [
    (["simulate", "paper-3", "--out", "", "--quiet"], "--out"),
    (["check", "paper-3", "--no-sweep", "--json", ""], "--json"),
    (["automaton", "paper-3", "--dot", " "], "--dot"),
    (["simulate", ""], "spec"), (["replay", "", "--out", "r"], "file"),
])
def test_an_empty_path_is_bad_input_not_no_output(monkeypatch, capsys, argv, option):
    """Found as a new user: `--out ""` and `--json ""` read as "not given" (exit 0, nothing
    written); `simulate ""` was reported as the folder "."."""
    _forbid(monkeypatch, "ebca.model.simulator", "simulate")
    _forbid(monkeypatch, "ebca.proofs.obligations", "discharge_all")
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"ebca: error: {option}: (path): expected a file or folder name")
    assert "Traceback" not in err


def test_a_bare_check_says_which_spec_it_checks_and_liveness_lines_show_a_verdict(capsys):
    """Found trying the CLI as a new user (issue 13): a bare `ebca check` ran paper-3's whole
    check without naming it, and a liveness refutation without a margin printed '(margin )'."""
    from ebca.cli import main

    assert main(["check", "--no-sweep"]) == 0
    assert "no spec given: checking the shipped scenario paper-3" in capsys.readouterr().err
    assert main(["check", "paper-2", "--no-sweep"]) == 1
    flat = " ".join(capsys.readouterr().out.split())  # (the console wraps long lines)
    said = flat[flat.index("liveness not guaranteed: loss_recovery"):].split("safety does not rest")[0]
    assert "(refuted)" in said and "(margin )" not in flat


def test_a_failed_run_contract_is_not_reported_as_a_collision():
    """check's refutation line counts runs below s_bar apart from runs that failed otherwise
    (a plan contract, a crash): a contract failure once read '1 of 24 runs below s_bar'."""
    from types import SimpleNamespace

    from ebca.cli import _sweep_refutation

    below = SimpleNamespace(first_violation_s=2.5, error=None)
    failed = SimpleNamespace(first_violation_s=None, error="plan contract: ...")
    line = _sweep_refutation(SimpleNamespace(runs=24, violations=[(None, failed)]))
    assert line == "sweep: 1 of 24 runs failed (plan contract or error)"
    runs = [(None, below), (None, failed), (None, below)]
    line = _sweep_refutation(SimpleNamespace(runs=24, violations=runs))
    assert line == "sweep: 2 of 24 runs below s_bar, 1 of 24 runs failed (plan contract or error)"
