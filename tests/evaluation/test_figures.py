"""Figure colours and layout (figures are inspected through matplotlib, not by pixels)."""

import numpy as np

from perceptive_biped.evaluation import figures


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


def test_denoise_bars_of_several_students_stand_side_by_side(tmp_path, monkeypatch):
    captured = {}

    def keep(fig, out_dir, stem):
        captured[stem] = fig
        return []

    monkeypatch.setattr(figures, "_save", keep)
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
    figures._plt().close("all")
