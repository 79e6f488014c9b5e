"""The paper's reported numbers, printed beside ours in the reports."""

COMPARE = {
    # 30 randomized trials, circular relative tracking (Fig. outcome breakdown, scatter medians).
    "copa": {"successes": 30, "median_image_distance_px": 9.0},
    "coni": {"successes": 2, "median_image_distance_px": 303.0},
    "coni-poi": {"successes": 0, "median_image_distance_px": 303.0},
    "coni-pid": {"successes": 10, "median_image_distance_px": 71.0},
}
# The paper's text also says "Compared with CoNi-PID, COPA completes three additional trials"
# (27/30), contradicting the outcome breakdown's 10 successes; reports quote the breakdown.
COMPARE_NOTES = ["Paper, CoNi-PID: the outcome breakdown gives 10 successes; its RMSE paragraph implies 27."]

# Table "Quantitative performance comparison": (rmse_m, visibility_%, mean_px, std_px); None = Out-of-Range.
FIGURE8 = {
    ("standard", "small"): {
        "coni": (0.65, 97.1, 144.0, 85.2), "coni-poi": (1.07, 97.1, 143.7, 82.4),
        "coni-pid": (0.34, 99.1, 63.1, 66.5), "copa": (0.33, 100.0, 29.9, 31.8),
    },
    ("standard", "medium"): {
        "coni": (0.65, 83.0, 209.8, 124.5), "coni-poi": (1.12, 92.0, 199.8, 116.5),
        "coni-pid": (0.38, 97.9, 63.0, 64.7), "copa": (0.37, 100.0, 27.3, 26.6),
    },
    ("standard", "large"): {
        "coni": None, "coni-poi": (1.23, 72.1, 268.3, 153.1),
        "coni-pid": (0.39, 97.5, 64.4, 61.1), "copa": (0.39, 100.0, 31.4, 36.4),
    },
    ("eccentric", "small"): {
        "coni": (0.66, 98.6, 125.6, 70.7), "coni-poi": (1.08, 98.2, 126.1, 71.9),
        "coni-pid": (0.36, 97.6, 81.0, 71.8), "copa": (0.35, 100.0, 25.4, 23.9),
    },
    ("eccentric", "medium"): {
        "coni": None, "coni-poi": (1.11, 94.4, 187.1, 101.7),
        "coni-pid": None, "copa": (0.46, 100.0, 32.8, 34.7),
    },
    ("eccentric", "large"): {
        "coni": None, "coni-poi": (1.22, 80.3, 257.7, 135.9),
        "coni-pid": None, "copa": (0.37, 100.0, 27.0, 33.3),
    },
}

METHOD_LABELS = {"copa": "COPA", "coni": "CoNi", "coni-poi": "CoNi-POI", "coni-pid": "CoNi-PID"}

# Real-world gimbal-compensation test (Fig. realworld_exp1), from the text: "Case (b) raises
# omega_rel from 0.5 to 0.9 rad/s; (c) also raises omega_ugv from 0.5 to 0.8 rad/s, producing 43 deg
# body pitch and an 83 deg gimbal angle; and (d) raises r_rel from 1 to 1.8 m, producing 33 deg pitch
# and again an 83 deg gimbal angle. [...] no vertical-FOV exit is observed in the four tested
# conditions." Case (a) is the base: omega_ugv 0.5, omega_rel 0.5, r_rel 1 m. The paper gives
# neither r_ugv (nor the UGV's speed) nor the flight height nor the directions of rotation.
GIMBAL_CONDITIONS = {
    "a": {"omega_ugv_rad_s": 0.5, "omega_rel_rad_s": 0.5, "r_rel_m": 1.0},
    "b": {"omega_ugv_rad_s": 0.5, "omega_rel_rad_s": 0.9, "r_rel_m": 1.0},
    "c": {"omega_ugv_rad_s": 0.8, "omega_rel_rad_s": 0.9, "r_rel_m": 1.0},
    "d": {"omega_ugv_rad_s": 0.8, "omega_rel_rad_s": 0.9, "r_rel_m": 1.8},
}
# what the paper reports per condition (None: not given); every condition: no vertical-FOV exit
GIMBAL_PAPER = {
    "a": {"peak_pitch_deg": None, "gimbal_peak_deg": None, "vfov_exits": 0},
    "b": {"peak_pitch_deg": None, "gimbal_peak_deg": None, "vfov_exits": 0},
    "c": {"peak_pitch_deg": 43.0, "gimbal_peak_deg": 83.0, "vfov_exits": 0},
    "d": {"peak_pitch_deg": 33.0, "gimbal_peak_deg": 83.0, "vfov_exits": 0},
}
