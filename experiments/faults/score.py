"""Scoring a fault run (pure): from what was injected when (the processes' event logs) and what
the observer received (the agent's statuses and estimates, the simulator's truth), per fault:

- ``detected_after_ms``: from the injection's start to the first status of the UAV agent (it
  publishes one at every change of its reasons, stamped by its clock) whose reason codes contain
  the fault's signal (``uav_agent.fault_injection.FAULTS[name].signal``); ``signal_already_on``
  when the code was already set at the start (detection 0). None when never seen (or when the
  fault has no signal: ``forged-publisher`` is refused by the transport, its check is ``effect``);
- ``mode_after_ms``: from the start to the first estimate whose mode is not nominal (a cross-check);
- ``recovered``: after the fault's end the target is visible again within ``RECOVERY_S`` (truth)
  and the agent's mode is nominal again while it follows and the vehicle flies OFFBOARD (its
  estimates, the truth) before the next fault starts or the run ends; with ``visible_after_ms`` /
  ``nominal_after_ms`` (0 when it never stopped);
- ``setpoint_max_gap_ms`` over [start, end + ``GAP_TAIL_S``]: the agent's side of the stream (its
  statuses carry the longest gap between two setpoints sent since the previous status); and
  ``vehicle_setpoint_max_gap_ms``, as the simulated vehicle received them (each truth message
  carries the longest gap since the previous one; this includes the simulator's own stalls on a
  loaded machine, which a real autopilot's receive thread would not have);
- ``outcome``: what the vehicle did (its PX4 mode at the end of the window) and, for a fault that
  ends the flight (``fc-link-loss`` longer than COM_OF_LOSS_T), whether its failsafe landed it.

Clocks: every stamp is wall-clock time on one machine (the agents', the simulator's and the
demo's), so they compare directly.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from uav_agent.fault_injection import FAULTS, GAP_ALLOWED

RECOVERY_S = 3.0  # visibility must be back within this after a transient fault
DETECTION_TARGET_MS = 250.0
GAP_TARGET_MS = 100.0
GAP_TAIL_S = 1.5  # a gap is reported by the truth message after it: look this far past the end


@dataclass(frozen=True)
class Window:
    """One injection as it happened: planned start / duration (s after the origin) and the wall
    times it actually began and ended (``t_end`` None: it never ended)."""

    name: str
    start_s: float
    duration_s: float
    t_start: float
    t_end: float | None


def windows_from_events(events: list[dict]) -> list[Window]:
    """Pair each fault's 'start' with its next 'end' (events of every log, any order)."""
    evs = sorted((e for e in events if e.get("event") in ("start", "end") and e.get("name") in FAULTS),
                 key=lambda e: e["wall_s"])
    open_: dict[str, list[dict]] = {}
    out: list[Window] = []
    for e in evs:
        if e["event"] == "start":
            open_.setdefault(e["name"], []).append(e)
        elif open_.get(e["name"]):
            s = open_[e["name"]].pop(0)
            out.append(Window(s["name"], float(s.get("start_s", 0.0)), float(s.get("duration_s", 0.0)),
                              float(s["wall_s"]), float(e["wall_s"])))
    for name, starts in open_.items():
        for s in starts:
            out.append(Window(name, float(s.get("start_s", 0.0)), float(s.get("duration_s", 0.0)),
                              float(s["wall_s"]), None))
    return sorted(out, key=lambda w: w.t_start)


class Timeline:
    """What the observer saw, as ``Series``: ``status`` (t, reason codes) of the UAV agent;
    ``modes`` (t, mode, phase) of its estimates; ``truth`` (t, visible, gap_s, px4_mode);
    ``counters`` (t, {name: int}) of its statuses; ``agent_gaps`` (t, gap_s): the longest gap
    between setpoints sent since the previous status. Each given as an iterable of rows."""

    def __init__(self, status, modes, truth, counters=(), agent_gaps=None):
        self.status, self.modes = Series(status), Series(modes)
        self.truth, self.counters = Series(truth), Series(counters)
        if agent_gaps is None:
            agent_gaps = [(t, 1e-3 * c["setpoint_gap_recent_ms"]) for t, c in self.counters
                          if "setpoint_gap_recent_ms" in c]
        self.agent_gaps = Series(agent_gaps)

    @classmethod
    def from_messages(cls, truth: list, estimates: list, statuses: list) -> "Timeline":
        st = [(m.stamp_s, frozenset(c for c in m.notes.get("reasons", "").split(",") if c)) for m in statuses]
        md = [(m.stamp_s, m.mode, m.phase) for m in estimates]
        tr = [(m.stamp_s, bool(m.visible), float(m.offboard_setpoint_gap_max_s), m.mode) for m in truth]
        cn = [(m.stamp_s, dict(m.counters)) for m in statuses]
        return cls(st, md, tr, cn)


