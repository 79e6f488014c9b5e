"""``copa soak --minutes N``: the loopback demo (``experiments.loopback.LoopbackFlight``, no Rerun
recording) followed for N minutes, watching for slow failures: memory growth of each process and
gaps in the setpoint stream.

- Memory: every process's resident set size (``VmRSS`` of ``/proc/<pid>/status``: the simulator,
  the UGV agent, the UAV agent, and this process, which hosts the observer) sampled every
  ``--sample-s``; after a warm-up (``WARMUP_FRACTION`` of the run, at most ``WARMUP_MAX_S``) a
  least-squares line gives the growth (MB/h) with its 95 % interval. Growth is *beyond noise* when
  the interval lies above zero and the fitted growth over the run exceeds both three standard
  deviations of the residuals and ``--min-growth-mb`` (default 2 MB: an allocator's step or a
  cache filling once is noise, a leak keeps climbing; 2 MB over 30 min is 4 MB/h).
- Setpoints, on both sides of the stream: the agent's statuses carry the longest gap between two
  setpoints it sent since the previous status (``agent``: max, and the statuses whose gap
  exceeds ``--gap-ms``; the target is judged here: the agent's stream); the vehicle reports with
  each truth message (50 Hz) the longest gap between two OFFBOARD setpoints as it received them
  (``vehicle``: max, p99, p99.9, events above ``--gap-ms``, consecutive reports being one event;
  this side includes the simulator's own stalls on a loaded machine).

Writes ``soak.json`` and ``soak.png`` (RSS over time with the fits; the gaps) in ``--out``; exits 1
if a target is missed (growth beyond noise, a gap above ``--gap-ms``) or the flight did not last.
The UGV follows ``experiments/faults/scenario.yaml``'s moderate profile, repeated for the whole run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np

from common.cliargs import bounded, output_dir
from experiments.cliopts import config_file

DEFAULT_SCENARIO = "experiments/faults/scenario.yaml"
START_TIMEOUT_S = 90.0
WARMUP_FRACTION = 0.1
WARMUP_MAX_S = 120.0
MIN_SAMPLES = 20
MARGIN_S = 60.0  # the scenario lasts this much longer than the soak
GAP_BIN_MS = 0.5  # resolution of the setpoint-gap histogram (ms)
GAP_MAX_MS = 5000.0  # its last bin holds every longer gap
soak_minutes = bounded(float, 0.0, 1440.0, lo_open=True, name="number in (0, 1440]")
sample_period = bounded(float, 0.1, 600.0, name="number in [0.1, 600]")
gap_limit = bounded(float, 1.0, 10_000.0, name="number in [1, 10000]")
growth_floor = bounded(float, 0.0, 100_000.0, name="number in [0, 100000]")
DEFAULT_MIN_GROWTH_MB = 2.0


def add_soak_parser(sub: argparse._SubParsersAction) -> None:
    d = sub.add_parser("soak", help="the loopback demo for N minutes: memory growth per process and setpoint gaps",
                       description=__doc__.split("\n\n")[0])
    d.add_argument("--minutes", type=soak_minutes, default=30.0, metavar="N",
                   help="minutes of following (default 30)")
    d.add_argument("--out", type=output_dir, default=Path("out/soak"), metavar="DIR",
                   help="folder for soak.json, soak.png and the logs (default: out/soak)")
    d.add_argument("--scenario", type=config_file, default=None, metavar="FILE",
                   help=f"scenario YAML (default: {DEFAULT_SCENARIO}'s UGV profile repeated for the whole run)")
    d.add_argument("--sample-s", type=sample_period, default=5.0, metavar="S",
                   help="RSS sampling period (s, default 5; shorter for short runs: at least "
                        f"{MIN_SAMPLES} samples)")
    d.add_argument("--gap-ms", type=gap_limit, default=100.0, metavar="MS",
                   help="setpoint gap target (ms, default 100)")
    d.add_argument("--min-growth-mb", type=growth_floor, default=DEFAULT_MIN_GROWTH_MB, metavar="MB",
                   help=f"growth over the run below this is noise (MB, default {DEFAULT_MIN_GROWTH_MB:g})")
    d.add_argument("--uav-config", type=config_file, default="uav.yaml", metavar="FILE",
                   help="the UAV agent's YAML (default: configs/uav.yaml)")
    d.add_argument("--ugv-config", type=config_file, default="ugv.yaml", metavar="FILE",
                   help="the UGV agent's YAML (default: configs/ugv.yaml)")
    d.set_defaults(func=run_soak)


# ------------------------------------------------------------------------------------ pure parts


def rss_mb(pid: int) -> float | None:
    """Resident set size of ``pid`` (MB), None if it is gone."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError):
        return None
    return None


