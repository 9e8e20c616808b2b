"""Writer locks, manifest cross-checks and command-line validation (issue 11: 9, 10, 11, 13)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys

import pytest

from coverage_env.files import FolderInUse, writer_lock
from imitation.dataset import MANIFEST, DatasetError, generate, load
from tests.envs import EXPERT, SMALL


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    """Two datasets of the same config: seeds 0-2 (one episode per shard) and seeds 3-4."""
    root = tmp_path_factory.mktemp("datasets")
    generate(root / "a", SMALL, 3, shard_size=1, expert=EXPERT, workers=1, progress=False)
    generate(root / "b", SMALL, 2, shard_size=2, first_seed=3, expert=EXPERT, workers=1, progress=False)
    return root / "a", root / "b"


def _copy(folder, tmp_path, name="copy"):
    return shutil.copytree(folder, tmp_path / name)


def _edit_manifest(folder, change) -> None:
    manifest = json.loads((folder / MANIFEST).read_text())
    change(manifest)
    (folder / MANIFEST).write_text(json.dumps(manifest))


def _cli_error(main, argv, capsys) -> str:
    """Run `main(argv)`, which must fail with status 1 and one line ``error: ...`` (after any
    progress bars) and no traceback; returns that line."""
    with pytest.raises(SystemExit) as failure:
        main(argv)
    assert failure.value.code == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("error: ") == 1 and err.endswith("\n"), err
    line = err.strip().splitlines()[-1]
    assert line.startswith("error: "), err
    return line


# ------------------------------------------------------------------------------------- writer lock
def test_a_second_lock_on_a_folder_in_the_same_process_is_refused_naming_it(tmp_path):
    with writer_lock(tmp_path / "out"):
        with pytest.raises(FolderInUse, match=rf"{tmp_path / 'out'} is in use: another writer \(pid {os.getpid()}\)"):
            with writer_lock(tmp_path / "out"):
                pass
    with writer_lock(tmp_path / "out"):  # released at the end of the block
        pass


def test_generate_into_a_folder_another_process_writes_is_refused_until_that_process_dies(tmp_path, capsys):
    from imitation.__main__ import main

    folder = tmp_path / "data"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys; from coverage_env.files import writer_lock\n"
         f"with writer_lock({str(folder)!r}):\n    print('locked', flush=True); sys.stdin.read()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        argv = ["generate", "--out", str(folder), "--episodes", "1", "--workers", "1", "--expert-runs", "2",
                "--max-cycles", "4"]
        line = _cli_error(main, argv, capsys)
        assert f"{folder} is in use" in line and f"pid {holder.pid}" in line
        assert not (folder / MANIFEST).exists()
    finally:
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait()
    main(argv)  # the OS dropped the killed holder's lock
    assert json.loads((folder / MANIFEST).read_text())["episodes"] == 1


@pytest.mark.parametrize("command", ["train", "dagger"])
def test_train_and_dagger_refuse_a_checkpoint_folder_another_writer_holds(command, datasets, tmp_path, capsys):
    from imitation.__main__ import main

    from policies.gnn import CoverageGNN, GNNConfig, save_checkpoint

    # The inputs are checked before the lock is taken: a valid checkpoint of the data's env config.
    init = save_checkpoint(tmp_path / "init.pt", CoverageGNN(GNNConfig(k_hops=1)), {"env_config": SMALL})
    argv = [command, "--data", str(datasets[0]), "--out", str(tmp_path / "models" / "m.pt"), "--epochs", "1"]
    with writer_lock(tmp_path / "models"):
        line = _cli_error(main, argv + (["--init", str(init)] if command == "dagger" else []), capsys)
    assert f"{tmp_path / 'models'} is in use" in line


def test_the_next_writer_deletes_the_temporaries_of_killed_writers(tmp_path):
    folder = tmp_path / "data"
    folder.mkdir()
    stale = [folder / "shard-00000.npz.tmp-4242", folder / f"{MANIFEST}.tmp-17"]
    kept = [folder / "notes.txt", folder / "shard.tmp-abc"]
    for path in stale + kept:
        path.write_text("x")
    generate(folder, SMALL, 1, shard_size=1, expert=EXPERT, workers=1, progress=False)
    assert not any(path.exists() for path in stale)
    assert all(path.exists() for path in kept)


# ------------------------------------------------------------------------------ manifest checks
def _drop_last_entry(manifest):
    del manifest["shards"]["2"]


def _unfinished(manifest):
    # What a generation of 3 episodes killed after two shards leaves.
    del manifest["shards"]["2"]
    manifest["episodes"] = 2


def _robots(manifest):
    manifest["config"]["n_robots"] = 4


def _cycles(manifest):
    manifest["config"]["max_cycles"] = 6


def _seeds(manifest):
    manifest["shards"]["0"]["seeds"] = [7, 8]


@pytest.mark.parametrize("change, message", [
    (_drop_last_entry, r"manifest.json: field episodes is 3 but its shards hold 2 episodes"),
    (_unfinished, r"holds 2 of the 3 episodes of its requested_episodes: its generation did not finish"),
    (_robots, r"shard-00000.npz: array features is float32 \(1, 8, 10, 3\), expected float32 \(1, 8, 4, 3\) .*"
              r"config.n_robots=4"),
    (_cycles, r"shard-00000.npz: array features .* expected float32 \(1, 6, 10, 3\) .*config.max_cycles=6"),
    (_seeds, r"shard-00000.npz: its seeds 0..0 .* are not 1 distinct seeds in the manifest's seeds range \[7, 8\)"),
])
def test_a_manifest_that_disagrees_with_its_shards_is_refused_naming_the_field(change, message, datasets, tmp_path):
    folder = _copy(datasets[0], tmp_path)
    _edit_manifest(folder, change)
    with pytest.raises(DatasetError, match=message):
        load(folder)


def test_a_shard_file_outside_the_folder_is_refused(datasets, tmp_path):
    folder = _copy(datasets[0], tmp_path)
    os.replace(folder / "shard-00000.npz", tmp_path / "outside.npz")  # same bytes: its checksum still matches

    def outside(manifest):
        manifest["shards"]["0"]["file"] = "../outside.npz"

    _edit_manifest(folder, outside)
    with pytest.raises(DatasetError, match=r"shard '0' names file '../outside.npz'; it must be 'shard-00000.npz'"):
        load(folder)
    with pytest.raises(DatasetError, match="must be 'shard-00000.npz'"):  # nor trusted when resuming generation
        generate(folder, SMALL, 3, shard_size=1, expert=EXPERT, workers=1, progress=False)


def test_folders_are_loaded_together_only_without_shared_episodes(datasets, tmp_path):
    a, b = datasets
    assert load([a, b])["seeds"].tolist() == [0, 1, 2, 3, 4]
    with pytest.raises(DatasetError, match=rf"dataset folder {a} is given twice"):
        load([a, b, a])
    with pytest.raises(DatasetError, match="is given twice"):
        load([a, a.parent / "b" / ".." / "a"])
    overlapping = tmp_path / "overlapping"
    generate(overlapping, SMALL, 2, shard_size=2, first_seed=2, expert=EXPERT, workers=1, progress=False)
    with pytest.raises(DatasetError, match=rf"seeds 2..2 are in shard 0 of {overlapping} and in shard 2 of {a}"):
        load([a, overlapping])


def test_cli_names_the_folders_and_fields_of_differing_configs(datasets, tmp_path, capsys):
    from imitation.__main__ import main

    other = _copy(datasets[1], tmp_path)

    def peaks(manifest):
        manifest["config"]["n_peaks"] = SMALL.n_peaks + 1

    _edit_manifest(other, peaks)
    line = _cli_error(main, ["train", "--data", str(datasets[0]), str(other), "--out", str(tmp_path / "m.pt")], capsys)
    fields = f"n_peaks ({SMALL.n_peaks} vs {SMALL.n_peaks + 1})"
    assert f"dataset configs differ: {datasets[0]} and {other} differ in {fields}" in line
    assert not (tmp_path / "m.pt").exists()


def test_cli_refuses_a_folder_without_manifest_in_one_line(tmp_path, capsys):
    from imitation.__main__ import main

    (tmp_path / "empty").mkdir()
    line = _cli_error(main, ["train", "--data", str(tmp_path / "empty"), "--out", str(tmp_path / "m.pt")], capsys)
    assert line == f"error: {tmp_path / 'empty'} has no {MANIFEST}: not a dataset folder"


# ---------------------------------------------------------------------------- argument checking
@pytest.mark.parametrize("argv, message", [
    (["generate", "--out", "{tmp}/d", "--episodes", "-1"], "argument --episodes: -1 must be >= 1"),
    (["generate", "--out", "{tmp}/d", "--episodes", "2", "--workers", "-1"], "argument --workers: -1 must be >= 1"),
    (["generate", "--out", "{tmp}/d", "--episodes", "2", "--shard-size", "x"], "argument --shard-size: 'x' is not"),
    (["generate", "--out", "{tmp}/file", "--episodes", "2"], "argument --out: {tmp}/file exists and is not a folder"),
    (["generate", "--out", "{tmp}/file/d", "--episodes", "2"], "cannot make {tmp}/file/d: {tmp}/file is not a folder"),
    (["train", "--data", "{tmp}", "--out", "{tmp}/m.txt"], "argument --out: {tmp}/m.txt must end in .pt"),
    (["train", "--data", "{tmp}/missing", "--out", "{tmp}/m.pt"], "argument --data: {tmp}/missing does not exist"),
    (["train", "--data", "{tmp}", "--out", "{tmp}/m.pt", "--val-fraction", "1"], "argument --val-fraction: TrainConfig.val_fraction=1.0: must be in [0, 1)"),
    (["dagger", "--data", "{tmp}", "--init", "{tmp}/none.pt", "--out", "{tmp}/m.pt"], "--init: {tmp}/none.pt does not"),
    (["dagger", "--data", "{tmp}", "--init", "{tmp}/file", "--out", "{tmp}/m.pt", "--beta", "2"], "--beta: 2 must be"),
    (["gain", "--checkpoint", "{tmp}/file", "--gains", "0"], "argument --gains: 0 must be > 0"),
])
def test_imitation_arguments_are_checked_by_argparse(argv, message, tmp_path, capsys):
    from imitation.__main__ import main

    _refused_by_argparse(main, argv, message, tmp_path, capsys, never_made="d")


@pytest.mark.parametrize("argv, message", [
    (["main", "--trials", "0", "--out", "{tmp}/out"], "argument --trials: 0 must be >= 1"),
    (["main", "--out", "{tmp}/file"], "argument --out: {tmp}/file exists and is not a folder"),
    (["baselines", "--first-seed", "-1", "--out", "{tmp}/out"], "argument --first-seed: -1 must be >= 0"),
    (["exp1", "--tiny", "--trials", "0", "--out", "{tmp}/out"], "argument --trials: 0 must be >= 1"),
    (["exp1", "--tiny", "--quick", "--out", "{tmp}/out"], "argument --quick: not allowed with argument --tiny"),
    (["all", "--workers", "-1", "--out", "{tmp}/out"], "argument --workers: -1 must be >= 1"),
    (["exploration", "--episodes", "-3"], "argument --episodes: -3 must be >= 1"),
    (["calibrate", "--out", "{tmp}/sweep.txt"], "argument --out: {tmp}/sweep.txt must end in .json"),
])
def test_benchmark_arguments_are_checked_by_argparse(argv, message, tmp_path, capsys):
    from benchmarks.__main__ import main

    _refused_by_argparse(main, argv, message, tmp_path, capsys, never_made="out")


def _refused_by_argparse(main, argv, message, tmp_path, capsys, never_made: str) -> None:
    """`main(argv)` exits with argparse's status 2 and `message`, and makes no output folder."""
    (tmp_path / "file").write_text("x")
    with pytest.raises(SystemExit) as failure:
        main([part.format(tmp=tmp_path) for part in argv])
    assert failure.value.code == 2
    assert message.format(tmp=tmp_path) in capsys.readouterr().err
    assert not (tmp_path / never_made).exists()


def test_options_tied_to_other_options_are_checked_together():
    from imitation.__main__ import _env_config, _parser

    args = _parser().parse_args(["generate", "--out", "d", "--episodes", "1", "--sensor", "square",
                                 "--sensor-size", "8", "--width", "32", "--length", "32", "--resolution", "1"])
    config = _env_config(args)
    assert (config.sensor, config.sensor_size) == ("square", 8.0)
    with pytest.raises(ValueError, match='sensor_size=8.0: must be None with sensor="disk"'):
        _env_config(_parser().parse_args(["generate", "--out", "d", "--episodes", "1", "--sensor-size", "8"]))