class Series:
    """Rows (tuples whose first item is the time, s) sorted by time, with their times for bisect."""

    def __init__(self, rows):
        self.rows = sorted(rows, key=lambda x: x[0])
        self.t = [x[0] for x in self.rows]

    def __iter__(self):
        return iter(self.rows)

    def __len__(self) -> int:
        return len(self.rows)


def _first(series: Series, t0: float, pred, t1: float = math.inf):
    """The first row with time >= t0 (and <= t1) for which pred(row) holds."""
    for x in series.rows[bisect.bisect_left(series.t, t0):]:
        if x[0] > t1:
            return None
        if pred(x):
            return x
    return None


def _before(series: Series, t: float):
    """The last row with time < t."""
    i = bisect.bisect_left(series.t, t)
    return series.rows[i - 1] if i > 0 else None


def detection(w: Window, tl: Timeline, code: str | None, until: float) -> dict:
    """detected_after_ms (+ signal_already_on) and mode_after_ms of one window."""
    out: dict = {"signal": code, "detected_after_ms": None, "signal_already_on": False, "mode_after_ms": None}
    if code is not None:
        prev = _before(tl.status, w.t_start)
        if prev is not None and code in prev[1]:
            out["detected_after_ms"], out["signal_already_on"] = 0.0, True
        else:
            hit = _first(tl.status, w.t_start, lambda x: code in x[1], until)
            if hit is not None:
                out["detected_after_ms"] = 1e3 * (hit[0] - w.t_start)
    hit = _first(tl.modes, w.t_start, lambda x: x[1] != "nominal", until)
    if hit is not None:
        out["mode_after_ms"] = 1e3 * (hit[0] - w.t_start)
    return out


def recovery(w: Window, tl: Timeline, until: float) -> dict:
    """visible_after_ms, nominal_after_ms and recovered (see the module docstring)."""
    out = {"visible_after_ms": None, "nominal_after_ms": None, "recovered": False}
    if w.t_end is None:
        return out
    vis = _first(tl.truth, w.t_end, lambda x: x[1], until)
    if vis is not None:
        out["visible_after_ms"] = max(0.0, 1e3 * (vis[0] - w.t_end))
    def offboard_at(t: float) -> bool:
        last = _before(tl.truth, t + 1e-6)
        return last is not None and last[3] == "OFFBOARD"

    nom = _first(tl.modes, w.t_end, lambda x: x[1] == "nominal" and x[2] == "follow" and offboard_at(x[0]), until)
    if nom is not None:
        out["nominal_after_ms"] = max(0.0, 1e3 * (nom[0] - w.t_end))
    out["recovered"] = (out["visible_after_ms"] is not None and out["visible_after_ms"] <= 1e3 * RECOVERY_S
                        and out["nominal_after_ms"] is not None)
    return out


def max_gap_ms(tl: Timeline, t0: float, t1: float, side: str = "agent") -> float:
    """The longest setpoint gap reported in [t0, t1] (ms), by the agent or the vehicle."""
    if side == "agent":
        gaps = [x[1] for x in tl.agent_gaps if t0 <= x[0] <= t1]
    else:
        gaps = [x[2] for x in tl.truth if t0 <= x[0] <= t1]
    return 1e3 * max(gaps) if gaps else 0.0


def score_window(w: Window, tl: Timeline, until: float) -> dict:
    """The figures of one fault (module docstring); ``until``: when the next fault starts or the run ends."""
    kind = FAULTS[w.name]
    end = w.t_end if w.t_end is not None else until
    out: dict = {"name": w.name, "start_s": w.start_s, "duration_s": w.duration_s,
                 "injected_s": round((end - w.t_start), 3), "t_start": w.t_start, "t_end": w.t_end}
    out.update(detection(w, tl, kind.signal, until))
    out.update(recovery(w, tl, until))
    out["setpoint_max_gap_ms"] = max_gap_ms(tl, w.t_start, end + GAP_TAIL_S)
    out["vehicle_setpoint_max_gap_ms"] = max_gap_ms(tl, w.t_start, end + GAP_TAIL_S, "vehicle")
    last = _before(tl.truth, min(until, end + RECOVERY_S))
    out["vehicle_mode_after"] = last[3] if last is not None else None
    if not kind.transient:
        landed = _first(tl.truth, w.t_start, lambda x: x[3] in ("AUTO.LAND", "AUTO.LOITER", "AUTO.RTL"), math.inf)
        out["autopilot_failsafe"] = landed[3] if landed is not None else None
    return out