def growth_fit(t_s, rss, warmup_s: float, min_growth_mb: float = DEFAULT_MIN_GROWTH_MB) -> dict:
    """Least-squares RSS(t) after ``warmup_s``: slope (MB/h) with its 95 % interval, the residuals'
    standard deviation (MB), the fitted growth over the span (MB) and ``beyond_noise`` (module
    docstring). Fewer than 3 samples: no verdict (beyond_noise None)."""
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(rss, dtype=float)
    keep = t >= t[0] + warmup_s if t.size else t.astype(bool)
    t, y = t[keep], y[keep]
    out = {"samples": int(t.size), "first_mb": float(y[0]) if y.size else None,
           "last_mb": float(y[-1]) if y.size else None, "max_mb": float(y.max()) if y.size else None}
    if t.size < 3 or t[-1] - t[0] <= 0:
        return {**out, "slope_mb_h": None, "slope_ci95_mb_h": None, "residual_sd_mb": None, "growth_mb": None,
                "beyond_noise": None, "fit_t0_s": None, "intercept_mb": None}
    th = (t - t[0]) / 3600.0
    A = np.stack([np.ones_like(th), th], axis=1)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    resid = y - A @ coef
    dof = max(t.size - 2, 1)
    s2 = float(resid @ resid) / dof
    var_slope = s2 / float(((th - th.mean()) ** 2).sum()) if th.size > 1 else math.inf
    se = math.sqrt(var_slope) if math.isfinite(var_slope) else math.inf
    z = 1.96 if dof > 30 else _t95(dof)
    slope = float(coef[1])
    lo, hi = slope - z * se, slope + z * se
    growth = slope * float(th[-1])
    sd = math.sqrt(s2)
    beyond = bool(lo > 0.0 and growth > max(3.0 * sd, min_growth_mb))
    return {**out, "slope_mb_h": slope, "slope_ci95_mb_h": [lo, hi], "residual_sd_mb": sd, "growth_mb": growth,
            "beyond_noise": beyond, "fit_t0_s": float(t[0]), "intercept_mb": float(coef[0])}


def _t95(dof: int) -> float:
    """Two-sided 95 % Student t quantile (scipy's)."""
    from scipy.stats import t

    return float(t.ppf(0.975, dof))


class GapAccumulator:
    """Setpoint gaps as they arrive, in bounded memory (a soak's own record must not be what grows):
    a histogram of ``GAP_BIN_MS`` bins up to ``GAP_MAX_MS`` (beyond: the last bin), the exact max,
    runs of reports above the limit, and the longest gap per second of the run for the plot."""

    def __init__(self, limit_ms: float):
        self.limit_ms = float(limit_ms)
        self.hist = np.zeros(int(GAP_MAX_MS / GAP_BIN_MS) + 1, dtype=np.int64)
        self.reports = 0
        self.max_ms: float | None = None
        self.events = 0
        self._over = False
        self.per_second: dict[int, float] = {}  # whole second of t_s -> longest gap (ms) in it

    def add(self, gap_s: float, t_s: float = 0.0) -> None:
        g = 1e3 * float(gap_s)
        if not math.isfinite(g):
            return
        self.reports += 1
        self.hist[min(int(max(g, 0.0) / GAP_BIN_MS), self.hist.size - 1)] += 1
        self.max_ms = g if self.max_ms is None else max(self.max_ms, g)
        over = g > self.limit_ms
        self.events += int(over and not self._over)
        self._over = over
        k = int(math.floor(t_s))
        self.per_second[k] = max(self.per_second.get(k, 0.0), g)

    def percentile_ms(self, q: float) -> float | None:
        """The q-th percentile (0-100), as the upper edge of its bin (ms; at most ``GAP_BIN_MS`` high)."""
        if not self.reports:
            return None
        i = int(np.searchsorted(np.cumsum(self.hist), q / 100.0 * self.reports))
        return min((i + 1) * GAP_BIN_MS, self.max_ms)

    def summary(self) -> dict:
        """max, p99.9 / p99 (ms) of the reported gaps and the number of runs of reports above the limit."""
        return {"reports": self.reports, "max_ms": self.max_ms, "p999_ms": self.percentile_ms(99.9),
                "p99_ms": self.percentile_ms(99.0), "events_over_limit": self.events, "limit_ms": self.limit_ms,
                "bin_ms": GAP_BIN_MS}


def gap_stats(gaps_s, limit_ms: float) -> dict:
    """``GapAccumulator.summary`` of a sequence of gaps (s)."""
    acc = GapAccumulator(limit_ms)
    for g in gaps_s:
        acc.add(g)
    return acc.summary()


