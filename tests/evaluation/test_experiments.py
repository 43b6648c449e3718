"""Experiments, figures, report, play and their errors."""

import json

import imageio.v2 as imageio
import numpy as np
import pytest

from perceptive_biped.evaluation.episodes import EpisodeResults
from perceptive_biped.evaluation.experiments import EXPERIMENTS, command_profile, load_results, parse_experiments, run_experiment, write_outputs
from perceptive_biped.evaluation.play import play
from perceptive_biped.evaluation.policies import load_eval_policy
from perceptive_biped.evaluation.report import write_report
from perceptive_biped.training.checkpoint import CheckpointError


def test_summary_means_and_standard_errors_match_hand_computation():
    results = EpisodeResults(
        success=np.array([True, False, True, True]),
        passed=np.array([True, False, False, True]),
        mean_speed=np.array([1.0, 0.2, 0.6, 0.8]),
        mean_abs_torque=np.array([10.0, 20.0, 30.0, 40.0]),
        length_steps=np.array([300, 50, 300, 300]),
    )
    summary = results.summary()
    assert summary["success_rate"] == 0.75 and summary["pass_rate"] == 0.5
    assert summary["success_sem"] == pytest.approx(np.std([1, 0, 1, 1], ddof=1) / 2)
    assert summary["speed_sem"] == pytest.approx(np.std([1.0, 0.2, 0.6, 0.8], ddof=1) / 2)
    assert summary["mean_abs_torque"] == 25.0 and summary["torque_sem"] == pytest.approx(np.std([10, 20, 30, 40], ddof=1) / 2)


def test_command_profiles_follow_the_paper():
    vx, wz = command_profile("v_x"), command_profile("omega_z")
    assert vx[49, 0] == 0 and vx[50, 0] == 1 and vx[179, 0] == 1 and vx[180, 0] == -1 and vx[250, 0] == 0
    assert wz[149, 2] == 1 and wz[150, 2] == -1 and wz[249, 2] == -1 and wz[250, 2] == 0 and not vx[:, 1:].any()


def test_experiments_write_rows_figures_and_report(tmp_path, monkeypatch):
    bars = []

    class RecordingBar:  # stands in for tqdm: the bar's total must be the conditions actually run
        def __init__(self, total, **kwargs):
            self.total, self.n = total, 0
            bars.append(self)

        def update(self, n=1):
            self.n += n

        def close(self):
            pass

    monkeypatch.setattr("tqdm.tqdm", RecordingBar)
    policies = [load_eval_policy("zero"), load_eval_policy("random")]
    results = {}
    for name in ("step", "command"):
        results[name] = run_experiment(name, policies, episodes=2)
        assert bars[-1].n == bars[-1].total == len(results[name]["results"])
        paths = write_outputs(results[name], tmp_path)
        assert all(p.stat().st_size > 0 for p in paths) and {p.suffix for p in paths} == {".json", ".csv", ".png", ".svg"}
    rows = json.loads((tmp_path / "step.json").read_text())["results"]
    assert len(rows) == 2 * 10 and {r["policy"] for r in rows} == {"zero", "random"}
    for row in rows:
        assert row["episodes"] == 2 and isinstance(row["condition"], float)
        for key in ("success_rate", "success_sem", "pass_rate", "pass_sem", "mean_speed", "speed_sem", "mean_abs_torque", "torque_sem"):
            assert key in row
    command = json.loads((tmp_path / "command.json").read_text())["results"][0]
    assert len(command["commanded"]) == len(command["actual_mean"]) == 300
    report = write_report(results, tmp_path)
    text = report.read_text()
    assert "![step](step.png)" in text and "30 cm" in text
    # a suite split over processes: the report assembled from the JSON files is the same
    assert load_results(tmp_path) == json.loads(json.dumps(results))
    assert write_report(load_results(tmp_path), tmp_path).read_text() == text


def test_experiment_lists_parse_in_suite_order_and_reject_unknown_names():
    assert parse_experiments("all") == EXPERIMENTS
    assert parse_experiments("trench, terrain") == ("terrain", "trench")
    with pytest.raises(ValueError, match=r"unknown experiment\(s\) \['jump'\]"):
        parse_experiments("step,jump")
    with pytest.raises(ValueError, match="unknown experiment"):
        parse_experiments(" , ")


def test_bad_inputs_fail_before_simulating(tmp_path):
    with pytest.raises(ValueError, match="unknown experiment"):
        run_experiment("jump", [load_eval_policy("zero")])
    with pytest.raises(CheckpointError, match="neither"):
        load_eval_policy(tmp_path / "missing")
    with pytest.raises(ValueError, match="unknown terrain"):
        play("zero", terrain="lava", video=tmp_path / "x.mp4")


