"""`python -m benchmarks coveragecontrol` beyond the CVT baselines: learned controllers (``--models``),
merging into an existing result (``--merge``), the transfer cases (``--transfer``), the writer lock
and the checks of stored results and test sets, on the registered task's worlds with 2 worlds x 3
steps."""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np
import pytest
import torch

from benchmarks import coveragecontrol
from benchmarks.coveragecontrol import evaluation
from benchmarks.__main__ import main
from coverage_env.config import CoverageConfig
from coverage_env.files import LOCK, sha256_file
from policies.gnn import CoverageGNN, GNNConfig, GNNPolicy, save_checkpoint

TINY = ["--worlds", "2", "--steps", "3", "--batch", "2", "--no-progress"]
CVTS = ["ClairvoyantCVT", "CentralizedCVT", "DecentralizedCVT"]


def parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    coveragecontrol.add_arguments(parser)
    return parser.parse_args([*TINY, *argv])


def checkpoint(path, seed: int):
    """A paper-input GNN (untrained, weights from `seed`) saved for the registered task."""
    torch.manual_seed(seed)
    return save_checkpoint(path, CoverageGNN(GNNConfig()), {"env_config": CoverageConfig.coveragecontrol()})


def read(folder) -> dict:
    return json.loads((folder / "results.json").read_text())


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    """A result folder with the three CVTs and the checkpoint ``tiny-gnn.pt``: (folder, checkpoint)."""
    root = tmp_path_factory.mktemp("coveragecontrol")
    model = checkpoint(root / "tiny-gnn.pt", 0)
    coveragecontrol.run(parse("--out", str(root / "out"), "--models", str(model)))
    return root / "out", model


