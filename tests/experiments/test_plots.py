"""The compare figures' logic: which trials the raincloud pairs, crashes in the outcome bars."""

import matplotlib

matplotlib.use("Agg")

import pytest  # noqa: E402

from experiments import plots  # noqa: E402

METHODS = ["copa", "coni", "coni-poi", "coni-pid"]


def rows_of(outcomes: dict[str, list[str]]) -> list[dict]:
    return [{"method": m, "trial": j, "outcome": o, "rmse_m": 0.1 + 0.01 * j + 0.1 * i}
            for i, (m, outs) in enumerate(outcomes.items()) for j, o in enumerate(outs)]


ROWS = rows_of({
    "copa":     ["success", "success", "out_of_fov", "success", "failed", "success"],
    "coni":     ["out_of_range", "success", "out_of_range", "failed", "out_of_range", "out_of_fov"],
    "coni-poi": ["success", "success", "success", "success", "success", "success"],
    "coni-pid": ["failed", "out_of_range", "success", "out_of_fov", "success", "out_of_range"],
})


def test_raincloud_pairs_exactly_the_trials_a_baseline_failed_and_copa_succeeded(tmp_path):
    pairs = plots.failed_pairs(ROWS, METHODS)
    # coni: 0 (OOR, copa ok), 3 (crash, copa ok); not 2 (copa Out-of-FOV) nor 4 (copa crashed);
    # coni-pid: 0 (crash), 1 (OOR), 5 (OOR); coni-poi never failed
    assert pairs == [("coni", 0), ("coni", 3), ("coni-pid", 0), ("coni-pid", 1), ("coni-pid", 5)]
    assert plots.failed_pairs(ROWS, METHODS, reference="coni-poi") == [
        ("copa", 4), ("coni", 0), ("coni", 2), ("coni", 3), ("coni", 4), ("coni-pid", 0), ("coni-pid", 1), ("coni-pid", 5)]

    import matplotlib.pyplot as plt

    drawn = []
    real_plot = plt.Axes.plot

    def spy(self, *args, **kw):
        drawn.append(kw.get("ls"))
        return real_plot(self, *args, **kw)

    plt.Axes.plot = spy
    try:
        plots.rmse_distribution(ROWS, METHODS, tmp_path / "rmse.png")
    finally:
        plt.Axes.plot = real_plot
    assert drawn.count(":") == len(pairs)  # one dotted line per pair, none for the other trials
    assert (tmp_path / "rmse.png").stat().st_size > 10_000


def test_outcome_bars_stack_crashes_as_their_own_category(tmp_path):
    summary = {m: {"successes": 3, "out_of_fov": 1, "out_of_range": 1, "failed": 2} for m in METHODS[:2]}
    import matplotlib.pyplot as plt

    heights = []
    real_bar = plt.Axes.bar

    def spy(self, x, height, *args, **kw):
        heights.append((kw.get("label"), list(height)))
        return real_bar(self, x, height, *args, **kw)

    plt.Axes.bar = spy
    try:
        plots.outcome_bars(summary, METHODS[:2], tmp_path / "o.png")
    finally:
        plt.Axes.bar = real_bar
    assert dict(heights)["failed (crash)"] == [2, 2]
    assert [label for label, _ in heights] == ["success", "Out-of-FOV", "Out-of-Range", "failed (crash)"]


@pytest.mark.parametrize("outcome", ["out_of_range", "failed"])
def test_a_failed_pair_needs_copa_to_have_flown_that_trial(outcome):
    rows = [{"method": "coni", "trial": 7, "outcome": outcome, "rmse_m": 1.0}]
    assert plots.failed_pairs(rows, ["copa", "coni"]) == []