def test_play_writes_a_video_with_the_expected_frames_and_a_filmstrip(tmp_path):
    try:
        result = play("zero", "step", tmp_path / "walk.mp4", tmp_path / "strip.png", steps=12, show_heights=True)
    except Exception as err:  # no OpenGL backend
        pytest.skip(f"offscreen rendering unavailable: {err}")
    assert result["frames"] == 12
    reader = imageio.get_reader(tmp_path / "walk.mp4")
    assert sum(1 for _ in reader) == 12
    strip = imageio.imread(tmp_path / "strip.png")
    assert strip.shape == (480, 6 * 640, 3)
    sparse = play("zero", "flat", tmp_path / "sparse.mp4", steps=12, frame_every=3, difficulty=0.0)
    assert (sparse["frames"], sparse["steps"]) == (4, 12) and sum(1 for _ in imageio.get_reader(tmp_path / "sparse.mp4")) == 4
    with pytest.raises(ValueError, match="frame_every must be >= 1"):
        play("zero", "flat", tmp_path / "x.mp4", frame_every=0)


def test_denoise_runs_for_a_student_and_reports_error_per_mode(tmp_path):
    from perceptive_biped.policies.student import StudentPolicy
    from perceptive_biped.training.checkpoint import save_checkpoint

    directory = save_checkpoint(tmp_path / "student", StudentPolicy().state_dict(), {"kind": "student", "epoch": 0})
    student = load_eval_policy(directory)
    assert student.kind == "student" and "noisy_heights" in student.groups
    result = run_experiment("denoise", [student, load_eval_policy("zero")], episodes=2)
    data = result["denoise"]["student"]
    assert set(data["error_per_mode_m"]) == {"nominal", "offset", "noisy"}
    assert all(v > 0 for v in data["error_per_mode_m"].values())
    trace = data["trace_left_foot_forward_point"]
    assert len(trace["noisy"]) == len(trace["clean"]) > 0
    paths = write_outputs(result, tmp_path / "out")
    assert any(p.name == "denoise.png" for p in paths)


def test_report_merges_separate_runs_side_by_side(tmp_path):
    from perceptive_biped.cli import ReportArgs, run_report

    together = run_experiment("step", [load_eval_policy("zero"), load_eval_policy("random")], episodes=2)
    for name in ("zero", "random"):
        write_outputs(run_experiment("step", [load_eval_policy(name)], episodes=2), tmp_path / name)
    report = run_report(ReportArgs(from_=(tmp_path / "zero", tmp_path / "random"), out=tmp_path / "merged"))
    merged = json.loads((tmp_path / "merged" / "step.json").read_text())
    assert merged["results"] == json.loads(json.dumps(together["results"]))
    assert (tmp_path / "merged" / "step.png").stat().st_size > 0 and "| random | 0.5 |" in report.read_text()
    with pytest.raises(SystemExit, match=r"policy \['zero'\] appears in more than one run"):
        run_report(ReportArgs(from_=(tmp_path / "zero", tmp_path / "merged"), out=tmp_path / "again"))
    with pytest.raises(SystemExit, match="no <experiment>.json"):
        run_report(ReportArgs(from_=(tmp_path / "nothing",), out=tmp_path / "again"))


