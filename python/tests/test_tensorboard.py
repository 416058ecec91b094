"""The TensorBoard event files of flapai's runs, read back with TensorBoard's own reader: every
row of metrics.csv and eval.csv as scalars by episode (a resumed run's too, without the
episodes played again), and a sweep's variants as sessions of the hparams plugin."""

import csv
import json
import subprocess

import pytest

ea = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
plugin_data_pb2 = pytest.importorskip("tensorboard.plugins.hparams.plugin_data_pb2")


def run(flapai_bin, *args):
    subprocess.run([flapai_bin, *map(str, args)], check=True, capture_output=True)


def scalars(run_dir):
    acc = ea.EventAccumulator(str(run_dir / "tensorboard"), size_guidance={ea.SCALARS: 0})
    acc.Reload()
    return acc


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_a_runs_scalars_are_its_csv_rows_and_a_resume_writes_them_once(flapai_bin, tmp_path):
    d = tmp_path / "ffnn"
    small = ["--learning-starts", "50", "--eval-every", "10", "--eval-episodes", "2",
             "--eval-max-score", "5", "--checkpoint-every", "10", "--quiet"]
    run(flapai_bin, "train", "--agent", "ffnn", "--episodes", "30", *small, "--run-dir", d)
    run(flapai_bin, "train", "--resume", d, "--episodes", "40", "--quiet")
    acc = scalars(d)
    metrics = rows(d / "metrics.csv")
    assert len(metrics) == 40
    for tag in ["train/score", "train/steps", "train/epsilon", "train/updates"]:
        events = acc.Scalars(tag)
        assert [e.step for e in events] == list(range(1, 41)), tag
        assert [e.value for e in events] == pytest.approx([float(r[tag]) for r in metrics]), tag
    losses = [(int(r["episode"]), float(r["train/loss"])) for r in metrics if r["train/loss"]]
    assert losses, "some updates"
    got = acc.Scalars("train/loss")
    assert [e.step for e in got] == [k for k, _ in losses]
    assert [e.value for e in got] == pytest.approx([v for _, v in losses], rel=1e-6)
    evals = rows(d / "eval.csv")
    validations = [(int(r["episode"]), float(r["eval/mean_score"])) for r in evals
                   if int(r["eval/first_course"]) != 1_000_000_000]
    got = acc.Scalars("eval/mean_score")
    assert [e.step for e in got] == [k for k, _ in validations]
    assert [e.value for e in got] == pytest.approx([v for _, v in validations])
    # Each session's final evaluation is the protocol's (of episodes 30 and 40).
    finals = [(int(r["episode"]), float(r["eval/mean_score"])) for r in evals
              if int(r["eval/first_course"]) == 1_000_000_000]
    assert [k for k, _ in finals] == [30, 40]
    protocol = acc.Scalars("protocol/mean_score")
    assert [e.step for e in protocol] == [30, 40]
    assert [e.value for e in protocol] == pytest.approx([v for _, v in finals])


def test_a_sweeps_variants_are_hparams_sessions(flapai_bin, tmp_path):
    out = tmp_path / "sweep"
    run(flapai_bin, "experiment", "sweep", "--preset", "paper", "--seeds", "2", "--episodes", "50",
        "--grid=--lr=0.5", "--variant", "g9=--gamma 0.9 --lr-decay", "--out", out)
    plan = json.loads((out / "sweep.json").read_text())["plan"]
    names = [v["name"] for v in plan["variants"]]
    assert names == ["baseline", "g9", "lr-0.5"]
    want = {
        "baseline": {"variant": "baseline", "gamma": "preset", "lr-decay": "preset", "lr": "preset"},
        "g9": {"variant": "g9", "gamma": "0.9", "lr-decay": "on", "lr": "preset"},
        "lr-0.5": {"variant": "lr-0.5", "gamma": "preset", "lr-decay": "preset", "lr": "0.5"},
    }
    for name in names:
        for seed in (0, 1):
            acc = scalars(out / name / f"seed-{seed}")
            content = acc.PluginTagToContent("hparams")["_hparams_/session_start_info"]
            info = plugin_data_pb2.HParamsPluginData.FromString(content).session_start_info
            assert info.group_name == name
            assert {k: v.string_value for k, v in info.hparams.items()} == want[name]
            assert len(acc.Scalars("train/score")) == 50