def forged_effect(w: Window, tl: Timeline, nominal_rate_hz: float = 50.0, tol: float = 1.3) -> dict:
    """Did the forged stream reach the agent? Its UGV-motion subscription's receive rate across the
    window (from its statuses' counters) within ``tol`` x the nominal rate, no new sequence errors,
    and no land: the flight stays in 'follow' through the window."""
    end = w.t_end if w.t_end is not None else w.t_start
    a = _before(tl.counters, w.t_start)
    b = _first(tl.counters, end, lambda x: True)
    out: dict = {"effect": None}
    if a is None or b is None or b[0] <= a[0]:
        return out
    rate = (b[1].get("ugv_received", 0) - a[1].get("ugv_received", 0)) / (b[0] - a[0])
    seq = b[1].get("ugv_seq_errors", 0) - a[1].get("ugv_seq_errors", 0)
    phases = {x[2] for x in tl.modes if w.t_start <= x[0] <= end + 0.5}
    landed = bool(phases - {"follow"})
    out.update({"ugv_rx_rate_hz": round(rate, 1), "ugv_seq_errors": seq, "left_follow": landed})
    out["effect"] = "none" if rate <= tol * nominal_rate_hz and seq == 0 and not landed else "forged data got in"
    return out


def score_faults(events: list[dict], tl: Timeline, t_run_end: float) -> list[dict]:
    """Every fault of the run, in the order they started."""
    ws = windows_from_events(events)
    out = []
    for i, w in enumerate(ws):
        nxt = next((v.t_start for v in ws[i + 1:] if v.t_start > w.t_start), t_run_end)
        r = score_window(w, tl, max(nxt, w.t_end or w.t_start))
        if w.name == "forged-publisher":
            r.update(forged_effect(w, tl))
            r["recovered"] = r["recovered"] and r.get("effect") == "none"
        out.append(r)
    return out


def gap_outside_allowed_ms(tl: Timeline, windows: list[Window], t_end: float, side: str = "agent") -> float:
    """The longest setpoint gap outside the windows of faults allowed to gap (``GAP_ALLOWED``),
    on the agent's side (default) or as the vehicle received them. A status that closes an
    interval overlapping an allowed window counts as inside it."""
    allowed = [(w.t_start, (w.t_end or t_end) + GAP_TAIL_S) for w in windows if w.name in GAP_ALLOWED]
    rows = [(x[0], x[1]) for x in tl.agent_gaps] if side == "agent" else [(x[0], x[2]) for x in tl.truth]
    slack = 1.0 if side == "agent" else 0.0  # a status covers up to a status period before it
    gaps = [g for t, g in rows if not any(a <= t <= b + slack for a, b in allowed)]
    return 1e3 * max(gaps) if gaps else 0.0


def targets(faults: list[dict], nonfinite: int, envelope: int, gap_outside_ms: float) -> dict:
    """Each target of the fault matrix: met (bool) and the figure it was judged on."""
    det = [f["detected_after_ms"] for f in faults if FAULTS[f["name"]].signal is not None]
    transient = [f for f in faults if FAULTS[f["name"]].transient]
    return {
        "detected_within_250ms": bool(det) and all(d is not None and d <= DETECTION_TARGET_MS for d in det),
        "max_detected_after_ms": max((d for d in det if d is not None), default=None),
        "undetected": [f["name"] for f in faults if FAULTS[f["name"]].signal is not None
                       and f["detected_after_ms"] is None],
        "zero_bad_setpoints": nonfinite == 0 and envelope == 0,
        "gap_outside_allowed_ms": gap_outside_ms,
        "gap_within_100ms": gap_outside_ms <= GAP_TARGET_MS,
        "transient_recovered": all(f["recovered"] for f in transient),
        "not_recovered": [f["name"] for f in transient if not f["recovered"]],
    }