def test_replace_and_rename_splice_a_re_evaluated_policy_into_a_merged_report(tmp_path):
    from perceptive_biped.cli import ReportArgs, run_report
    from perceptive_biped.evaluation.experiments import drop_policies

    both = [load_eval_policy("zero"), load_eval_policy("random")]
    for name in ("step", "terrain"):
        write_outputs(run_experiment(name, both, episodes=2), tmp_path / "old")
    new_zero = run_experiment("step", [load_eval_policy("zero")], episodes=2, seed=5)
    new_zero["seed"] = 0  # stands in for a re-run of the same seed whose rows differ
    write_outputs(new_zero, tmp_path / "new")
    # the re-evaluation is split by experiment: its terrain run is another directory
    write_outputs(json.loads((tmp_path / "old" / "terrain.json").read_text()), tmp_path / "new_terrain")
    old_text = (tmp_path / "old" / "step.json").read_text()
    sources = (tmp_path / "old", tmp_path / "new", tmp_path / "new_terrain")
    run_report(ReportArgs(from_=sources, replace=("zero", "random"), out=tmp_path / "merged"))
    assert (tmp_path / "old" / "step.json").read_text() == old_text  # the sources are untouched
    merged = json.loads((tmp_path / "merged" / "step.json").read_text())["results"]
    old = json.loads((tmp_path / "old" / "step.json").read_text())["results"]
    assert [r for r in merged if r["policy"] == "random"] == [r for r in old if r["policy"] == "random"]
    assert [r for r in merged if r["policy"] == "zero"] == json.loads(json.dumps(new_zero["results"]))
    terrain = json.loads((tmp_path / "merged" / "terrain.json").read_text())["results"]
    assert terrain == json.loads((tmp_path / "old" / "terrain.json").read_text())["results"]  # one copy of each row
    with pytest.raises(SystemExit, match=r"policy \['zero'\] appears in more than one run"):
        run_report(ReportArgs(from_=(tmp_path / "old", tmp_path / "new"), out=tmp_path / "again"))
    renamed = run_report(ReportArgs(from_=(tmp_path / "new",), rename=("zero=student",), out=tmp_path / "renamed"))
    assert {r["policy"] for r in json.loads((tmp_path / "renamed" / "step.json").read_text())["results"]} == {"student"}
    assert "| student |" in renamed.read_text()
    for bad in ("zero", "zero=", "walker=student"):
        with pytest.raises(SystemExit, match=r"--rename \["):
            run_report(ReportArgs(from_=(tmp_path / "new",), rename=(bad,), out=tmp_path / "again"))
    with pytest.raises(SystemExit, match=r"--replace \['walker'\]: no --from directory holds that policy; they hold \['random', 'zero'\]"):
        run_report(ReportArgs(from_=(tmp_path / "old", tmp_path / "new"), replace=("walker",), out=tmp_path / "again"))
    only_random = drop_policies(json.loads(json.dumps({"step": {"results": old}})), {"zero"})
    assert {r["policy"] for r in only_random["step"]["results"]} == {"random"}
    assert drop_policies({"step": {"results": [r for r in old if r["policy"] == "zero"]}}, {"zero"}) == {}
    with pytest.raises(ValueError, match=r"cannot drop \['x'\]"):
        drop_policies({"step": {"results": old}}, {"x"})


def test_headline_table_reads_the_papers_figures_from_the_rows():
    from perceptive_biped.evaluation.report import headline_table

    def row(policy, condition, success, passed=None):
        return {"policy": policy, "condition": condition, "success_rate": success, "pass_rate": passed}

    terrain = [row("a", name, s) for name, s in (("hills", 0.99), ("edges", 0.9), ("stairs", 0.5), ("flat", 1.0))]
    step = [row("a", h, s, s - 0.1) for h, s in ((0.1, 1.0), (0.2, 0.95), (0.25, 0.85), (0.3, 0.92))]
    lines = headline_table({"terrain": {"results": terrain}, "step": {"results": step}})
    table = {line.split(" | ")[0].lstrip("| "): line.split(" | ")[2].rstrip(" |") for line in lines if line.startswith("| ")}
    assert table["terrain experiment, lowest success but stairs"] == "0.90 (edges)"
    assert table["stairs success"] == "0.50"
    assert table["30 cm step success"] == "0.92 (pass 0.82)"
    assert table["largest step with every smaller one ≥ 0.90"] == "0.20 m"  # 0.25 m breaks the run
    assert table["16 cm stair descent success"] == "–"


def test_tags_put_two_evaluations_of_the_same_policy_side_by_side(tmp_path):
    from perceptive_biped.cli import ReportArgs, run_report
    from perceptive_biped.evaluation.experiments import tag_policies

    for stage in ("early", "late"):
        write_outputs(run_experiment("step", [load_eval_policy("zero")], episodes=2), tmp_path / stage)
    with pytest.raises(SystemExit, match=r"policy \['zero'\] appears in more than one run"):
        run_report(ReportArgs(from_=(tmp_path / "early", tmp_path / "late"), out=tmp_path / "merged"))
    report = run_report(ReportArgs(from_=(tmp_path / "early", tmp_path / "late"), tag=("2.4M", "4.6M"), out=tmp_path / "merged"))
    rows = json.loads((tmp_path / "merged" / "step.json").read_text())["results"]
    assert [r["policy"] for r in rows] == ["zero 2.4M"] * 10 + ["zero 4.6M"] * 10
    assert "| zero 4.6M | 0.3 |" in report.read_text()
    assert json.loads((tmp_path / "early" / "step.json").read_text())["results"][0]["policy"] == "zero"  # sources untouched
    with pytest.raises(SystemExit, match="--tag was given 1 time"):
        run_report(ReportArgs(from_=(tmp_path / "early", tmp_path / "late"), tag=("2.4M",), out=tmp_path / "again"))
    with pytest.raises(SystemExit, match="also a --from directory"):
        run_report(ReportArgs(from_=(tmp_path / "early",), tag=("x",), out=tmp_path / "early"))
    with pytest.raises(ValueError, match="tag ' ' is empty"):
        tag_policies({}, " ")
    denoise = {"denoise": {"results": [], "denoise": {"student": {"error_per_mode_m": {}}}}}
    assert set(tag_policies(denoise, "x")["denoise"]["denoise"]) == {"student x"}