def repeated_scenario(path, minutes: float, out: Path) -> Path:
    """``path``'s scripted UGV profile repeated to last the soak (plus ``MARGIN_S``)."""
    import yaml

    from common.config import REPO_ROOT

    p = Path(path)
    data = yaml.safe_load((p if p.exists() else REPO_ROOT / p).read_text())
    cmds = data["ugv_motion"]["commands"]
    period = float(data["duration_s"])
    total = 60.0 * minutes + MARGIN_S + 60.0
    rep = []
    k = 0
    while k * period < total:
        rep += [{**c, "t_s": c["t_s"] + k * period} for c in cmds]
        k += 1
    data["ugv_motion"]["commands"] = rep
    data["duration_s"] = k * period
    data["name"] = f"{data.get('name', 'scenario')}_soak"
    target = out / "scenario.yaml"
    target.write_text(yaml.safe_dump(data, sort_keys=False))
    return target


# ------------------------------------------------------------------------------------ the run


class _Collector:
    """Listener of the observer: the truth's gap reports, the agent's phase (kept small)."""

    def __init__(self, gap_limit_ms: float):
        self.gaps = GapAccumulator(gap_limit_ms)
        self.phase = ""
        self.estimates = 0
        self.visible = 0
        self.truth = 0
        self.lock = threading.Lock()
        self.last_status = None
        self.agent_gaps: list[float] = []

    def __call__(self, kind: str, msg) -> None:
        with self.lock:
            if kind == "truth":
                self.truth += 1
                self.visible += int(msg.visible)
                if self.phase == "follow":
                    self.gaps.add(msg.offboard_setpoint_gap_max_s, msg.stamp_s)
            elif kind == "estimates":
                self.estimates += 1
                self.phase = msg.phase
            elif kind == "statuses":
                self.last_status = msg
                if self.phase == "follow" and "setpoint_gap_recent_ms" in msg.counters:
                    self.agent_gaps.append(1e-3 * msg.counters["setpoint_gap_recent_ms"])


def run_soak(args) -> int:
    from experiments.interrupt import Interrupted, stop_on_signals
    from experiments.loopback import LoopbackFlight

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    scenario = args.scenario or repeated_scenario(DEFAULT_SCENARIO, args.minutes, out)
    duration_s = 60.0 * args.minutes
    period = min(args.sample_s, max(0.1, duration_s / MIN_SAMPLES))
    col = _Collector(args.gap_ms)
    flight = LoopbackFlight(scenario, args.uav_config, args.ugv_config, log_dir=out / "logs", keep=False,
                            listeners=[col])
    samples: dict[str, list[tuple[float, float]]] = {}
    result: dict = {"minutes": args.minutes, "scenario": str(scenario), "sample_s": period}
    interrupted = None
    with stop_on_signals():
        try:
            print(f"copa soak: starting the loopback demo (logs in {flight.log_dir})", flush=True)
            flight.start()
            if not flight.wait_phase("follow", START_TIMEOUT_S):
                result["status"] = f"failed: the UAV agent did not reach 'follow' (phase '{flight.phase() or 'none'}')"
            else:
                print(f"copa soak: following for {args.minutes:g} min", flush=True)
                t0 = time.monotonic()
                next_print = t0 + 60.0
                pids = {**flight.pids(), "demo": os.getpid()}
                while True:
                    now = time.monotonic()
                    for name, pid in pids.items():
                        v = rss_mb(pid)
                        if v is not None:
                            samples.setdefault(name, []).append((now - t0, v))
                    if now - t0 >= duration_s:
                        result["status"] = "ok"
                        break
                    if not all(flight.alive(n) for n in flight.procs) or col.phase != "follow":
                        result["status"] = (f"failed after {now - t0:.0f} s: phase '{col.phase}', "
                                            f"alive {[n for n in flight.procs if flight.alive(n)]}")
                        break
                    if now >= next_print:
                        next_print += 60.0
                        print(f"copa soak: {(now - t0) / 60:.0f} min, RSS " + ", ".join(
                            f"{n} {s[-1][1]:.0f} MB" for n, s in samples.items()), flush=True)
                    time.sleep(max(0.0, t0 + (len(samples.get('uav', [])) * period) - time.monotonic()))
                result["followed_s"] = time.monotonic() - t0
        except Interrupted as stop:
            interrupted = stop
            result["status"] = f"interrupted by {stop.signame}"
        finally:
            result["exit_codes"] = flight.stop()
    warmup = min(WARMUP_MAX_S, WARMUP_FRACTION * result.get("followed_s", 0.0))
    result["warmup_s"] = warmup
    result["memory"] = {n: growth_fit([t for t, _ in s], [v for _, v in s], warmup, args.min_growth_mb)
                        for n, s in samples.items()}
    result["min_growth_mb"] = args.min_growth_mb
    with col.lock:
        ag = 1e3 * np.asarray(col.agent_gaps[1:], dtype=float)  # the first covers the time before following
        result["setpoint_gaps"] = {
            "agent": {"statuses": int(ag.size), "max_ms": float(ag.max()) if ag.size else None,
                      "events_over_limit": int((ag > args.gap_ms).sum()), "limit_ms": args.gap_ms},
            "vehicle": col.gaps.summary()}
        result["visibility_rate"] = col.visible / col.truth if col.truth else None
        last = col.last_status
    if last is not None:
        result["uav_counters"] = {k: last.counters.get(k) for k in (
            "pipeline_nonfinite_setpoints", "overruns", "loop_stalls", "setpoint_max_gap_ms", "estimator_resets",
            "publish_errors") if k in last.counters}
    growth_bad = [n for n, m in result["memory"].items() if m["beyond_noise"]]
    gap_bad = result["setpoint_gaps"]["agent"]["events_over_limit"] > 0
    result["targets"] = {"memory_within_noise": not growth_bad, "growing": growth_bad,
                         "no_gap_over_limit": not gap_bad}
    (out / "soak.json").write_text(json.dumps(result, indent=2, default=str) + "\n")
    try:
        plot(samples, result, col.gaps.per_second, out / "soak.png")
    except Exception as err:  # noqa: BLE001 - the figures are in the JSON either way
        print(f"copa soak: no plot ({err})", file=sys.stderr)
    _print(result)
    if interrupted is not None:
        return interrupted.exit_code
    return 0 if result.get("status") == "ok" and not growth_bad and not gap_bad else 1


