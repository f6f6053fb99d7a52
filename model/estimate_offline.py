"""Offline estimation: run the network estimator on recorded measurements (CSV in, CSV out).

Input columns: t (s), distance_m, rtt_s (empty when the packet was lost), delivered
(0/1), optional snr_db. Where snr_db is missing but a round-trip time is there, the SNR
is inferred from it: rtt = 2 tau_c + (bits_request + bits_data) / R and
R = eta B log2(1 + SNR), both directions assumed to see the same channel.
Rows with impossible values (NaN, negative times or distances, absurd SNR) are kept
in the output with the bounds unchanged and counted as rejected, never used.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from .estimator import EstimatorSettings, NetworkEstimator
from .radio import RadioSpec
from .spec import SpecError

__all__ = ["estimate_csv", "REQUIRED_COLUMNS"]

REQUIRED_COLUMNS = ("t", "distance_m", "rtt_s", "delivered")


def _num(text: str | None) -> float | None:
    if text is None or text.strip() == "":
        return None
    try:
        return float(text)
    except ValueError:
        return math.nan


def snr_from_rtt_db(rtt_s: float, radio: RadioSpec, tau_c_s: float, bits: int) -> float | None:
    air = rtt_s - 2 * tau_c_s
    if not math.isfinite(air) or air <= 0:
        return None
    rate = bits / air
    snr = 2.0 ** (rate / (radio.efficiency * radio.bandwidth_hz)) - 1.0
    return 10 * math.log10(snr) if snr > 0 else None


def estimate_csv(src: Path, radio: RadioSpec, tau_c_s: float, bits: dict[str, int],
                 v_rel_max_mps: float, confidence: float) -> tuple[str, dict[str, int]]:
    """The output CSV text and counts (rows, used, rejected)."""
    try:
        text = Path(src).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError(str(src), "(file)", "an existing CSV file", "no such file") from None
    reader = csv.DictReader(io.StringIO(text))
    missing = [c for c in REQUIRED_COLUMNS if c not in (reader.fieldnames or [])]
    if missing:
        raise SpecError(str(src), f"column {missing[0]}", f"columns {', '.join(REQUIRED_COLUMNS)}"
                        " (snr_db optional)", reader.fieldnames)
    est = NetworkEstimator(radio, tau_c_s, max(bits.values()), v_rel_max_mps,
                           EstimatorSettings(confidence=confidence))
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["t", "tau_max_s", "delta_max", "snr_low_db", "c0_db", "c1", "sd_c0_db", "sd_c1",
                "used"])
    rows = used = 0
    last_t = -math.inf
    for row in reader:
        rows += 1
        t, d = _num(row.get("t")), _num(row.get("distance_m"))
        rtt, deliv = _num(row.get("rtt_s")), _num(row.get("delivered"))
        snr = _num(row.get("snr_db"))
        ok = (t is not None and math.isfinite(t) and t >= last_t and d is not None
              and math.isfinite(d) and d >= 0 and deliv in (0.0, 1.0))
        took = False
        if ok:
            last_t = t
            if deliv == 0.0:
                est.lost(t)
                took = True
            else:
                if (snr is None or not math.isfinite(snr)) and rtt is not None and rtt >= 0:
                    snr = snr_from_rtt_db(rtt, radio, tau_c_s, bits["request"] + bits["data"])
                took = est.delivered(t, d, snr)
        else:
            est.rejected += 1
        used += int(took)
        b = est.bounds(d if ok else None)
        s = est.state()
        w.writerow([row.get("t"), f"{b.tau_max_s:.6f}", b.delta_max, f"{b.snr_low_db:.3f}",
                    f"{s['c0_db']:.4f}", f"{s['c1']:.5f}", f"{s['sd_c0_db']:.4f}",
                    f"{s['sd_c1']:.5f}", int(took)])
    return out.getvalue(), {"rows": rows, "used": used, "rejected": est.rejected}