def test_comparison_table_counts_conditions_and_standard_errors():
    from perceptive_biped.evaluation.report import comparison_pairs, comparison_table

    def row(policy, condition, success, sem):
        return {"policy": policy, "condition": condition, "success_rate": success, "success_sem": sem, "pass_rate": None}

    terrain = [row("student", "hills", 0.5, 0.03), row("baseline", "hills", 0.7, 0.04), row("student", "flat", 1.0, 0.0), row("baseline", "flat", 1.0, 0.0)]
    step = [row("student", 0.3, 0.9, 0.03), row("baseline", 0.3, 0.2, 0.04)]
    results = {"terrain": {"results": terrain}, "step": {"results": step}}
    assert comparison_pairs(results) == [("student", "baseline")]
    lines = comparison_table(results, "student", "baseline")
    assert "* terrain: student ahead of baseline in 0, level in 1, behind in 1 of 2 conditions; behind by more than 2 SE on hills." in lines
    assert "* step: student ahead of baseline in 1, level in 0, behind in 0 of 1 conditions." in lines
    step += [row("student", 0.35, 0.1, 0.03), row("baseline", 0.35, 0.5, 0.05)]
    assert "* step: student ahead of baseline in 1, level in 0, behind in 1 of 2 conditions; behind by more than 2 SE on 35 cm." in comparison_table(results, "student", "baseline")
    assert "| terrain | hills | 0.50 | 0.70 | -0.20 | -4.0 |" in lines  # −0.2 / √(0.03² + 0.04²)
    assert "| terrain | flat | 1.00 | 1.00 | +0.00 |  |" in lines
    assert "| step | 30 cm | 0.90 | 0.20 | +0.70 | +14.0 |" in lines
    tagged = {"step": {"results": [dict(r, policy=r["policy"] + " late") for r in step] + [row("student early", 0.3, 0.1, 0.01)]}}
    assert comparison_pairs(tagged) == [("student late", "baseline late")]
    assert comparison_table({"command": {"results": []}}, "student", "baseline") == []


def test_success_matrix_puts_policies_in_columns_in_percent():
    from perceptive_biped.evaluation.report import success_matrix

    def row(policy, condition, success, passed=None):
        return {"policy": policy, "condition": condition, "success_rate": success, "pass_rate": passed}

    results = {
        "terrain": {"results": [row("a", "hills", 0.41), row("b", "hills", 0.535)]},
        "step": {"results": [row("a", 0.15, 0.56, 0.5), row("b", 0.15, 0.83, 0.75), row("b", 0.2, 0.06, 0.05)]},
        "command": {"results": [row("a", "v_x", 0.0)]},
    }
    lines = success_matrix(results)
    assert lines[2] == "| experiment | condition | a | b |"
    assert "| terrain | hills | 41 | 54 |" in lines
    assert "| step | 15 cm | 56 (50) | 83 (75) |" in lines and "| step | 20 cm | – | 6 (5) |" in lines
    assert not any("v_x" in line for line in lines)
    assert success_matrix({}) == []


def test_a_run_directory_loads_its_latest_checkpoint(tiny_teacher):
    checkpoint = tiny_teacher()
    policy = load_eval_policy(checkpoint.parent.parent)
    assert policy.name == checkpoint.name and policy.kind == "teacher"
    with pytest.raises(CheckpointError):
        load_eval_policy(checkpoint.parent)  # checkpoints/ itself is neither


def test_a_teacher_that_reads_friction_runs_the_experiments_on_the_groups_it_reads(tiny_teacher):
    policy = load_eval_policy(tiny_teacher(name="friction_teacher", actor_privileged=("friction",)))
    assert policy.groups == ("proprioception", "friction", "heights")
    result = run_experiment("step", [policy], episodes=2)
    assert {row["condition"] for row in result["results"]} and all(0 <= row["success_rate"] <= 1 for row in result["results"])


