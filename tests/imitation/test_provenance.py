"""Provenance of the learning pipeline: every checkpoint records what it needs and how it was made,
and every command checks what it is asked to do against those records and the seed roles before
any work (`imitation.provenance`, `coverage_env.seeds.check_seed_use`, `imitation.rl.read_state`)."""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from coverage_env.config import CoverageConfig  # noqa: E402
from coverage_env.seeds import check_seed_use  # noqa: E402
from imitation.__main__ import main  # noqa: E402
from imitation.dagger import dagger  # noqa: E402
from imitation.dataset import DatasetError, expert_settings, generate, load, read_manifests  # noqa: E402
from imitation.rl import RLConfig, read_state, run_record, train_ppo  # noqa: E402
from imitation.train import TrainConfig, final_reward  # noqa: E402
from policies.gnn import CoverageGNN, GNNConfig, GNNPolicy, load_checkpoint, save_checkpoint  # noqa: E402
from tests.envs import EXPERT, SMALL  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
#: SMALL with a finite communication range (for edge weights relative to it).
RANGED = SMALL.replace(comm_radius=20.0)
#: The smallest PPO run: one iteration of two episodes, validated on two.
TINY_RL = RLConfig(num_envs=2, iterations=1, minibatch=8, epochs=1, validation_seeds=(2_000_000, 2), eval_every=1,
                   threads=1)
TINY_RL_ARGS = ["--num-envs", "2", "--iterations", "1", "--minibatch", "8", "--epochs", "1",
                "--validation-episodes", "2", "--eval-every", "1", "--threads", "1"]


def _files(folder: Path) -> set[Path]:
    return {path for path in folder.rglob("*")}


