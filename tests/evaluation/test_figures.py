"""Figure colours and layout (figures are inspected through matplotlib, not by pixels)."""

import numpy as np
import pytest

from perceptive_biped.evaluation import figures


@pytest.fixture
def captured(monkeypatch):
    """Figures by file stem, kept open instead of saved; closed after the test, passed or not."""
    figs = {}

    def keep(fig, out_dir, stem):
        figs[stem] = fig
        return []

    monkeypatch.setattr(figures, "_save", keep)
    yield figs
    figures._plt().close("all")


def test_untagged_policies_keep_the_default_colour_cycle():
    assert figures.policy_colours(["teacher", "student", "baseline"]) == {"teacher": "C0", "student": "C1", "baseline": "C2"}


def test_stages_of_one_policy_share_a_hue_and_darken():
    names = ["teacher 2.44M", "student 2.44M", "teacher 4.65M", "student 4.65M", "teacher 6.88M", "student 6.88M"]
    colours = figures.policy_colours(names)
    assert len({tuple(c) for c in colours.values()}) == len(names)
    for family in ("teacher", "student"):
        stages = [np.asarray(colours[f"{family} {tag}"][:3]) for tag in ("2.44M", "4.65M", "6.88M")]
        brightness = [float(rgb.sum()) for rgb in stages]
        assert brightness[0] > brightness[1] > brightness[2]  # later stages darker
        hue_order = [tuple(np.argsort(rgb)) for rgb in stages]  # same hue: the same channel dominates
        assert hue_order[0][-1] == hue_order[1][-1] == hue_order[2][-1]
    assert np.argmax(colours["teacher 2.44M"][:3]) != np.argmax(colours["student 2.44M"][:3])


def test_denoise_bars_of_several_students_stand_side_by_side(tmp_path, captured):
    trace = {"noisy": [0.0, 0.1], "clean": [0.0, 0.0], "reconstruction": [0.0, 0.05]}
    result = {
        "experiment": "denoise",
        "results": [],
        "denoise": {
            name: {"trace_left_foot_forward_point": trace, "error_per_mode_m": {"nominal": e, "offset": 2 * e, "noisy": 3 * e}}
            for name, e in (("student 2.44M", 0.03), ("student 4.65M", 0.02))
        },
    }
    figures.plot_experiment(result, tmp_path)
    bars = captured["denoise"].axes[1].patches
    assert len(bars) == 6
    lefts = sorted(round(bar.get_x(), 6) for bar in bars)
    assert len(set(lefts)) == 6  # no bar hides another
    heights = sorted(round(bar.get_height(), 6) for bar in bars)
    assert heights == sorted([0.03, 0.06, 0.09, 0.02, 0.04, 0.06])


def test_the_terrain_legend_sits_right_of_the_panels_and_the_labels_read_as_words(tmp_path, captured):
    rows = [
        {"policy": policy, "condition": terrain, "success_rate": 0.9, "success_sem": 0.03, "mean_speed": 0.8, "speed_sem": 0.01,
         "mean_abs_torque": 21.0, "torque_sem": 0.3}
        for policy in ("teacher 34M", "teacher 38M", "student 34M", "student 38M", "baseline 34M", "baseline 38M")
        for terrain in ("hills", "quantized_hills")
    ]
    figures.plot_experiment({"experiment": "terrain", "results": rows}, tmp_path)
    fig = captured["terrain"]
    fig.canvas.draw()
    first, last = fig.axes[0], fig.axes[-1]
    assert first.get_legend() is None and last.get_legend() is not None
    legend_box = last.get_legend().get_window_extent()
    assert legend_box.x0 > last.get_window_extent().x1  # outside the panel, so it hides no bar
    assert [label.get_text() for label in first.get_xticklabels()] == ["hills", "quantized hills"]
