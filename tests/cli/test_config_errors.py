"""Mistakes in the files the commands I own read (configs/ugv.yaml's schema, scenarios, the
vehicle, certificates) and in their combinations with options: one line naming the field, exit
code 2, never a traceback, never a silent run."""


from sim.loopback import make_test_pki

UGV_BASE = "robot_id: ugv1\nvehicle_config: vehicle.yaml\n"
BAD_UGV = {
    "stale_after_s: .inf": ("stale_after_s: .inf\n", "stale_after_s"),
    "publish_rate_hz: .nan": ("publish_rate_hz: .nan\n", "publish_rate_hz"),
    "publish_rate_hz: -50": ("publish_rate_hz: -50\n", "publish_rate_hz"),
    "status_period_s: text": ("status_period_s: soon\n", "status_period_s"),
    "unknown field": ("publish_rat_hz: 50\n", "publish_rat_hz"),
    "odometry.max_gap_s: 0": ("odometry:\n  max_gap_s: 0\n", "odometry.max_gap_s"),
    "plausibility.speed_margin: 0.5": ("plausibility:\n  speed_margin: 0.5\n", "plausibility.speed_margin"),
    "encoder board_rate_hz: .inf": ("encoder:\n  kind: serial\n  board_rate_hz: .inf\n", "board_rate_hz"),
    "robot_id a/b": ("robot_id: a/b\n", "robot_id"),
    "listen on 0.0.0.0": ("transport:\n  listen: [tls/0.0.0.0:7447]\n", "binds every interface"),
    "tcp endpoint": ("transport:\n  connect: [tcp/127.0.0.1:7446]\n", "tls"),
    "multicast on": ("transport:\n  multicast_scouting: true\n", "multicast_scouting"),
    "security off on a network": ("transport:\n  security: {enabled: false}\n  connect: [tcp/10.0.0.2:7447]\n",
                                  "only on loopback"),
    "mtls off": ("transport:\n  security: {mtls: false}\n", "mtls"),
    "missing vehicle file": ("vehicle_config: no-such-vehicle.yaml\n", "no-such-vehicle.yaml"),
    "not YAML": ("robot_id: [unclosed\n", "malformed YAML"),
    "subscription window .inf": ("transport:\n  subscription:\n    max_stamp_future_s: .inf\n", "max_stamp_future_s"),
}


def test_bad_agent_configs(tmp_path, copa_batch):
    pki = make_test_pki(tmp_path / "pki", "default")
    cases = {}
    for name, (text, _) in BAD_UGV.items():
        f = tmp_path / f"{abs(hash(name))}.yaml"
        f.write_text(UGV_BASE.replace("robot_id: ugv1\n", "") + text if text.startswith("robot_id") else UGV_BASE + text)
        cases[name] = ["ugv", "--config", str(f), "--pki", str(pki), "--duration", "0.2"]
    (tmp_path / "vehicle.yaml").write_text("ugv:\n  wheel_radius_m: .nan\n")
    f = tmp_path / "uses-bad-vehicle.yaml"
    f.write_text(UGV_BASE)
    cases["vehicle wheel_radius_m .nan"] = ["ugv", "--config", str(f), "--pki", str(pki), "--duration", "0.2"]
    res = copa_batch(cases)
    expect = {name: field for name, (_, field) in BAD_UGV.items()} | {"vehicle wheel_radius_m .nan": "wheel_radius_m"}
    for name, field in expect.items():
        r = res[name]
        assert r["rc"] == 2 and not r["timed_out"], (name, r)
        assert "Traceback" not in r["stderr"] and field in r["stderr"], (name, r["stderr"])
        lines = [ln for ln in r["stderr"].splitlines() if ln.startswith("copa ugv:")]
        assert len(lines) == 1, (name, r["stderr"])


def test_bad_scenario_sim_config_and_identity(tmp_path, copa_batch):
    pki = make_test_pki(tmp_path / "pki", "default")
    scen = tmp_path / "s.yaml"
    scen.write_text("duration_s: .inf\n")
    sim = tmp_path / "sim.yaml"
    sim.write_text("rates:\n  ugv_motion_hz: -1\n")
    base = ["sim", "ugv", "--pki", str(pki), "--duration", "0.2"]
    res = copa_batch({
        "scenario": base + ["--scenario", str(scen)],
        "sim config": base + ["--scenario", "scenarios/random.yaml", "--sim-config", str(sim)],
        "unknown identity": base + ["--scenario", "scenarios/random.yaml", "--identity", "sim/sim9"],
        "ugv overrides": ["ugv", "--pki", str(pki), "--listen", "tls/0.0.0.0:7447", "--duration", "0.2"],
    })
    for name, field in (("scenario", "duration_s"), ("sim config", "ugv_motion_hz"),
                        ("unknown identity", "sim-sim9.pem"), ("ugv overrides", "binds every interface")):
        r = res[name]
        assert r["rc"] == 2 and "Traceback" not in r["stderr"] and field in r["stderr"], (name, r)