def _refused(argv: list[str], capsys, folder: Path) -> str:
    """The one error line of `main(argv)`, which must exit with status 1 and write nothing in `folder`."""
    before = _files(folder)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 1, err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert _files(folder) == before, "a refused command wrote files"
    return err


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A dataset of three `RANGED` episodes (seeds 0-2) and a BC checkpoint of it with edge
    weights relative to the range, an input scaling of its own and a chosen gain."""
    folder = tmp_path_factory.mktemp("prov")
    generate(folder / "data", RANGED, 3, shard_size=3, expert=EXPERT, workers=1, progress=False)
    main(["train", "--data", str(folder / "data"), "--k-hops", "1", "--offset-scale", "0.25", "--mass-scale", "5",
          "--relative-edges", "--epochs", "1", "--batch-size", "8", "--out", str(folder / "bc.pt")])
    model, metadata = load_checkpoint(folder / "bc.pt")
    kept = {key: value for key, value in metadata.items() if key not in
            {"format", "architecture", "coverage_env_version", "torch_version", "weights_sha256"}}
    save_checkpoint(folder / "bc.pt", model, {**kept, "action_gain": 2.5})
    return folder


# ------------------------------------------------------------------- item 6: policy-level settings
def test_every_policy_setting_goes_through_train_dagger_and_rl(trained, tmp_path):
    bc = load_checkpoint(trained / "bc.pt")[1]
    assert bc["edge_radius"] == 20.0 and bc["env_config"] == RANGED.to_json()
    assert bc["data"]["expert"] == expert_settings(EXPERT) and bc["data"]["seed_ranges"] == [[0, 2]]
    main(["dagger", "--data", str(trained / "data"), "--init", str(trained / "bc.pt"), "--rounds", "1",
          "--episodes-per-round", "1", "--epochs", "1", "--batch-size", "8", "--action-gain", "2",
          "--out", str(tmp_path / "dagger.pt")])
    main(["rl", "--init", str(tmp_path / "dagger.pt"), "--out", str(tmp_path / "rl.pt"), *TINY_RL_ARGS])
    dag, rl = (load_checkpoint(tmp_path / name)[1] for name in ("dagger.pt", "rl.pt"))
    for metadata in (bc, dag, rl):
        assert metadata["architecture"] == bc["architecture"]  # perception and input scalings
        assert metadata["architecture"]["offset_scale"] == 0.25 and metadata["architecture"]["mass_scale"] == 5
        assert metadata["edge_radius"] == 20.0
        assert metadata["env_config"] == RANGED.to_json()
        assert metadata["command"].startswith("python -m imitation ")
    assert dag["action_gain"] == 2.0 and rl["action_gain"] == 1.0 and rl["rl"]["initial_gain_folded"] == 2.0
    assert dag["data"]["expert"] == expert_settings(EXPERT)
    assert dag["data"]["seed_ranges"] == [[0, 2], [1_000_000, 1_000_000]]
    assert dag["initial_weights_sha256"] == bc["weights_sha256"]
    assert rl["initial_weights_sha256"] == dag["weights_sha256"] and rl["initial_data"] == dag["data"]
    assert GNNPolicy.from_checkpoint(tmp_path / "rl.pt").edge_radius == 20.0


def test_dagger_drives_and_validates_with_the_edge_radius(trained, tmp_path):
    model = load_checkpoint(trained / "bc.pt")[0]
    validation = [2_000_000, 2_000_001]
    relative = final_reward(GNNPolicy(model, edge_radius=5.0), RANGED, validation)
    assert relative != final_reward(GNNPolicy(model), RANGED, validation)
    _, rounds = dagger(model, load(trained / "data"), RANGED, rounds=1, episodes_per_round=1, first_seed=1_000_000,
                       out=tmp_path / "rollouts", train_config=TrainConfig(epochs=1, batch_size=8, lr=1e-30),
                       expert=EXPERT, validation_seeds=validation, progress=False, edge_radius=5.0)
    assert rounds[0]["validation_final_reward"] == relative


# ------------------------------------------------------------------------------ item 5: experts
def test_datasets_of_different_experts_are_refused_together(trained, tmp_path, capsys):
    other = dict(EXPERT, n_runs=3)
    generate(tmp_path / "other", RANGED, 1, shard_size=1, first_seed=100, expert=other, workers=1, progress=False)
    with pytest.raises(DatasetError, match=r"dataset experts differ: .* differ in n_runs \(2 vs 3\)"):
        read_manifests([trained / "data", tmp_path / "other"])
    err = _refused(["train", "--data", str(trained / "data"), str(tmp_path / "other"), "--epochs", "1",
                    "--out", str(tmp_path / "m.pt")], capsys, tmp_path)
    assert "dataset experts differ" in err
    # The same expert, written with and without its defaults, is one expert.
    assert expert_settings({}) == expert_settings({"policy": "ExpertPolicy", "n_runs": 16})


# ------------------------------------------------------------------------------- item 3: seeds
def test_seed_use_refuses_overlaps_naming_both_ranges():
    with pytest.raises(ValueError, match="rl training seeds 1999998..2000001 overlap the validation seeds "
                                         "2000000..2000255"):
        check_seed_use({"rl training": range(1_999_998, 2_000_002)}, {"validation": range(2_000_000, 2_000_256)})
    with pytest.raises(ValueError, match="dataset seeds 9990..10009 overlap the reserved test seeds 10000..10099"):
        check_seed_use({"dataset": range(9990, 10010)})
    with pytest.raises(ValueError, match="data seeds 0..2 overlap the rollout seeds 0..1"):
        check_seed_use({"data": range(3), "rollout": range(2)})
    with pytest.raises(ValueError, match="gain seeds 4000000..4000001 overlap the reserved held-out seeds"):
        check_seed_use({}, {"gain": range(4_000_000, 4_000_002)})
    with pytest.raises(ValueError, match="validation seeds 2..3 overlap the m.pt's training data"):
        check_seed_use({}, {"validation": range(2, 4)}, {"m.pt's training data": range(3)})
    with pytest.raises(ValueError, match="reserved validation"):  # learning on the validation role
        check_seed_use({"dagger rollout": range(2_000_000, 2_000_001)})
    check_seed_use({"data": range(3), "rollout": range(3, 5)}, {"validation": range(2_000_000, 2_000_002)},
                   {"initial": range(5)})


def test_every_command_checks_its_seeds_before_any_work(trained, tmp_path, capsys):
    err = _refused(["generate", "--out", str(tmp_path / "d"), "--episodes", "20", "--first-seed", "9990",
                    "--max-cycles", "8"], capsys, tmp_path)
    assert "dataset seeds 9990..10009 overlap the reserved test seeds 10000..10099" in err
    err = _refused(["dagger", "--data", str(trained / "data"), "--init", str(trained / "bc.pt"), "--first-seed", "0",
                    "--rounds", "1", "--episodes-per-round", "1", "--out", str(tmp_path / "m.pt")], capsys, tmp_path)
    assert "overlap" in err and "dagger rollout seeds 0..0" in err
    err = _refused(["dagger", "--data", str(trained / "data"), "--init", str(trained / "bc.pt"), "--rounds", "1",
                    "--episodes-per-round", "1", "--validation-first-seed", "0", "--validation-episodes", "2",
                    "--out", str(tmp_path / "m.pt")], capsys, tmp_path)
    assert "overlap the validation seeds 0..1" in err
    err = _refused(["rl", "--out", str(tmp_path / "m.pt"), "--validation-first-seed", "1100100", "--iterations", "1"],
                   capsys, tmp_path)
    assert "overlap the validation seeds 1100100..1100355" in err
    err = _refused(["gain", "--checkpoint", str(trained / "bc.pt"), "--gains", "1", "--episodes", "2",
                    "--first-seed", "1"], capsys, tmp_path)
    assert "gain selection seeds 1..2 overlap" in err and "training data" in err


def test_rl_training_seeds_go_round_their_role_and_never_reach_validation():
    from coverage_env.seeds import RL_TRAINING, VALIDATION, check_seed_use
    from imitation.rl import RLConfig

    config = RLConfig(first_seed=1_999_998, num_envs=4)
    assert config.training_seeds(4) == [range(1_999_998, 2_000_000), range(1_100_000, 1_100_002)]
    assert config.training_seeds(4, skip=4) == [range(1_100_002, 1_100_006)]
    assert RLConfig().training_seeds(256, skip=256) == [range(1_100_256, 1_100_512)]  # no wrap: as before
    # The budget of the shipped runs' recorded commands covers the whole role, and is accepted.
    long = RLConfig(num_envs=256, iterations=100_000, first_seed=1_900_000)
    assert long.training_seeds(256 * 100_000) == [RL_TRAINING.seeds()]
    check_seed_use({"rl training": RL_TRAINING.seeds()}, {"validation": VALIDATION.seeds(1024)})
    with pytest.raises(ValueError, match=r"first_seed=1099999: must be one of the rl training seeds"):
        RLConfig(first_seed=1_099_999)


def test_an_evaluation_on_seeds_a_model_was_trained_or_chosen_on_is_refused(tmp_path):
    from benchmarks.__main__ import main as benchmarks

    with pytest.raises(SystemExit, match=r"error: evaluation seeds 2000000..2000001 overlap the GNN \(K=2\)'s "
                                         r"gain selection seeds 2000000..2001999") as exit_:
        benchmarks(["main", "--trials", "2", "--first-seed", "2000000", "--controllers", "GNN (K=2)",
                    "--out", str(tmp_path / "out")])
    with pytest.raises(SystemExit, match=r"evaluation seeds 3..4 overlap the mine's training data \(0\) seeds 0..3999"):
        benchmarks(["main", "--trials", "2", "--first-seed", "3", "--controllers", "GNN (K=2, RL)", "--checkpoint",
                    f"mine={ROOT / 'policies' / 'checkpoints' / 'paper-k2.pt'}", "--out", str(tmp_path / "out")])
    assert "\n" not in str(exit_.value) and not (tmp_path / "out").exists()


# --------------------------------------------------------------- items 1 and 10: the RL state file
@pytest.fixture(scope="module")
def state(trained):
    """The state file of a one-iteration PPO run fine-tuning the BC checkpoint."""
    model, metadata = load_checkpoint(trained / "bc.pt")
    path = trained / "rl.state.pt"
    train_ppo(model, RANGED, TINY_RL, initial_gain=2.5, state_path=path, edge_radius=20.0, progress=False)
    return path, model


@pytest.mark.parametrize("change, field", [
    (lambda r: {**r, "config": dataclasses.replace(TINY_RL, minibatch=64)}, "rl_config.minibatch (8 in"),
    (lambda r: {**r, "config": dataclasses.replace(TINY_RL, validation_seeds=(2_000_100, 2))},
     "rl_config.validation_seeds"),
    (lambda r: {**r, "env_config": RANGED.replace(max_cycles=6)}, "env_config.max_cycles (8 in"),
    (lambda r: {**r, "gain": 1.0}, "initial_gain (2.5 in"),
    (lambda r: {**r, "edge_radius": None}, "edge_radius (20.0 in"),
    (lambda r: {**r, "model": CoverageGNN(GNNConfig(k_hops=1))}, "initial_weights_sha256"),
    (lambda r: {**r, "model": CoverageGNN(GNNConfig(k_hops=3))}, "architecture.k_hops (1 in"),
], ids=["minibatch", "validation-seeds", "max-cycles", "gain", "edge-radius", "weights", "k-hops"])
def test_a_resume_of_another_run_is_refused_naming_the_field(state, change, field):
    path, model = state
    run = change({"model": model, "env_config": RANGED, "config": TINY_RL, "gain": 2.5, "edge_radius": 20.0})
    record = run_record(run["model"], run["env_config"], run["config"], run["gain"], run["edge_radius"])
    with pytest.raises(ValueError, match="is the state of another run: it differs in ") as error:
        read_state(path, record)
    assert field in str(error.value) and "\n" not in str(error.value)
    with pytest.raises(ValueError, match="is the state of another run"):  # before any work
        train_ppo(run["model"], run["env_config"], run["config"], initial_gain=run["gain"], state_path=path,
                  resume=True, edge_radius=run["edge_radius"], levels={"Lloyd": 0.0}, progress=False)


def test_a_resume_with_another_budget_continues(state):
    path, model = state
    longer = dataclasses.replace(TINY_RL, iterations=2, minutes=5.0)
    saved = read_state(path, run_record(model, RANGED, longer, 2.5, 20.0))
    assert saved["meta"]["iteration"] == 1


def test_the_cli_refuses_a_copied_state_file_of_another_run(state, trained, tmp_path, capsys):
    shutil.copy(state[0], tmp_path / "d.state.pt")
    err = _refused(["rl", "--init", str(ROOT / "policies" / "checkpoints" / "paper-k2-rl.pt"), "--out",
                    str(tmp_path / "d.pt"), *TINY_RL_ARGS, "--minibatch", "64", "--resume"], capsys, tmp_path)
    assert "is the state of another run" in err
    for field in ("rl_config.minibatch", "env_config.", "initial_weights_sha256", "architecture.k_hops"):
        assert field in err


def test_unusable_state_files_are_one_line_errors(state, tmp_path, capsys):
    path, model = state
    record = run_record(model, RANGED, TINY_RL, 2.5, 20.0)
    truncated = tmp_path / "truncated.state.pt"
    truncated.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(ValueError, match="not a readable PPO state file") as error:
        read_state(truncated, record)
    assert "\n" not in str(error.value)
    torch.save({"actor": {}}, tmp_path / "partial.state.pt")
    with pytest.raises(ValueError, match=r"not a PPO state file: it lacks \['critic'"):
        read_state(tmp_path / "partial.state.pt", record)
    blob = torch.load(path, weights_only=True)
    meta = json.loads(blob["meta_json"])
    del meta["record"]
    torch.save({**blob, "meta_json": json.dumps(meta)}, tmp_path / "old.state.pt")
    with pytest.raises(ValueError, match="records no run"):
        read_state(tmp_path / "old.state.pt", record)
    # The CLI: --k-hops 3 from scratch on a K = 1 state, and a truncated file.
    shutil.copy(path, tmp_path / "k.state.pt")
    err = _refused(["rl", "--out", str(tmp_path / "k.pt"), "--k-hops", "3", *TINY_RL_ARGS, "--resume"], capsys,
                   tmp_path)
    assert "architecture.k_hops (1 in the state file, 3 now)" in err
    shutil.copy(truncated, tmp_path / "t.state.pt")
    err = _refused(["rl", "--out", str(tmp_path / "t.pt"), *TINY_RL_ARGS, "--resume"], capsys, tmp_path)
    assert "not a readable PPO state file" in err


# ------------------------------------------------------------------ item 11: perception models
def test_rl_refuses_a_perception_model_before_any_work(tmp_path, capsys, monkeypatch):
    import imitation.train

    def no_work(*args, **kwargs):
        raise AssertionError("work was done before the refusal")

    monkeypatch.setattr(imitation.train, "final_reward", no_work)
    model = CoverageGNN(GNNConfig(perception="cnn", map_size=8, cnn_layers=1, cnn_channels=2, cnn_features=2))
    path = save_checkpoint(tmp_path / "cnn.pt", model, {"env_config": CoverageConfig.coveragecontrol()})
    started = time.perf_counter()
    err = _refused(["rl", "--init", str(path), "--out", str(tmp_path / "m.pt"), "--expert-level"], capsys, tmp_path)
    assert "PPO cannot train a GNN with perception (perception='cnn')" in err
    assert time.perf_counter() - started < 10
    with pytest.raises(ValueError, match="PPO cannot train a GNN with perception"):
        train_ppo(model, SMALL, TINY_RL, progress=False)


# --------------------------------------------------------------------------- item 12: conflicts
def test_architecture_options_conflicting_with_init_are_refused(tmp_path, capsys):
    init = str(ROOT / "policies" / "checkpoints" / "paper-k2.pt")
    err = _refused(["rl", "--init", init, "--out", str(tmp_path / "m.pt"), "--k-hops", "5"], capsys, tmp_path)
    assert "--k-hops 5 conflicts with" in err and "whose k_hops is 2" in err
    err = _refused(["rl", "--init", init, "--out", str(tmp_path / "m.pt"), "--area-offsets"], capsys, tmp_path)
    assert "--area-offsets True conflicts with" in err


def test_dagger_refuses_a_checkpoint_of_another_env_config(trained, tmp_path, capsys):
    err = _refused(["dagger", "--data", str(trained / "data"), "--init",
                    str(ROOT / "policies" / "checkpoints" / "paper-k2.pt"), "--rounds", "1", "--episodes-per-round",
                    "1", "--out", str(tmp_path / "m.pt")], capsys, tmp_path)
    assert "differs from that of the data" in err and "comm_radius (inf vs 20.0)" in err
    assert "max_cycles (64 vs 8)" in err


# ------------------------------------------------------------- the pipeline, with random options
#: Faults the pipeline test injects, by the stage that must refuse them.
FAULTS = {"generate": "a dataset on the test seeds", "train": "a second dataset of another expert",
          "dagger": "rollouts on the data's seeds", "rl-k-hops": "--k-hops other than the checkpoint's",
          "rl-seeds": "PPO episodes running into the validation seeds"}


@pytest.mark.slow
def test_the_pipeline_either_records_everything_or_refuses_in_one_line(capsys):
    """generate -> train -> dagger -> rl -> evaluate with random options: each command completes with
    consistent metadata (every setting the policy needs recorded, the seeds of every role
    disjoint) or, for an incompatible option set, is refused with one line and writes nothing."""
    import tempfile

    from hypothesis import HealthCheck, Phase, example, given, settings
    from hypothesis import strategies as st

    from benchmarks.evaluate import evaluate_env
    from coverage_env.seeds import TEST

    @settings(max_examples=3, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True,
              phases=[Phase.explicit, Phase.generate])
    @given(k_hops=st.integers(0, 2), area_offsets=st.booleans(), relative_edges=st.booleans(),
           comm_radius=st.sampled_from([None, 20.0]), gain=st.sampled_from([None, 1.5]),
           faults=st.sets(st.sampled_from(sorted(FAULTS))))
    @example(k_hops=1, area_offsets=True, relative_edges=True, comm_radius=20.0, gain=1.5, faults=set(FAULTS))
    @example(k_hops=2, area_offsets=False, relative_edges=True, comm_radius=None, gain=None, faults=set())
    def run(k_hops, area_offsets, relative_edges, comm_radius, gain, faults):
        with tempfile.TemporaryDirectory() as name:
            folder = Path(name)
            config = SMALL if comm_radius is None else SMALL.replace(comm_radius=comm_radius)
            env = ["--max-cycles", "8", *(["--comm-radius", str(comm_radius)] if comm_radius else [])]
            generate_ = ["generate", "--episodes", "3", "--shard-size", "3", "--expert-runs", "2", "--workers", "1", *env]
            if "generate" in faults:
                _refused([*generate_, "--out", str(folder / "bad"), "--first-seed", str(TEST.first - 1)], capsys, folder)
            main([*generate_, "--out", str(folder / "data")])
            data = str(folder / "data")

            train = ["train", "--data", data, "--k-hops", str(k_hops), "--epochs", "1", "--batch-size", "8",
                     *(["--area-offsets"] if area_offsets else []), "--out", str(folder / "bc.pt")]
            if "train" in faults:
                main(["generate", "--episodes", "1", "--expert-runs", "3", "--workers", "1", "--first-seed", "50", *env,
                      "--out", str(folder / "other")])
                assert "experts differ" in _refused([*train[:2], data, str(folder / "other"), *train[3:]], capsys,
                                                    folder)
            relative = relative_edges and comm_radius is not None
            if relative_edges and not relative:
                assert "--relative-edges needs a finite" in _refused([*train, "--relative-edges"], capsys, folder)
            main([*train, *(["--relative-edges"] if relative else [])])

            dagger_ = ["dagger", "--data", data, "--init", str(folder / "bc.pt"), "--rounds", "1",
                       "--episodes-per-round", "1", "--epochs", "1", "--batch-size", "8", "--validation-episodes", "1",
                       "--out", str(folder / "dagger.pt")]
            if "dagger" in faults:
                _refused([*dagger_, "--first-seed", "1"], capsys, folder)
            main(dagger_)

            rl = ["rl", "--init", str(folder / "dagger.pt"), "--out", str(folder / "rl.pt"), *TINY_RL_ARGS,
                  *(["--gain", str(gain)] if gain else [])]
            if "rl-k-hops" in faults:
                assert "conflicts with" in _refused([*rl, "--k-hops", str(k_hops + 1)], capsys, folder)
            if "rl-seeds" in faults:
                assert "overlap" in _refused([*rl, "--validation-first-seed", "1100001"], capsys, folder)
            main(rl)

            records = {name: load_checkpoint(folder / f"{name}.pt")[1] for name in ("bc", "dagger", "rl")}
            learned, chosen = {}, {}
            for stage, metadata in records.items():
                assert metadata["env_config"] == config.to_json(), stage
                assert metadata["architecture"]["k_hops"] == k_hops, stage
                assert metadata["architecture"]["area_offsets"] == area_offsets, stage
                assert metadata["edge_radius"] == (comm_radius if relative else None), stage
                assert metadata["action_gain"] == 1.0, stage
                assert metadata["command"].startswith(f"python -m imitation {'train' if stage == 'bc' else stage} ")
                for i, (first, last) in enumerate(metadata["data"]["seed_ranges"]):
                    learned[f"{stage} data {i}"] = range(first, last + 1)
            for stage in ("bc", "dagger"):
                assert records[stage]["data"]["expert"] == expert_settings({"n_runs": 2}), stage
            first, count = records["dagger"]["validation_seeds"]
            chosen["dagger validation"] = range(first, first + count)
            first, count = records["rl"]["rl"]["validation_seeds"]
            chosen["rl validation"] = range(first, first + count)
            assert records["rl"]["rl"]["initial_gain_folded"] == (gain or 1.0)
            assert records["rl"]["initial_weights_sha256"] == records["dagger"]["weights_sha256"]
            for name, seeds in chosen.items():  # the validation sets may be shared between stages
                check_seed_use({}, {name: seeds}, learned)
            for name, seeds in learned.items():
                check_seed_use({name: seeds})
            policy = GNNPolicy.from_checkpoint(folder / "rl.pt", expected_config=config)
            assert policy.edge_radius == records["rl"]["edge_radius"]
            assert torch.isfinite(torch.as_tensor(evaluate_env(policy, config, [TEST.first]).rewards)).all()

    run()