def test_nominal_and_reference_dynamics_run_their_robots_and_do_not_merge_with_randomised_runs(tmp_path):
    from perceptive_biped.cli import EvaluateArgs, ReportArgs, run_evaluate, run_report
    from perceptive_biped.evaluation.experiments import merge_results

    zero = [load_eval_policy("zero")]
    nominal = run_experiment("terrain", zero, episodes=2, dynamics="nominal")
    randomized = run_experiment("terrain", zero, episodes=2)
    assert nominal["dynamics"] == "nominal" and randomized["dynamics"] == "randomized"
    # on flat ground nothing but the randomisation tells two episodes apart
    flat = {r["dynamics"]: next(row for row in r["results"] if row["condition"] == "flat") for r in (nominal, randomized)}
    assert flat["nominal"]["speed_sem"] == 0.0 < flat["randomized"]["speed_sem"]
    hills = {r["dynamics"]: next(row for row in r["results"] if row["condition"] == "hills") for r in (nominal, randomized)}
    assert hills["nominal"]["mean_speed"] != hills["randomized"]["mean_speed"]
    # the reference code's per-geom friction: the same mass and damping draws, other frictions
    reference = run_experiment("terrain", zero, episodes=2, dynamics="reference")
    assert reference["dynamics"] == "reference"
    flat["reference"] = next(row for row in reference["results"] if row["condition"] == "flat")
    assert flat["reference"]["mean_speed"] != flat["randomized"]["mean_speed"] and flat["reference"]["speed_sem"] > 0.0
    write_outputs(reference, tmp_path / "reference")
    report = run_report(ReportArgs(from_=(tmp_path / "reference",), out=tmp_path / "reference_report")).read_text()
    assert "friction drawn per geom" in report and "reference dynamics" in report
    with pytest.raises(ValueError, match=r"unknown dynamics 'light'; allowed: \('randomized', 'nominal', 'reference'\)"):
        run_experiment("terrain", zero, episodes=2, dynamics="light")
    renamed = json.loads(json.dumps(randomized).replace('"zero"', '"other"'))
    with pytest.raises(ValueError, match="cannot merge terrain results with dynamics nominal and randomized"):
        merge_results([{"terrain": nominal}, {"terrain": renamed}])
    older = {key: value for key, value in renamed.items() if key != "dynamics"}  # written before the option: randomised
    assert len(merge_results([{"terrain": randomized}, {"terrain": older}])["terrain"]["results"]) == 2 * len(randomized["results"])
    write_outputs(nominal, tmp_path / "nominal")
    report = run_report(ReportArgs(from_=(tmp_path / "nominal",), out=tmp_path / "merged")).read_text()
    assert "on the nominal robot" in report and "nominal dynamics" in report
    with pytest.raises(SystemExit, match=r"--dynamics must be one of \('randomized', 'nominal', 'reference'\), got 'light'"):
        run_evaluate(EvaluateArgs(policy=("zero",), experiment="terrain", episodes=2, dynamics="light", out=tmp_path / "bad"))
    assert not (tmp_path / "bad").exists()


def test_policies_are_evaluated_on_the_pd_target_margin_they_trained_with(tiny_teacher, tmp_path):
    from perceptive_biped.evaluation import experiments
    from perceptive_biped.training.checkpoint import pd_target_margin_of

    clipped = load_eval_policy(tiny_teacher())
    assert clipped.pd_target_margin_rad == 0.0
    wide = load_eval_policy(tiny_teacher(name="wide", pd_target_margin_rad=0.4))
    assert wide.pd_target_margin_rad == 0.4
    for policy, margin in ((clipped, 0.0), (wide, 0.4)):
        env = experiments._env_for(policy, 2, 0)
        assert env.config.model.pd_target_margin_rad == margin
        np.testing.assert_allclose(env.target_high.numpy(), env.cassie.indices.joint_range_rad[:, 1] + margin, rtol=1e-6)
    row = run_experiment("step", [wide], episodes=2)["results"][0]
    assert row["pd_target_margin_rad"] == 0.4
    # a student records its own; configs from before the setting trained with 0; bad values are refused
    assert pd_target_margin_of({"kind": "student", "pd_target_margin_rad": 0.25}) == 0.25
    assert pd_target_margin_of({"kind": "student", "epoch": 3}) == 0.0
    assert pd_target_margin_of({"kind": "teacher", "train_config": {"env": {"model": {}}}}) == 0.0
    with pytest.raises(CheckpointError, match=r"pd_target_margin_rad .* got -0.1"):
        pd_target_margin_of({"kind": "student", "pd_target_margin_rad": -0.1})