def plot(samples: dict, result: dict, gaps_per_second: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7), constrained_layout=True)
    for name, s in samples.items():
        t = np.array([x for x, _ in s])
        y = np.array([v for _, v in s])
        m = result["memory"][name]
        base = m["intercept_mb"] if m["intercept_mb"] is not None else y[0]
        line, = ax1.plot(t / 60.0, y - base, label=f"{name} ({base:.0f} MB)")
        if m["slope_mb_h"] is not None:
            tw = t[t >= m["fit_t0_s"]]
            ax1.plot(tw / 60.0, m["slope_mb_h"] * (tw - tw[0]) / 3600.0, "--", color=line.get_color(),
                     label=f"{name} fit {m['slope_mb_h']:+.1f} MB/h{' GROWING' if m['beyond_noise'] else ''}")
    ax1.axvline(result["warmup_s"] / 60.0, color="grey", lw=0.8)
    ax1.set_xlabel("following (min); grey: end of the warm-up")
    ax1.set_ylabel("RSS - fitted start (MB)")
    ax1.legend(fontsize=8, ncol=2)
    ax1.set_title(f"copa soak {result['minutes']:g} min: resident memory per process")
    if gaps_per_second:
        t = np.array(sorted(gaps_per_second), dtype=float)
        ax2.plot((t - t[0]) / 60.0, [gaps_per_second[int(k)] for k in t], ".", ms=2)
    ax2.axhline(result["setpoint_gaps"]["vehicle"]["limit_ms"], color="r", lw=0.8)
    ax2.set_xlabel("following (min)")
    ax2.set_ylabel("longest setpoint gap per second (ms)")
    ax2.set_title("setpoints as the vehicle received them")
    ax2.set_yscale("log")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _print(r: dict) -> None:
    print(f"status      {r.get('status')}  (followed {r.get('followed_s', 0) / 60:.1f} min)")
    for n, m in r["memory"].items():
        s = m["slope_mb_h"]
        ci = m["slope_ci95_mb_h"]
        print(f"RSS {n:<8} {m['first_mb'] or 0:.0f} -> {m['last_mb'] or 0:.0f} MB, "
              + ("no fit" if s is None else f"{s:+.1f} MB/h (95% {ci[0]:+.1f}..{ci[1]:+.1f}), "
                                             f"{'GROWING' if m['beyond_noise'] else 'within noise'}"))
    a, v = r["setpoint_gaps"]["agent"], r["setpoint_gaps"]["vehicle"]
    print(f"setpoint gaps as sent: max {a['max_ms']} ms, {a['events_over_limit']} status intervals over "
          f"{a['limit_ms']:g} ms; as received: max {v['max_ms']} ms, p99.9 {v['p999_ms']} ms, "
          f"{v['events_over_limit']} over {v['limit_ms']:g} ms")
