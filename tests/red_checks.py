"""What the red-team test files assert of a spec (and how they hand-edit one): `ebca check`
holds with a small budgeted sweep that keeps s >= s_bar, or refutes it for exactly the
obligations it named when it was written."""

from __future__ import annotations

import importlib.util
import json
import tomllib
from pathlib import Path

from ebca.cli import main


def load_redteam():
    """bench/redteam.py as a module (bench/ is no package): the tests check its attacks stay
    inside the assumptions they claim."""
    path = Path(__file__).resolve().parent.parent / "bench" / "redteam.py"
    mod_spec = importlib.util.spec_from_file_location("redteam", path)
    mod = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(mod)
    return mod


def set_key(d: dict, key: str, value) -> None:
    """Set a dotted key ("network.tau_max_s") in a spec document, creating its tables; None removes it."""
    *tables, leaf = key.split(".")
    node = d
    for k in tables:
        node = node.setdefault(k, {})
    if value is None:
        node.pop(leaf, None)
    else:
        node[leaf] = value


def failing(report: dict) -> set[str]:
    """The safety obligations a check report did not prove (liveness and the sweep's separation aside)."""
    return {c["obligation"] for c in report["obligations"] if c["verdict"] not in ("proved", "statistical")
            and c["kind"] != "liveness" and c["obligation"] != "separation"}


def assert_holds_with_sweep(spec: Path, budget: int, tmp_path: Path) -> None:
    js = tmp_path / "r.json"
    assert main(["check", str(spec), "--budget", str(budget), "--workers", "1", "--json", str(js),
                 "--out", str(tmp_path / "cx")]) == 0
    rep = json.loads(js.read_text())
    s_bar = tomllib.loads(spec.read_text())["safety"]["s_bar_m"]
    assert rep["sweep"]["violations"] == 0 and rep["sweep"]["min_separation_m"] >= s_bar


def assert_refuted_for(spec: Path, obligations: set[str], tmp_path: Path) -> None:
    js = tmp_path / "r.json"
    assert main(["check", str(spec), "--no-sweep", "--json", str(js)]) == 1
    assert failing(json.loads(js.read_text())) == obligations


def assert_holds_on_obligations(spec: Path, tmp_path: Path) -> None:
    """`ebca check --no-sweep` holds; with the estimator the separation may rest on its stated
    confidence ("statistical")."""
    js = tmp_path / "r.json"
    assert main(["check", str(spec), "--no-sweep", "--json", str(js)]) == 0
    rep = json.loads(js.read_text())
    estimator = "estimator" in tomllib.loads(spec.read_text()).get("network", {})
    assert rep["holds"] and rep["separation"] in (("proved", "statistical") if estimator else ("proved",))
    assert not failing(rep)