@pytest.fixture
def counted(monkeypatch):
    """The labels `run_controller` is called with, in order."""
    calls = []
    real = evaluation.run_controller

    def counting(name, *args, **kwargs):
        calls.append(name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(evaluation, "run_controller", counting)
    return calls


def test_a_model_runs_beside_the_baselines_under_its_checkpoints_label(evaluated):
    out, model = evaluated
    results = read(out)
    assert list(results["costs"]) == [*CVTS, "tiny-gnn"]
    assert results["models"]["tiny-gnn"]["source"] == str(model)
    assert results["models"]["tiny-gnn"]["weights_sha256"] == GNNPolicy.from_checkpoint(model).metadata["weights_sha256"]
    row = results["summary"]["tiny-gnn"]
    assert row["horizon_ratio_mean"] > 0 and row["over_decentralized_mean"] > 0 and row["published_horizon_ratio"] is None
    clairvoyant, decentralized, model_costs = (np.array(results["costs"][name])
                                               for name in ("ClairvoyantCVT", "DecentralizedCVT", "tiny-gnn"))
    assert row["over_decentralized_mean"] == pytest.approx((model_costs.mean(1) / decentralized.mean(1)).mean())
    assert row["horizon_ratio_mean"] == pytest.approx((model_costs.mean(1) / clairvoyant.mean(1)).mean())
    markdown = (out / "results.md").read_text()
    assert markdown.startswith("# Controllers on") and "| tiny-gnn |" in markdown and f"`{model}`" in markdown
    assert "tiny-gnn_over_clairvoyant_mean" in (out / "normalized_cost.csv").read_text()
    assert "\ntiny-gnn," in (out / "summary.csv").read_text()
    # one constructor for every controller
    assert type(evaluation.make_controller("DecentralizedCVT")).__name__ == "DecentralizedCVT"
    assert isinstance(evaluation.make_controller("paper-k2"), GNNPolicy)
    assert evaluation.controller_label(str(model)) == "tiny-gnn"


def test_merge_keeps_the_baselines_and_computes_only_the_models(evaluated, counted, tmp_path):
    first, _ = evaluated
    out = tmp_path / "out"
    shutil.copytree(first, out)
    other = checkpoint(tmp_path / "other-gnn.pt", 1)
    results = coveragecontrol.run(parse("--out", str(out), "--merge", "--models", str(other)))
    assert counted == ["other-gnn"]
    assert results["reused"] == [*CVTS, "tiny-gnn"] and list(results["costs"]) == [*CVTS, "tiny-gnn", "other-gnn"]
    before, after = read(first), read(out)
    for name in [*CVTS, "tiny-gnn"]:
        assert after["costs"][name] == before["costs"][name]
        assert after["summary"][name]["seconds"] == before["summary"][name]["seconds"]
    assert after["models"]["tiny-gnn"] == before["models"]["tiny-gnn"] and "other-gnn" in after["models"]
    markdown = (out / "results.md").read_text()
    assert "| other-gnn |" in markdown and "| tiny-gnn |" in markdown and "Kept from this folder" in markdown
    # a model asked for again is recomputed; a CVT asked for that the result holds is not
    counted.clear()
    coveragecontrol.run(parse("--out", str(out), "--merge", "--models", str(other), "--controllers", "CentralizedCVT"))
    assert counted == ["other-gnn"]


def test_merge_refuses_a_result_of_another_config_or_seeds(evaluated, counted, tmp_path):
    first, _ = evaluated
    out = tmp_path / "out"
    shutil.copytree(first, out)
    with pytest.raises(ValueError, match=r"config \(max_cycles 3 there, 4 here\)"):
        coveragecontrol.run(parse("--out", str(out), "--merge", "--steps", "4"))
    with pytest.raises(ValueError, match=r"seeds 5000000\.\. \(2 worlds\) there, 7\.\. \(2\) here"):
        coveragecontrol.run(parse("--out", str(out), "--merge", "--first-seed", "7",
                                  "--test-set", str(tmp_path / "other")))
    assert counted == [] and read(out) == read(first)


def test_a_transfer_case_writes_its_result_folder_and_the_table(evaluated, tmp_path):
    first, model = evaluated
    out = tmp_path / "out"
    shutil.copytree(first, out)
    table = coveragecontrol.run(parse("--out", str(out), "--transfer-only", "--transfer", "comm-64",
                                      "--transfer-worlds", "2", "--models", str(model)))
    case = out / "transfer" / "comm-64"
    for name in ("results.json", "results.md", "normalized_cost.csv", "summary.csv", "normalized_cost.png",
                 "test_set/manifest.json", "test_set/worlds.npz"):
        assert (case / name).stat().st_size > 0
    results = read(case)
    assert results["config"]["comm_radius"] == 64.0 and results["seeds"] == [5_000_000, 5_000_001]
    assert list(results["costs"]) == [*CVTS, "tiny-gnn"] and "transfer case comm-64" in (case / "results.md").read_text()
    assert [row["case"] for row in table["rows"]] == ["base", "comm-64"]  # base: the main result of this config
    assert json.loads((out / "transfer.json").read_text()) == table
    row = table["rows"][1]["controllers"]["tiny-gnn"]
    assert row["over_decentralized_mean"] == results["summary"]["tiny-gnn"]["over_decentralized_mean"]
    markdown = (out / "transfer.md").read_text()
    assert "| comm-64 | comm_radius 64 | 2 | 3 |" in markdown and "tiny-gnn" in markdown and "5.22" in markdown
    assert read(out) == read(first)  # --transfer-only leaves the main result alone


def test_noise_cases_perturb_the_decentralized_controllers_only(evaluated, tmp_path):
    """Position noise changes nothing in the worlds, nor the references' episodes (they read the
    true positions): their costs are those of the noise-free result on the same worlds."""
    first, model = evaluated
    out = tmp_path / "out"
    shutil.copytree(first, out)
    table = coveragecontrol.run(parse("--out", str(out), "--transfer-only", "--transfer", "noise-5",
                                      "--transfer-worlds", "2", "--models", str(model)))
    results, clean = read(out / "transfer" / "noise-5"), read(first)
    assert results["config"]["position_noise"] == 5.0 and "position_noise" not in clean["config"]
    for name in ("ClairvoyantCVT", "CentralizedCVT"):
        assert results["costs"][name] == clean["costs"][name], name
    for name in ("DecentralizedCVT", "tiny-gnn"):
        assert results["costs"][name] != clean["costs"][name], name
    assert [row["case"] for row in table["rows"]] == ["base", "noise-5"]
    assert "| noise-5 | position_noise 5 | 2 | 3 |" in (out / "transfer.md").read_text()


@pytest.mark.parametrize("argv, message", [
    (["--transfer", "everywhere"], "argument --transfer: invalid choice: 'everywhere'"),
    (["--models", "missing.pt"], "argument --models: missing.pt does not exist"),
    (["--models", "no-such-gnn"], "argument --models: 'no-such-gnn' is neither a .pt checkpoint path nor a shipped GNN"),
])
def test_bad_options_are_refused_in_one_line(argv, message, capsys):
    with pytest.raises(SystemExit) as failure:
        main(["coveragecontrol", *argv])
    assert failure.value.code == 2
    assert message in capsys.readouterr().err.strip().splitlines()[-1]


def test_refused_settings_are_one_line_errors(tmp_path, capsys):
    with pytest.raises(SystemExit) as failure:
        main(["coveragecontrol", "--transfer-only", "--out", str(tmp_path)])
    assert failure.value.code == 1 and capsys.readouterr().err == "error: --transfer-only needs --transfer CASE ...\n"
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    with pytest.raises(ValueError, match=r"share one: gnn \(.*a/gnn\.pt, .*b/gnn\.pt\)"):
        evaluation.check_labels([str(checkpoint(tmp_path / "a" / "gnn.pt", 0)),
                                      str(checkpoint(tmp_path / "b" / "gnn.pt", 0))])
    with pytest.raises(ValueError, match="DecentralizedCVT"):
        evaluation.check_labels([str(checkpoint(tmp_path / "DecentralizedCVT.pt", 0))])


# ------------------------------------------------------------------ locks, stored results, test sets
def _files(folder) -> dict[str, bytes]:
    """Every file under `folder` (by relative path) and its bytes, but the writer locks (they hold the pid)."""
    return {str(path.relative_to(folder)): path.read_bytes() for path in sorted(folder.rglob("*"))
            if path.is_file() and path.name != LOCK}


def _one_line_error(argv, capsys) -> str:
    """Run ``python -m benchmarks coveragecontrol ARGV``, which must exit 1 with a single line ``error: ...``."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as failure:
        main(["coveragecontrol", *TINY, *argv])
    assert failure.value.code == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1 and err.startswith("error: "), err
    return err.strip()


def test_a_run_into_a_folder_another_writer_holds_is_refused_and_writes_nothing(evaluated, counted, tmp_path, capsys):
    first, _ = evaluated
    out = tmp_path / "out"
    shutil.copytree(first, out)
    before = _files(out)
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys; from coverage_env.files import writer_lock\n"
         f"with writer_lock({str(out)!r}):\n    print('locked', flush=True); sys.stdin.read()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        line = _one_line_error(["--out", str(out), "--merge", "--models", str(checkpoint(tmp_path / "b.pt", 1))], capsys)
    finally:
        holder.communicate("")
    assert f"{out} is in use: another writer (pid {holder.pid})" in line
    assert counted == [] and _files(out) == before


def test_two_concurrent_merges_into_one_folder_keep_both_or_refuse_one(evaluated, tmp_path):
    first, _ = evaluated
    out = tmp_path / "out"
    shutil.copytree(first, out)
    models = {label: checkpoint(tmp_path / f"{label}.pt", seed) for seed, label in enumerate(["gnn-a", "gnn-b"], 2)}
    runs = {label: subprocess.Popen([sys.executable, "-m", "benchmarks", "coveragecontrol", *TINY, "--out", str(out),
                                     "--merge", "--models", str(path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True)
            for label, path in models.items()}
    outputs = {label: process.communicate(timeout=600) for label, process in runs.items()}
    kept = read(out)["costs"]
    finished = [label for label, process in runs.items() if process.returncode == 0]
    assert finished, outputs
    for label, (stdout, stderr) in outputs.items():
        if label in finished:
            assert label in kept and f"| {label} |" in stdout  # its table, as it wrote it
        else:
            assert runs[label].returncode == 1 and stderr.strip().splitlines()[-1].startswith("error: ")
            assert f"{out} is in use" in stderr and label not in kept
    assert [*CVTS, "tiny-gnn"] == list(kept)[:4]
    if len(finished) == 1:
        assert (out / "results.md").read_text() == outputs[finished[0]][0][:-1]  # print() added a newline


def test_the_printed_table_is_the_one_written(evaluated, tmp_path, capsys):
    first, _ = evaluated
    out = tmp_path / "out"
    shutil.copytree(first, out)
    capsys.readouterr()
    coveragecontrol.run(parse("--out", str(out), "--merge"))
    assert capsys.readouterr().out == (out / "results.md").read_text() + "\n"


def _nan(result):
    result["costs"]["CentralizedCVT"][0][1] = float("nan")


def _seconds_only(result):
    result["summary"]["DecentralizedCVT"]["horizon_ratio_mean"] *= 2


@pytest.mark.parametrize("damage, message", [
    (lambda r: r["costs"]["CentralizedCVT"].pop(), r"costs\['CentralizedCVT'\] has shape \(1, 4\), not \(2, 4\)"),
    (lambda r: r["costs"]["tiny-gnn"][1].append(1.0), r"costs\['tiny-gnn'\] is not an array of numbers"),
    (lambda r: r.pop("summary"), r"it lacks the key\(s\) summary"),
    (_nan, r"costs\['CentralizedCVT'\] holds NaN or infinite values"),
    (lambda r: r["costs"].pop("ClairvoyantCVT"), r"ClairvoyantCVT \(the normalizer\) among them"),
    (lambda r: r["seeds"].__setitem__(1, 5_000_000), r"seeds must be a non-empty list of distinct integers"),
    (lambda r: r["config"].__setitem__("n_robots", -3), r"its config is not a CoverageConfig \(CoverageConfig.n_robots"),
    (lambda r: r.__setitem__("steps", 7), r"worlds 2 and steps 7 must be the 2 seeds and the config's max_cycles 3"),
    (_seconds_only, r"summary\['DecentralizedCVT'\] disagrees with its costs in horizon_ratio_mean"),
    (lambda r: r["models"].pop("tiny-gnn"), r"models must give the source, weights_sha256 and action_gain"),
    (lambda r: r["summary"].pop("tiny-gnn"), r"summary must have a row, with its seconds, for each controller"),
], ids=["short-costs", "ragged-costs", "no-summary", "nan-cost", "no-clairvoyant", "repeated-seed", "bad-config",
        "steps", "summary-contradicts-costs", "no-provenance", "summary-row-missing"])
def test_merge_refuses_a_damaged_result_in_one_line_and_writes_nothing(damage, message, evaluated, counted, tmp_path,
                                                                       capsys):
    first, _ = evaluated
    out = tmp_path / "out"
    shutil.copytree(first, out)
    result = read(out)
    damage(result)
    (out / "results.json").write_text(json.dumps(result))
    before = _files(out)
    line = _one_line_error(["--out", str(out), "--merge", "--models", str(checkpoint(tmp_path / "b.pt", 1))], capsys)
    assert re.search(message, line) and line.startswith(f"error: {out / 'results.json'} is not a result"), line
    assert counted == [] and _files(out) == before


def test_merge_refuses_a_results_file_that_is_not_json(evaluated, counted, tmp_path, capsys):
    first, _ = evaluated
    out = tmp_path / "out"
    shutil.copytree(first, out)
    (out / "results.json").write_text('{"costs": [')
    line = _one_line_error(["--out", str(out), "--merge"], capsys)
    assert "is not a result this command writes: not JSON" in line and counted == []


@pytest.mark.parametrize("array", ["positions", "means", "sigmas"])
def test_a_test_set_whose_worlds_were_edited_is_refused_even_with_its_sha256_recomputed(array, evaluated, counted,
                                                                                     tmp_path, capsys):
    first, _ = evaluated
    test_set = tmp_path / "test_set"
    shutil.copytree(first / "test_set", test_set)
    with np.load(test_set / "worlds.npz") as data:
        worlds = {name: data[name].copy() for name in data.files}
    worlds[array][1] += 0.5
    np.savez(test_set / "worlds.npz", **worlds)
    manifest = json.loads((test_set / "manifest.json").read_text())
    manifest["worlds_sha256"] = sha256_file(test_set / "worlds.npz")
    (test_set / "manifest.json").write_text(json.dumps(manifest))
    line = _one_line_error(["--out", str(tmp_path / "out"), "--test-set", str(test_set)], capsys)
    assert f"world 1 (seed 5000001) does not regenerate: its {array} differ" in line, line
    assert counted == [] and not (tmp_path / "out" / "results.json").exists()
