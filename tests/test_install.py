"""`pip install coverage_env` without extras gives a working environment, with torch and pygame absent."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

CHECKS = textwrap.dedent(
    """
    import importlib.util, warnings
    import gymnasium, numpy as np, pettingzoo
    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import parallel_api_test

    for absent in ("torch", "pygame", "imageio"):
        assert importlib.util.find_spec(absent) is None, absent

    import coverage_env
    from benchmarks.evaluate import evaluate
    from coverage_env import CoverageConfig
    from policies import ExpertPolicy, LloydPolicy

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        parallel_api_test(pettingzoo.make("parallel", "coverage_env/Coverage-v0"), num_cycles=70)
        check_env(gymnasium.make("coverage_env/Coverage-v0").unwrapped, skip_render_check=True)
    vec = gymnasium.make_vec("coverage_env/Coverage-v0", num_envs=4)
    vec.reset(seed=0)
    vec.step(np.zeros((4, 20), dtype=np.float32))
    config = CoverageConfig(max_cycles=8)
    lloyd = evaluate(LloydPolicy(), config, [0, 1]).final_rewards
    expert = evaluate(ExpertPolicy(n_runs=2), config, [0, 1]).final_rewards
    assert np.isfinite(lloyd).all() and np.isfinite(expert).all()

    for module, extra in (("policies.gnn", "gnn"), ("imitation", "gnn")):
        try:
            importlib.import_module(module)
        except ImportError as error:
            assert f"coverage_env[{extra}]" in str(error), error
        else:
            raise AssertionError(f"{module} imported without torch")
    env = coverage_env.parallel_env(render_mode="rgb_array")
    env.reset(seed=0)
    try:
        env.render()
    except ImportError as error:
        assert "coverage_env[render]" in str(error), error
    else:
        raise AssertionError("rendered without pygame")
    print("lightweight install OK")
    """
)


@pytest.mark.slow
def test_the_env_installs_and_runs_without_torch_or_pygame(tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = str(venv / "bin" / "python")
    install = subprocess.run(
        [python, "-m", "pip", "install", "--quiet", "--disable-pip-version-check", str(ROOT)],
        capture_output=True, text=True, timeout=900,
    )
    assert install.returncode == 0, install.stdout + install.stderr
    run = subprocess.run([python, "-c", CHECKS], capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "lightweight install OK" in run.stdout
