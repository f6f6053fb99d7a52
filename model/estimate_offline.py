"""Offline estimation: run the network estimator on recorded measurements.

Sources:
* CSV with columns t (s), distance_m, rtt_s (empty when lost), delivered (0/1), and the
  optional snr_db (dB) and delay_s (one-way, where the clocks are shared).
* MAVLink telemetry log (.tlog: 8-byte big-endian microsecond stamp + one packet): losses
  from the header's sequence gaps of the vehicle's stream, round trips from TIMESYNC
  request/response pairs (or, where the log holds received packets only, from the reply's
  ts1: the ground station's send time in ns, echoed), the SNR from RADIO_STATUS
  (SiK-style units: (rssi - noise) / 1.9 dB; the worse of the local and remote ends). The
  distance is between the link's two ends: a log holds the vehicle's positions but says where
  the logging end is only if that end reports its own GLOBAL_POSITION_INT; else it is taken
  at the vehicle's home (HOME_POSITION), else at the local frame's origin (GPS_GLOBAL_ORIGIN,
  LOCAL_POSITION_NED's zero), else at the first fix, each an assumption the notes print as a
  WARNING with its row count (RANGE_FROM). An onboard computer's own log (component 191 on the
  vehicle's system, as `ebca stream --tlog` writes) measures the link to its own autopilot,
  whose ends fly together: the distance is 0 m there and the model delay-only, said. Without
  RADIO_STATUS the rows are the TIMESYNC round trips: answered delivered, unanswered lost.

Each output row is the bound in force *before* that row's message (issued after the
previous row, at the previous distance plus the look-ahead to this row's time). Rows
with impossible values are kept in the output, never used, and counted by reason; rows
out of time order are sorted (counted); exact duplicates are rejected (counted). Bad
files raise SpecError (exit 2), never a traceback.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

from .estimator import EstimatorSettings, NetworkEstimator
from .radio import RadioSpec
from .spec import SpecError

__all__ = ["estimate_csv", "estimate_file", "read_measurements", "read_tlog", "REQUIRED_COLUMNS", "Row",
           "EstimateResult"]

NO_POSITION = "no position to give the distance"
# what a .tlog row's distance_m is measured from. A log holds the vehicle's positions, its home
# (HOME_POSITION) and its local frame's origin (GPS_GLOBAL_ORIGIN, LOCAL_POSITION_NED's zero), but
# not where the logging end (a ground station's antenna) is unless that end reports itself: every
# other reference is an assumption, said as a warning. None: no assumption needed.
RANGE_FROM = {
    "logger": None,  # the logging side's own GLOBAL_POSITION_INT (a ground station that reports itself)
    "home": "at the vehicle's home (HOME_POSITION)",
    "origin": "at the local frame's origin (GPS_GLOBAL_ORIGIN, or LOCAL_POSITION_NED's zero)",
    "first fix": "at the vehicle's first GPS fix (no HOME_POSITION in the log)",
}
COMPANION_RANGE_NOTE = ("WARNING the log is an onboard computer's (component 191, the vehicle's system id): "
                        "the link measured runs from it to its own autopilot, both ends fly together and "
                        "the vehicle's positions are not the link's range: distance_m taken as 0 m, "
                        "delay-only model")
TIMESYNC_WINDOW_S = 60.0  # a TIMESYNC reply's ts1 within this of its record's stamp: our request's time
TIMESYNC_REPLY_WAIT_S = 1.0  # a request unanswered by the log's end is lost if sent this long before it
ONBOARD_COMPUTER = 191  # MAV_COMP_ID_ONBOARD_COMPUTER: a companion (the bridge) logging its side
POSITION_TYPES = "GLOBAL_POSITION_INT or LOCAL_POSITION_NED"
TLOG_NEEDS = ("from the vehicle, RADIO_STATUS (SNR) or TIMESYNC replies to the logging side's TIMESYNC "
              f"requests (round trips); for the distance, {POSITION_TYPES} (else a delay-only model)")
REQUIRED_COLUMNS = ("t", "distance_m", "rtt_s", "delivered")
OUT_COLUMNS = ["t", "distance_m", "delivered", "delay_s", "rtt_s", "snr_db", "tau_max_s", "delta_max",
               "snr_low_db", "used", "rejected_reason", "bound_note", "distance_from"]


@dataclass
class Row:
    t: float
    distance_m: float | None
    delivered: bool
    rtt_s: float | None = None
    snr_db: float | None = None
    delay_s: float | None = None
    reject: str = ""  # a reason: the row is kept in the output, never used
    distance_from: str = ""  # a .tlog row: the reference its distance_m is taken from (RANGE_FROM)


@dataclass
class EstimateResult:
    text: str
    counts: dict[str, object] = field(default_factory=dict)
    rows: list[Row] = field(default_factory=list)
    tau_max_s: list[float] = field(default_factory=list)
    delta_max: list[float] = field(default_factory=list)


def _num(text: str | None) -> float | None:
    if text is None or text.strip() == "":
        return None
    try:
        return float(text)
    except ValueError:
        return math.nan


def _delay_ok(v: float | None) -> bool:
    return v is None or (math.isfinite(v) and 0 <= v <= 3600)


def _read_text(src: Path) -> bytes:
    try:
        return Path(src).read_bytes()
    except FileNotFoundError:
        raise SpecError(str(src), "(file)", "an existing CSV or .tlog file", "no such file") from None
    except IsADirectoryError:
        raise SpecError(str(src), "(file)", "a CSV or .tlog file", "a directory") from None


def read_csv_rows(src: Path, raw: bytes) -> tuple[list[Row], dict[str, int]]:
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise SpecError(str(src), f"(byte {exc.start})", "UTF-8 CSV text or a MAVLink .tlog",
                        "binary or non-UTF-8 data") from None
    if "\x00" in text:
        raise SpecError(str(src), "(content)", "UTF-8 CSV text or a MAVLink .tlog", "binary data (NUL bytes)")
    reader = csv.DictReader(io.StringIO(text))
    names = [n.strip() for n in (reader.fieldnames or [])]
    if not names:
        raise SpecError(str(src), "(header)", f"a header with columns {', '.join(REQUIRED_COLUMNS)}",
                        "an empty file")
    reader.fieldnames = names
    missing = [c for c in REQUIRED_COLUMNS if c not in names]
    if missing:
        raise SpecError(str(src), f"column {missing[0]}", f"columns {', '.join(REQUIRED_COLUMNS)}"
                        " (snr_db, delay_s optional)", names)
    rows: list[Row] = []
    notes: dict[str, int] = {}
    seen: set[tuple] = set()
    for raw_row in reader:
        key = tuple(raw_row.get(c) for c in names)
        t, d = _num(raw_row.get("t")), _num(raw_row.get("distance_m"))
        deliv = _num(raw_row.get("delivered"))
        r = Row(t if t is not None else math.nan, d, deliv == 1.0, _num(raw_row.get("rtt_s")),
                _num(raw_row.get("snr_db")), _num(raw_row.get("delay_s")))
        if key in seen:
            r.reject = "duplicate row"
        elif t is None or not math.isfinite(t) or t < 0:
            r.reject = "t missing, not a number or negative"
        elif deliv not in (0.0, 1.0):
            r.reject = "delivered not 0 or 1"
        elif d is None or not math.isfinite(d) or not 0 <= d <= 1e7:
            r.reject = "distance_m missing or impossible"
        elif r.delivered and not _delay_ok(r.rtt_s):
            r.reject = "rtt_s impossible"
        elif r.delivered and not _delay_ok(r.delay_s):
            r.reject = "delay_s impossible"
        elif r.delivered and r.snr_db is not None and (not math.isfinite(r.snr_db) or abs(r.snr_db) > 200):
            r.reject = "snr_db impossible"
        elif r.delivered and r.rtt_s is None and r.delay_s is None and r.snr_db is None:
            r.reject = "delivered without rtt_s, delay_s or snr_db"
        seen.add(key)
        rows.append(r)
    if not rows:
        raise SpecError(str(src), "(rows)", "at least one data row", "a header only")
    order = sorted(range(len(rows)), key=lambda i: (rows[i].t if math.isfinite(rows[i].t) else math.inf, i))
    moved = sum(1 for k, i in enumerate(order) if k != i)
    if moved:
        notes["rows out of time order (sorted)"] = moved
    return [rows[i] for i in order], notes


# ------------------------------------------------------------------------ MAVLink .tlog

def _flat_distance_m(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    lat0 = math.radians(0.5 * (a[0] + b[0]))
    dn = math.radians(b[0] - a[0]) * 6371000.0
    de = math.radians(b[1] - a[1]) * 6371000.0 * math.cos(lat0)
    return math.sqrt(dn * dn + de * de + (b[2] - a[2]) ** 2)


def _range(logger, home, home_local, origin, first_fix, pos, local) -> tuple[float | None, str]:
    """The distance between the link's two ends as the log tells it, and its reference (RANGE_FROM):
    the logging end's own fix, else the vehicle's home, else its local frame's origin, else its first
    fix (GPS fixes before local positions at each step); (None, "") where no position is known yet."""
    if logger and pos:
        return _flat_distance_m(logger, pos), "logger"
    if home and pos:
        return _flat_distance_m(home, pos), "home"
    if home_local and local:
        return math.dist(home_local, local), "home"
    if origin and pos:
        return _flat_distance_m(origin, pos), "origin"
    if local:
        return math.sqrt(local[0] ** 2 + local[1] ** 2 + local[2] ** 2), "origin"
    if first_fix and pos:
        return _flat_distance_m(first_fix, pos), "first fix"
    return None, ""


def _local(src_id: tuple[int, int]) -> bool:
    """A packet of the logging side: a ground station (system 255, or 0) or a companion
    (component 191, MAV_COMP_ID_ONBOARD_COMPUTER, the bridge's: it takes its vehicle's
    system id). These are sent, not received over the link."""
    return src_id[0] in (255, 0) or src_id[1] == ONBOARD_COMPUTER


def _no_rows_error(src: Path, counts: dict[str, int]) -> SpecError:
    found = ", ".join(f"{k} x{v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1])) or \
        "no MAVLink packets"
    return SpecError(str(src), "(packets)", TLOG_NEEDS, f"message types {found}")


def read_tlog(src: Path) -> tuple[list[Row], dict[str, int]]:
    """Rows from a telemetry log.

    With RADIO_STATUS (an SNR), one row per vehicle packet (delivered) or per sequence gap
    entry (lost), with a round trip where a TIMESYNC response arrived. Without it, the rows
    are the TIMESYNC round trips themselves (the only packets whose delay is measured): a
    request answered is delivered with its round trip, one unanswered is lost; sequence
    gaps are then counted in the notes, not rows (they sample another stream)."""
    try:
        from pymavlink import mavutil
    except ImportError:  # pragma: no cover - pymavlink is a dependency
        raise SpecError(str(src), "(file)", "pymavlink installed to read .tlog", "missing") from None
    try:
        conn = mavutil.mavlink_connection(str(src), notimestamps=False, robust_parsing=True)
    except Exception as exc:  # noqa: BLE001 - any failure to open is a bad input file
        raise SpecError(str(src), "(file)", "a MAVLink .tlog", str(exc)) from None
    rows: list[Row] = []    # per vehicle packet (with RADIO_STATUS)
    trips: list[Row] = []   # per TIMESYNC round trip (without)
    notes: dict[str, int] = {}
    counts: dict[str, int] = {}
    home = pos = local = home_local = origin = first_fix = logger_pos = None
    requesters: set[tuple[int, int]] = set()  # who sent the logging side's TIMESYNC requests
    snr = None
    last_seq: dict[tuple[int, int], int] = {}
    pending: dict[int, tuple[float, float | None, str]] = {}  # TIMESYNC ts1 -> (log time, distance, from)
    answered: set[int] = set()  # the ts1 of requests answered: a second reply is not a second trip
    vehicle = None
    t0 = None
    t = 0.0
    gaps = 0

    def note(key: str, n: int = 1) -> None:
        notes[key] = notes.get(key, 0) + n

    while True:
        try:
            msg = conn.recv_match(blocking=False)
        except Exception:  # noqa: BLE001 - a corrupt packet: counted, reading goes on
            note("corrupt packets")
            continue
        if msg is None:
            break
        kind = msg.get_type()
        if kind == "BAD_DATA":
            note("corrupt packets")
            continue
        counts[kind] = counts.get(kind, 0) + 1
        t_abs = getattr(msg, "_timestamp", None)
        if t_abs is None:
            continue
        t0 = t_abs if t0 is None else t0
        t = t_abs - t0
        src_id = (msg.get_srcSystem(), msg.get_srcComponent())
        ours = _local(src_id)
        if kind == "HOME_POSITION":
            home = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3)
            home_local = (msg.x, msg.y, msg.z)
        elif kind == "GPS_GLOBAL_ORIGIN":
            origin = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3)
        elif kind == "GLOBAL_POSITION_INT" and ours:
            if src_id[0] in (255, 0):  # a ground station's own fix (an onboard computer's is the vehicle's)
                logger_pos = (msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1e3)
        elif kind == "GLOBAL_POSITION_INT" and (vehicle is None or src_id == vehicle):
            pos = (msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1e3)
            first_fix = first_fix or pos
        elif kind == "LOCAL_POSITION_NED" and not ours and (vehicle is None or src_id == vehicle):
            local = (msg.x, msg.y, msg.z)
        elif kind == "RADIO_STATUS":
            snr = min((msg.rssi - msg.noise) / 1.9, (msg.remrssi - msg.remnoise) / 1.9)
        d, d_from = _range(logger_pos, home, home_local, origin, first_fix, pos, local)
        if kind == "TIMESYNC" and msg.tc1 == 0 and ours:
            pending[msg.ts1] = (t, d, d_from)  # our request, answered with its ts1
            requesters.add(src_id)
            continue
        if ours:
            continue  # the logging side's own packets are not received over the link
        vehicle = vehicle or src_id
        if src_id != vehicle:
            continue
        seq = msg.get_seq()
        if last_seq.get(src_id) == seq:  # the same packet twice (a duplicating link): not a gap of 255
            note("duplicate vehicle packets (same sequence number: skipped)")
            continue
        if src_id in last_seq:
            gap = (seq - last_seq[src_id] - 1) % 256
            gaps += gap
            for _ in range(gap):
                rows.append(Row(t, d, False, reject="" if d is not None else NO_POSITION,
                                distance_from=d_from))
        last_seq[src_id] = seq
        sent_ns = msg.ts1 * 1e-9 if kind == "TIMESYNC" and msg.tc1 != 0 else None
        if sent_ns is not None and msg.ts1 in answered:
            note("TIMESYNC replies to a request already answered (skipped)")
        elif kind == "TIMESYNC" and msg.tc1 != 0 and msg.ts1 in pending:
            answered.add(msg.ts1)
            t_req, d_req, f_req = pending.pop(msg.ts1)
            rows.append(Row(t, d, True, rtt_s=t - t_req, snr_db=snr,
                            reject="" if d is not None else NO_POSITION, distance_from=d_from))
            trips.append(Row(t_req, d_req, True, rtt_s=t - t_req,
                             reject="" if d_req is not None else NO_POSITION, distance_from=f_req))
        elif sent_ns is not None and 0.0 <= t_abs - sent_ns < TIMESYNC_WINDOW_S:
            # the request is not in the log (a log of received packets only, as pymavlink's
            # setup_logfile writes): its ts1 is the ground station's send time in ns, the
            # clock that stamped this record
            answered.add(msg.ts1)
            rows.append(Row(t, d, True, rtt_s=t_abs - sent_ns, snr_db=snr,
                            reject="" if d is not None else NO_POSITION, distance_from=d_from))
            t_req = max(sent_ns - t0, 0.0)
            trips.append(Row(t_req, d, True, rtt_s=t_abs - sent_ns,
                             reject="" if d is not None else NO_POSITION, distance_from=d_from))
        elif kind == "RADIO_STATUS" or snr is not None:
            rows.append(Row(t, d, True, snr_db=snr, reject="" if d is not None else NO_POSITION,
                            distance_from=d_from))
    for t_req, d_req, f_req in pending.values():  # never answered: lost, unless the log ended too soon after
        if t - t_req >= TIMESYNC_REPLY_WAIT_S:
            trips.append(Row(t_req, d_req, False, reject="" if d_req is not None else NO_POSITION,
                             distance_from=f_req))
            note("TIMESYNC requests unanswered (lost)")
        else:
            note(f"TIMESYNC requests within {TIMESYNC_REPLY_WAIT_S:g} s of the log's end (not judged)")
    if snr is None:
        if trips:
            rows = sorted(trips, key=lambda r: r.t)
            note("rows: TIMESYNC round trips (no RADIO_STATUS)", len(rows))
            if gaps:
                note("vehicle packets missing by sequence gaps (not rows: no RADIO_STATUS)", gaps)
        else:
            rows = []
    if not rows:
        raise _no_rows_error(src, counts)
    if snr is None and requesters and all(c == ONBOARD_COMPUTER and s not in (255, 0) for s, c in requesters):
        # the rows are the round trips of an onboard computer's requests to its own autopilot (no
        # RADIO_STATUS: no radio link in the log): the link's two ends fly together, no range to
        # learn from whatever positions the log holds; the delay-only model on a constant distance
        for r in rows:
            r.distance_m, r.distance_from = 0.0, ""
            r.reject = "" if r.reject == NO_POSITION else r.reject
        note(COMPANION_RANGE_NOTE, len(rows))
        return rows, notes
    for key, where in RANGE_FROM.items():
        n = sum(1 for r in rows if r.distance_from == key)
        if n and where is None:
            note("rows with distance_m from the logging end's own reported position to the vehicle's", n)
        elif n:
            note(f"WARNING rows whose distance_m assumes the logging end (the ground station) {where}: "
                 "the log does not say where it is", n)
    if all(r.distance_m is None for r in rows):
        # no position at all: the distance is unknown, a constant; the estimator's delay-only
        # model then tracks the quantiles of the delay itself
        for r in rows:
            r.distance_m = 0.0
            r.reject = "" if r.reject == NO_POSITION else r.reject
        note(f"rows without a distance (no {POSITION_TYPES} in the log): taken as 0 m, delay-only model",
             len(rows))
    return rows, notes


def read_measurements(src: Path) -> tuple[list[Row], dict[str, int]]:
    raw = _read_text(src)
    if not raw.strip():
        raise SpecError(str(src), "(file)", "a CSV with a header and rows, or a .tlog", "an empty file")
    if Path(src).suffix.lower() == ".tlog":
        return read_tlog(Path(src))
    return read_csv_rows(Path(src), raw)


def _fmt(v: float | None, digits: int = 6) -> str:
    if v is None:
        return ""
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    return f"{v:.{digits}f}"


def estimate_file(src: Path, radio: RadioSpec | None, tau_c_s: float, bits: dict[str, int],
                  v_rel_max_mps: float | None, confidence: float) -> EstimateResult:
    """Run the estimator over a measurement file; the output CSV and counts by reason."""
    rows, notes = read_measurements(src)
    est = NetworkEstimator(radio, tau_c_s, bits["data"], v_rel_max_mps,
                           EstimatorSettings(confidence=confidence), bits_request=bits["request"])
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(OUT_COLUMNS)
    res = EstimateResult("", rows=rows)
    rejected: dict[str, int] = {}
    used = delivered = 0
    prev_t: float | None = None
    prev_d: float | None = None
    for r in rows:
        look = 0.0 if prev_t is None or r.reject else max(r.t - prev_t, 0.0)
        b = est.bounds(prev_d if prev_d is not None else r.distance_m, lookahead_s=look)
        took = False
        reason = r.reject
        if not reason:
            before = dict(est.rejected_by)
            if r.delivered:
                took = est.delivered(r.t, r.distance_m, r.snr_db, delay_s=r.delay_s, rtt_s=r.rtt_s)
                if not took:
                    reason = next((k for k, v in est.rejected_by.items() if v != before.get(k, 0)),
                                  "rejected")
            else:
                est.lost(r.t, r.distance_m)
                took = True
            if took:  # a row the estimator rejected is not where the next bound is issued from
                prev_t, prev_d = r.t, r.distance_m
        if reason:
            rejected[reason] = rejected.get(reason, 0) + 1
        used += int(took)
        delivered += int(took and r.delivered)
        res.tau_max_s.append(b.tau_max_s)
        res.delta_max.append(b.delta_max)
        w.writerow([_fmt(r.t), _fmt(r.distance_m, 3), int(r.delivered), _fmt(r.delay_s), _fmt(r.rtt_s),
                    _fmt(r.snr_db, 2), _fmt(b.tau_max_s),
                    "inf" if math.isinf(b.delta_max) else int(b.delta_max),
                    _fmt(b.snr_low_db, 3), int(took), reason, b.reason, r.distance_from])
    cov = est.coverage()
    res.text = out.getvalue()
    res.counts = {"rows": len(rows), "used": used, "rejected": sum(rejected.values()),
                  "rejected_by": rejected, "notes": notes,
                  # delivered rows used: a rejected one is no delivery (its message may not exist)
                  "delivered": delivered,
                  "lost": sum(1 for r in rows if not r.delivered and not r.reject),
                  "tau_coverage": cov["tau_coverage"], "delta_coverage": cov["delta_coverage"],
                  "tau_inf_rows": sum(1 for v in res.tau_max_s if math.isinf(v)),
                  "delay_model": est.delay_mode or "prior only (no delays measured)"}
    return res


def estimate_csv(src: Path, radio: RadioSpec | None, tau_c_s: float, bits: dict[str, int],
                 v_rel_max_mps: float | None, confidence: float) -> tuple[str, dict[str, object]]:
    """The output CSV text and counts (rows, used, rejected, rejected_by, ...)."""
    res = estimate_file(src, radio, tau_c_s, bits, v_rel_max_mps, confidence)
    return res.text, res.counts
