"""minebrake zoo (train/zoo.py): the RL Zoo recipes as RL Zoo reads them, the project's settings
kept apart, the table rendered from a results file into a page between its markers, a run
written atomically and resumed, the Lagrangian PPO's dual ascent, and a recurrent policy's
state carried from step to step by the episode runners."""

from __future__ import annotations

import argparse
import inspect
import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from gymnasium import spaces
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecEnv

from envs.registration import ENV_ID
from train import zoo as Z
from train.lagrangian import DualAscentCallback, LagrangianVecEnv

REPO = Path(__file__).resolve().parents[1]
RECIPES = Z.recipe_names()


# ---------------------------------------------------------------------------
# recipes and settings
# ---------------------------------------------------------------------------
def _rl_zoo_reading(name: str):
    """What RL Zoo's ExperimentManager makes of recipe `name`: the algorithm's kwargs, the
    env kwargs, the normalization, the wrappers and callbacks (no env is built)."""
    from rl_zoo3.exp_manager import ExperimentManager

    settings = Z.load_settings()["recipes"][name]
    em = ExperimentManager(argparse.Namespace(), settings["algo"], ENV_ID, "unused",
                           config=str(Z.recipe_path(name)), verbose=0)
    hp, _ = em.read_hyperparameters()
    kwargs, env_wrapper, callbacks, vec_wrapper = em._preprocess_hyperparams(hp)
    # the action noise, built once the env's action space is known (two actions)
    kwargs = em._preprocess_action_noise(kwargs, {}, argparse.Namespace(
        action_space=spaces.Box(-1, 1, (2,))))
    return em, kwargs, env_wrapper, callbacks, vec_wrapper


@pytest.mark.parametrize("name", RECIPES)
def test_rl_zoo_hands_the_algorithm_only_its_own_arguments(name):
    """Every key RL Zoo passes to the algorithm is one of its constructor's parameters (a key
    of the project's settings in a recipe would reach the algorithm and fail there), and
    minebrake zoo reads the recipe as RL Zoo does."""
    em, kwargs, env_wrapper, callbacks, vec_wrapper = _rl_zoo_reading(name)
    recipe = Z.load_recipe(name)
    cls = Z.algo_class(recipe.algo)
    params = set(inspect.signature(cls.__init__).parameters)
    assert set(kwargs) - {"policy"} <= params, set(kwargs) - params
    assert set(kwargs) == set(recipe.kwargs) | {"policy"} | ({"action_noise"} if recipe.noise
                                                             else set())
    if recipe.noise is not None:  # minebrake zoo builds the same noise
        ours = Z._action_noise(recipe.noise, 2)
        assert type(ours) is type(kwargs["action_noise"])
        np.testing.assert_array_equal(ours._sigma, kwargs["action_noise"]._sigma)
    assert kwargs["policy"] == recipe.policy
    assert em.env_kwargs == recipe.env_kwargs
    assert em.n_envs == recipe.n_envs
    assert em.normalize_kwargs == recipe.normalize
    assert env_wrapper is None
    assert len(callbacks) == len(recipe.callbacks)
    assert (vec_wrapper is not None) == bool(recipe.vec_env_wrappers)
    for key in ("gamma", "batch_size", "n_epochs", "buffer_size", "tau", "gradient_steps"):
        if key in kwargs:
            assert kwargs[key] == recipe.kwargs[key], key


def test_the_recipes_share_the_observation_the_reward_and_the_budget():
    settings = Z.load_settings()
    files = {r["file"] for r in settings["recipes"].values()}
    assert files == {p.name for p in Z.HYPERPARAMS_DIR.glob("*.yml")}  # no orphan recipe
    own = set(settings) - {"recipes"}
    for name in RECIPES:
        raw = Z.read_recipe(name)
        assert not own & set(raw), f"{name}: project settings {own & set(raw)} in an RL Zoo file"
        recipe = Z.load_recipe(name)
        assert recipe.n_timesteps == settings["budget_steps"], name
        assert recipe.env_kwargs["observation"] == "sensors", name
        weights = dict(recipe.env_kwargs["reward_weights"])
        assert weights.pop("stop_margin") == 100.0, name
        assert weights == ({"lock": 0.0} if recipe.needs_cost else {}), name
    assert Z.load_recipe("ppo_lagrangian").needs_cost
    assert [cls.__name__ for cls, _ in Z.load_recipe("ppo_lagrangian").callbacks] == \
        ["DualAscentCallback"]


def test_the_recipes_header_command_is_the_one_minebrake_records():
    for name in RECIPES:
        text = Z.recipe_path(name).read_text()
        cmd = Z.rl_zoo_command(name, 0, 1000).split(" -n ")[0]
        head = " ".join(line.lstrip("#").strip().rstrip("\\").strip()
                        for line in text.splitlines()[:8] if line.startswith("#"))
        assert cmd in head, name
        assert "--eval-freq -1" in head and "--eval-freq -1" in Z.rl_zoo_command(name, 0, 1)


@pytest.mark.slow
@pytest.mark.parametrize("name", RECIPES)
def test_rl_zoo_trains_the_shipped_recipe_unmodified(name, tmp_path):
    """The recorded RL Zoo command trains the recipe file as it is (a short budget: one
    PPO rollout, or past SAC's and TD3's random steps into their gradient steps) and saves
    the model; the Lagrangian PPO logs its multiplier."""
    import shlex
    import subprocess
    import sys

    algo = Z.load_settings()["recipes"][name]["algo"]
    n = 4096 if algo.startswith("ppo") else 5400
    cmd = shlex.split(Z.rl_zoo_command(name, 0, n))
    assert cmd[:3] == ["python", "-m", "rl_zoo3.train"]
    threads = str(Z.load_settings()["torch_threads"])  # the settings' one thread, as minebrake
    env = {**os.environ, "OMP_NUM_THREADS": threads, "NUMBA_NUM_THREADS": threads}
    proc = subprocess.run([sys.executable, *cmd[1:], "-f", str(tmp_path)], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    saved = tmp_path / algo / f"{ENV_ID}_1" / f"{ENV_ID}.zip"
    model = Z.algo_class(algo).load(saved, device="cpu")
    assert model.num_timesteps >= n and model._n_updates > 0  # it trained (past learning_starts)
    if Z.load_recipe(name).needs_cost:
        assert "lagrangian/" in proc.stdout and "multiplier" in proc.stdout


@pytest.mark.parametrize("name", RECIPES)
def test_a_tuning_trial_builds_the_recipe_with_rl_zoos_sampled_values(name):
    """RL Zoo's sampler of each algorithm (as its optimiser calls it) gives values the recipe
    takes: the model is built with them, the recipe's policy kwargs kept under the sampled;
    TD3's sampled action noise replaces the recipe's."""
    import optuna

    recipe = Z.load_recipe(name)
    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1)).ask()
    if recipe.algo == "td3":
        trial = optuna.trial.FixedTrial({
            "one_minus_gamma": 0.01, "batch_size_pow": 7, "learning_rate": 1e-4,
            "train_freq": 3, "tau": 0.01, "noise_type": "ornstein-uhlenbeck", "noise_std": 0.3,
            "net_arch": "small"})
    sampled = Z.sample_overrides(recipe, trial)
    _, model, venv, _, _ = Z.build_model(name, 0, overrides=sampled)
    venv.close()
    assert model.gamma == pytest.approx(sampled["gamma"])
    assert model.batch_size == sampled["batch_size"]
    for key, value in recipe.kwargs.get("policy_kwargs", {}).items():
        if key not in ("net_arch", "activation_fn"):
            assert model.policy_kwargs[key] == value, key  # e.g. the recipe's log_std_init
    if recipe.algo == "td3":
        from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

        assert isinstance(model.action_noise, OrnsteinUhlenbeckActionNoise)
        np.testing.assert_allclose(model.action_noise._sigma, [0.3, 0.3])


def test_settings_refuse_a_recipe_with_other_keys(tmp_path):
    data = yaml.safe_load(Z.SETTINGS_PATH.read_text())
    data["recipes"]["ppo"]["n_envs"] = 4
    bad = tmp_path / "settings.yml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match=r"recipe 'ppo' needs exactly algo, file and label"):
        Z.load_settings(bad)
    del data["recipes"]["ppo"]["n_envs"]
    del data["torch_threads"]
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match="missing.*torch_threads"):
        Z.load_settings(bad)


def test_an_unknown_recipe_is_named():
    with pytest.raises(ValueError, match=r"unknown recipe 'a2c'"):
        Z.load_recipe("a2c")


# ---------------------------------------------------------------------------
# the table and the page
# ---------------------------------------------------------------------------
def _results(seed_success=(0.4, 0.6)):
    """A results dict of two seeds as collect() lays it out (values made up for the test)."""
    meta = {"format": Z.FORMAT, "env_id": ENV_ID, "benchmark_version": 2,
            "suites": ["random", "faults"], "cases": [20], "recipes": ["ppo"], "seeds": [0, 1],
            "timesteps": 1000000, "references": ["slip"], "command": "minebrake zoo --algos ppo",
            "compute_s": 7200.0, "machine": {"cpu": "TestCPU"}}
    rows = [{"recipe": "ppo", "label": "PPO", "algo": "ppo", "evaluation": e, "cases": 20,
             "seeds": [0, 1], "timesteps": 1000000,
             "success": Z.spread(list(seed_success)), "paired_stop": Z.spread([0.1, 0.3]),
             "lockups": Z.spread([2, 0]), "cost": Z.spread([1.5, 2.5]),
             "train_wall_s": Z.spread([1800.0, 1800.0]), "eval_wall_s": Z.spread([60.0, 60.0]),
             "command": "minebrake zoo --algos ppo --seeds 0 1"} for e in Z.EVALUATIONS]
    refs = [{"controller": "slip", "spec": "slip", "cases": 20, "success": 0.95,
             "paired_stop": 0.04, "lockups": 1, "cost": 0.25}]
    return {"meta": meta, "rows": rows, "references": refs}


def test_the_table_shows_each_row_with_its_spread_over_the_seeds():
    md = Z.render_markdown(_results())
    lines = md.splitlines()
    bare = next(ln for ln in lines if ln.startswith("| PPO | bare |"))
    assert "50.0 % [40.0, 60.0]" in bare  # success: mean [min, max]
    assert "+20.0 % [+10.0, +30.0]" in bare  # stop vs oracle
    assert "| 2, 0 |" in bare  # lock-ups per seed
    assert "2.00 [1.50, 2.50]" in bare and "30.0 min" in bare and "| 1M |" in bare
    assert any(ln.startswith("| PPO | supervised |") for ln in lines)
    slip = next(ln for ln in lines if ln.startswith("| slip | reference |"))
    assert "95.0 %" in slip and "+4.0 %" in slip and "0.25" in slip
    assert "- PPO: `minebrake zoo --algos ppo --seeds 0 1`" in md
    assert "2.00 h of training and evaluation" in md and "TestCPU" in md
    one = Z.render_markdown(_results((0.5, None)))  # a seed without a value: over the others
    assert "| PPO | bare | 50.0 % |" in one


def test_the_table_goes_between_the_markers_and_nowhere_else(tmp_path):
    page = f"# Leaderboard\n\nbefore\n\n{Z.BEGIN}\nold table\n{Z.END}\n\nafter\n"
    block = Z.render_markdown(_results())
    new = Z.replace_between_markers(page, block)
    assert new.startswith("# Leaderboard\n\nbefore\n\n" + Z.BEGIN + "\n")
    assert new.endswith(Z.END + "\n\nafter\n")
    assert "old table" not in new
    assert Z.between_markers(new) == block
    assert Z.replace_between_markers(new, block) == new  # rendering twice changes nothing
    for bad, why in (("# no markers\n", "found it 0 times"),
                     (f"{Z.BEGIN}\n{Z.BEGIN}\n{Z.END}\n", "found it 2 times"),
                     (f"{Z.END}\nx\n{Z.BEGIN}\n", "comes before")):
        with pytest.raises(ValueError, match=why):
            Z.replace_between_markers(bad, block)


def test_render_puts_a_stored_results_file_into_a_page(tmp_path, capsys):
    from train.cli import main

    paths = Z.write_results(_results(), tmp_path)
    assert Z.read_results(paths["json"])["rows"][0]["success"]["values"] == [0.4, 0.6]
    page = tmp_path / "page.md"
    page.write_text(f"head\n{Z.BEGIN}\n{Z.END}\ntail\n")
    assert main(["zoo", "--render", str(paths["json"]), "--page", str(page)]) == 0
    assert Z.between_markers(page.read_text()) == paths["markdown"].read_text()
    assert page.read_text().startswith("head\n") and page.read_text().endswith("tail\n")
    bare = tmp_path / "bare.md"
    bare.write_text("no markers\n")
    assert main(["zoo", "--render", str(paths["json"]), "--page", str(bare)]) == 2
    assert "marker '<!-- zoo:begin -->'" in capsys.readouterr().err
    assert bare.read_text() == "no markers\n"
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"meta": {"format": "x"}}))
    with pytest.raises(ValueError, match="not a results file of minebrake zoo"):
        Z.read_results(other)


def test_the_leaderboard_page_shows_the_stored_table():
    """docs/leaderboard.md holds, between its zoo markers, the render of the stored results of
    the full table."""
    if not Z.STORED_RESULTS.is_file():
        pytest.skip(f"no stored results of the reference table ({Z.STORED_RESULTS.relative_to(REPO)}"
                    "): the full table (1M steps x 3 seeds x 5 recipes) has not been trained")
    page = (REPO / "docs" / "leaderboard.md").read_text()
    assert Z.between_markers(page) == Z.render_markdown(Z.read_results(Z.STORED_RESULTS))


def test_run_zoo_refuses_bad_arguments(tmp_path):
    for kw, why in (({"names": ["a2c"]}, "unknown recipe"), ({"seeds": [0, 0]}, "--seeds"),
                    ({"seeds": [-1]}, "--seeds"), ({"cases": [0]}, "--cases"),
                    ({"timesteps": 0}, "--timesteps"), ({"workers": 0}, "--workers")):
        args = {"names": ["ppo"], "seeds": [0], "timesteps": 10, "out": tmp_path,
                "cases": [1], "references": [], **kw}
        with pytest.raises(ValueError, match=why):
            Z.run_zoo(**args, progress=False)
    assert not any(tmp_path.iterdir())


# ---------------------------------------------------------------------------
# one run, atomic and resumed
# ---------------------------------------------------------------------------
def _no_temp_files(folder: Path) -> bool:
    return not [p for p in folder.rglob("*") if p.name.startswith(".") or "tmp" in p.name]


@pytest.mark.slow
def test_a_run_is_written_atomically_and_a_resume_skips_what_is_done(tmp_path, monkeypatch):
    import train.saving as saving

    out = tmp_path / "zoo"
    args = dict(names=["ppo"], seeds=[0], timesteps=512, out=out, cases=[1], references=[],
                progress=False)
    folder = Z.run_folder(out, "ppo", 0)
    model = folder / "model.zip"

    # 1. the model's last rename fails: no model, no temp file, the references kept
    real_replace = saving.os.replace

    def failing_replace(src, dst):
        if str(dst).endswith("model.zip"):
            raise OSError("disk full (injected)")
        return real_replace(src, dst)

    monkeypatch.setattr(saving.os, "replace", failing_replace)
    with pytest.raises(OSError, match="injected"):
        Z.run_zoo(**args)
    monkeypatch.setattr(saving.os, "replace", real_replace)
    assert not model.exists() and _no_temp_files(out)
    assert Z.references_path(out, 1).is_file()
    with pytest.raises(ValueError, match="--resume"):
        Z.run_zoo(**args)

    # 2. interrupted in the evaluation: the model is there, its evaluation is not
    real_evaluate = Z.evaluate_run

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(Z, "evaluate_run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        Z.run_zoo(**args, resume=True)
    assert model.is_file() and not Z.eval_path(folder, 1).exists() and _no_temp_files(out)
    from agents.loading import read_meta

    meta = read_meta(model)
    assert meta["timesteps"] == 512 and meta["timesteps_done"] >= 512
    assert meta["observation"] == "sensors" and meta["recipe"] == "ppo"
    stamp = model.stat().st_mtime_ns

    # 3. resumed: evaluated, not trained again
    def no_training(*a, **k):
        raise AssertionError("a resume trained a run whose model exists")

    monkeypatch.setattr(Z, "evaluate_run", real_evaluate)
    monkeypatch.setattr(Z, "train_run", no_training)
    results = Z.run_zoo(**args, resume=True)
    ev = json.loads(Z.eval_path(folder, 1).read_text())
    labels = {r["policy"] for r in ev["rows"]}
    assert labels == {Z.model_label("ppo", 0), Z.model_label("ppo", 0) + "+supervisor"}
    assert [(r["evaluation"], r["cases"]) for r in results["rows"]] == [("bare", 1),
                                                                        ("supervised", 1)]
    assert (out / "zoo.md").read_text() == Z.render_markdown(Z.read_results(out / "zoo.json"))
    assert model.stat().st_mtime_ns == stamp and _no_temp_files(out)

    # 4. resumed with everything done: nothing runs, the same table
    monkeypatch.setattr(Z, "evaluate_run", no_training)
    monkeypatch.setattr(Z, "evaluate_references", no_training)
    again = Z.run_zoo(**args, resume=True)
    assert again["rows"] == results["rows"] and again["references"] == results["references"]
    with pytest.raises(ValueError, match="trained for 512 steps, the table asks for 1024"):
        Z.run_zoo(**{**args, "timesteps": 1024}, resume=True)
    with pytest.raises(ValueError, match=r"holds the references \[\], the table asks for"):
        Z.run_zoo(**{**args, "references": ["slip"]}, resume=True)
    changed = {**Z.read_recipe("ppo"), "gamma": 0.9}  # the recipe edited since the run
    monkeypatch.setattr(Z, "read_recipe", lambda name: changed)
    with pytest.raises(ValueError, match="another version of ppo.yml"):
        Z.run_zoo(**args, resume=True)


# ---------------------------------------------------------------------------
# the Lagrangian PPO
# ---------------------------------------------------------------------------
class _Config:
    def __init__(self, lock: float) -> None:
        self.reward_weights = {"lock": lock, "stop_margin": 100.0}


class ScriptedVecEnv(VecEnv):
    """Two envs whose episodes last `length` steps with `cost` in every step's info."""

    def __init__(self, cost: float = 1.0, length: int = 3, lock: float = 0.0,
                 with_cost: bool = True) -> None:
        super().__init__(2, spaces.Box(-1, 1, (1,)), spaces.Box(-1, 1, (2,)))
        self.cost, self.length, self.with_cost = cost, length, with_cost
        self.config, self.t = _Config(lock), 0

    def reset(self):
        self.t = 0
        return np.zeros((2, 1), dtype=np.float32)

    def step_async(self, actions):
        pass

    def step_wait(self):
        self.t += 1
        done = self.t % self.length == 0
        info = {"cost": self.cost} if self.with_cost else {}
        return (np.zeros((2, 1), dtype=np.float32), np.full(2, 1.0), np.full(2, done),
                [dict(info), dict(info)])

    def close(self):
        pass

    def get_attr(self, name, indices=None):
        return [getattr(self, name)]

    def set_attr(self, name, value, indices=None):
        setattr(self, name, value)

    def env_method(self, *a, **k):
        return []

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False, False]


class _Model:
    """What a callback reads of its algorithm."""

    def __init__(self, env) -> None:
        self.env, self.num_timesteps, self.logger = env, 0, configure(None, [])

    def get_env(self):
        return self.env


def _rollout(wrapper: LagrangianVecEnv, steps: int) -> np.ndarray:
    wrapper.reset()
    rewards = []
    for _ in range(steps):
        wrapper.step_async(np.zeros((2, 2)))
        rewards.append(wrapper.step_wait()[1])
    return np.array(rewards)


def test_dual_ascent_raises_the_multiplier_over_the_limit_and_lowers_it_under_it_to_zero():
    env = ScriptedVecEnv(cost=1.0, length=3)
    wrapper = LagrangianVecEnv(env, cost_limit=1.0, multiplier_lr=0.02, multiplier_init=0.05)
    cb = DualAscentCallback()
    cb.init_callback(_Model(wrapper))
    cb.on_training_start({}, {})
    assert cb.wrapper is wrapper

    rewards = _rollout(wrapper, 6)  # 4 episodes of cost 3: 2 over the limit
    np.testing.assert_allclose(rewards, 1.0 - 0.05 * 1.0)  # the reward minus multiplier x cost
    cb.on_rollout_end()
    assert wrapper.multiplier == pytest.approx(0.05 + 0.02 * (3.0 - 1.0))
    assert cb.logger.name_to_value["lagrangian/episode_cost"] == pytest.approx(3.0)
    assert cb.logger.name_to_value["lagrangian/multiplier"] == pytest.approx(0.09)

    env.cost = 0.0  # under the limit: lowered by 0.02 a rollout, never below 0
    seen = []
    for _ in range(6):
        _rollout(wrapper, 3)
        cb.on_rollout_end()
        seen.append(wrapper.multiplier)
    np.testing.assert_allclose(seen[:4], [0.07, 0.05, 0.03, 0.01], atol=1e-12)
    assert seen[4:] == [0.0, 0.0]
    assert len(cb.history) == 7 and cb.history[0][1:] == (3.0, pytest.approx(0.09))

    wrapper.multiplier = 0.5
    _rollout(wrapper, 2)  # no episode ended since the last update: no step
    cb.on_rollout_end()
    assert wrapper.multiplier == 0.5 and len(cb.history) == 7


def test_the_lagrangian_wrapper_refuses_what_it_cannot_work_with():
    with pytest.raises(ValueError, match="set env_kwargs reward_weights lock to 0, got 20.0"):
        LagrangianVecEnv(ScriptedVecEnv(lock=20.0))
    for kw, why in (({"cost_limit": -1.0}, "cost_limit"), ({"multiplier_lr": 0.0}, "> 0"),
                    ({"multiplier_init": float("nan")}, "multiplier_init")):
        with pytest.raises(ValueError, match=why):
            LagrangianVecEnv(ScriptedVecEnv(), **kw)
    wrapper = LagrangianVecEnv(ScriptedVecEnv(with_cost=False))
    with pytest.raises(ValueError, match=r"info\['cost'\].*light_infos=False"):
        _rollout(wrapper, 1)
    cb = DualAscentCallback()
    cb.init_callback(_Model(ScriptedVecEnv()))
    with pytest.raises(ValueError, match="needs a LagrangianVecEnv"):
        cb.on_training_start({}, {})


def test_the_lagrangian_recipe_trains_on_the_penalised_reward_of_the_real_env():
    """The recipe's training env: the native env with every step's info, the penalty on the
    env's own cost (a wheel locked: 1 a control step), under VecNormalize."""
    from stable_baselines3.common.vec_env import VecNormalize

    from train.lagrangian import find_lagrangian

    recipe = Z.load_recipe("ppo_lagrangian", {"n_envs": 2})
    venv, norm = Z.make_training_env(recipe, seed=3)
    try:
        assert isinstance(norm, VecNormalize) and norm is venv
        wrapper = find_lagrangian(venv)
        wrapper.multiplier = 2.0
        wrapper.reset()
        costs, penalised = [], []
        for _ in range(150):  # full torque at once: the wheels lock
            wrapper.step_async(np.tile([1.0, 1.0], (2, 1)))
            obs, rew, done, infos = wrapper.step_wait()
            costs.append([i["cost"] for i in infos])
            penalised.append(rew)
    finally:
        venv.close()
    assert np.sum(costs) > 0  # the real env reports lock-up as cost
    twin, _ = Z.make_training_env(Z.load_recipe("ppo_lagrangian", {"n_envs": 2}), seed=3)
    try:
        inner = twin.venv.venv  # VecNormalize > Lagrangian > VecMonitor
        inner.reset()
        raw = []
        for _ in range(150):
            inner.step_async(np.tile([1.0, 1.0], (2, 1)))
            raw.append(inner.step_wait()[1])
    finally:
        twin.close()
    np.testing.assert_allclose(np.array(penalised), np.array(raw) - 2.0 * np.array(costs),
                               rtol=1e-6, atol=1e-5)


# ---------------------------------------------------------------------------
# a recurrent policy's state
# ---------------------------------------------------------------------------
class CountingPolicy:
    """Returns as its state the number of steps since the episode began; records (itself, the
    state and episode_start it is given) in the class's log, which the row copies of the
    batched runner share."""

    name = "counting"
    log: list[tuple[int, object, np.ndarray]] = []

    def __init__(self, batched: bool = False) -> None:
        self.batched = batched
        type(self).log = []

    @property
    def calls(self) -> list[tuple[object, np.ndarray]]:
        return [(s, e) for _, s, e in type(self).log]

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        starts = np.asarray(episode_start, dtype=bool).copy()
        type(self).log.append((id(self), None if state is None else np.array(state), starts))
        n = 1 if np.ndim(obs) == 1 else len(obs)
        prev = np.zeros(n) if state is None else np.asarray(state, dtype=float)
        new = np.where(starts, 1.0, prev + 1.0)
        act = np.tile([0.2, 1.0], (n, 1))
        return (act[0] if np.ndim(obs) == 1 else act), new


def test_the_episode_runner_hands_a_policy_the_state_it_returned():
    from train.benchmark import make_cases
    from train.evaluation import make_env, run_episode

    case = make_cases("random", 1)[0]
    policy = CountingPolicy()
    env = make_env(case.config, observation="sensors")
    try:
        ep, _ = run_episode(policy, env, case.seed)
    finally:
        env.close()
    assert ep.steps == len(policy.calls) > 2
    state0, start0 = policy.calls[0]
    assert state0 is None and start0.tolist() == [True]
    for k, (state, start) in enumerate(policy.calls[1:], start=1):
        assert start.tolist() == [False]
        assert state.tolist() == [float(k)]  # what the previous step returned


def test_the_batched_runner_hands_a_policy_the_state_it_returned():
    from train.batched import Job, run_episodes
    from train.benchmark import make_cases

    cases = make_cases("random", 2)
    for batched in (True, False):
        policy = CountingPolicy(batched=batched)
        eps = run_episodes(policy, [Job(c.config, c.seed, c.id, {"observation": "sensors"})
                                    for c in cases], "counting")
        if batched:  # one call for all rows: the state grows row-wise step after step
            states = [s for s, _ in policy.calls]
            assert states[0] is None and policy.calls[0][1].tolist() == [True, True]
            for k, s in enumerate(states[1:], start=1):
                assert s.tolist() == [float(k)] * 2
            assert len(policy.calls) == max(e.steps for e in eps)
        else:  # a copy a row, each with its own state
            rows: dict[int, list] = {}
            for who, s, start in CountingPolicy.log:
                rows.setdefault(who, []).append((s, start))
            assert sorted(len(r) for r in rows.values()) == sorted(e.steps for e in eps)
            for calls in rows.values():
                assert calls[0][0] is None and calls[0][1].tolist() == [True]
                for k, (s, start) in enumerate(calls[1:], start=1):
                    assert s.tolist() == [float(k)] and start.tolist() == [False]


@pytest.mark.slow
def test_a_trained_recurrent_ppo_is_evaluated_with_its_lstm_state(tmp_path, monkeypatch):
    """A RecurrentPPO of the shipped recipe (a tiny budget), loaded as the benchmark loads
    it: every step after the first gets the LSTM state the step before returned."""
    from agents.loading import load_policy
    from train.benchmark import make_cases
    from train.evaluation import make_env, run_episode

    meta = Z.train_run("ppo_lstm", 0, 64, tmp_path, overrides={"n_envs": 2, "n_steps": 32,
                                                               "batch_size": 32, "n_epochs": 1})
    assert meta["algo"] == "ppo_lstm"
    policy = load_policy(f"bare:{tmp_path / 'model.zip'}")
    model = policy.model
    seen, real = [], model.predict

    def spy(obs, state=None, episode_start=None, deterministic=False):
        out = real(obs, state=state, episode_start=episode_start, deterministic=deterministic)
        seen.append((state, out[1]))
        return out

    monkeypatch.setattr(model, "predict", spy)
    case = make_cases("random", 1)[0]
    env = make_env(case.config, observation="sensors")
    try:
        ep, _ = run_episode(policy, env, case.seed)
    finally:
        env.close()
    assert len(seen) == ep.steps > 2 and seen[0][0] is None
    for (_, returned), (given, _) in zip(seen, seen[1:]):
        assert given is returned  # the (hidden, cell) tuples of the LSTMs, handed on
    assert not np.allclose(seen[1][1][0], seen[-1][1][0])  # the memory changes


def _zoo_results(recipe: str, seeds: list[int], success: list[float], timesteps: int = 1000):
    """A small results dict in collect()'s shape: one recipe, one evaluation, one size."""
    meta = {"format": Z.FORMAT, "env_id": Z.ENV_ID, "benchmark_version": 2, "suites": ["random"],
            "cases": [20], "recipes": [recipe], "seeds": seeds, "timesteps": timesteps,
            "references": [], "command": "", "created": "", "compute_s": 10.0}
    row = {"recipe": recipe, "label": recipe.upper(), "algo": "ppo", "evaluation": "bare",
           "cases": 20, "seeds": seeds, "timesteps": timesteps, "command": "",
           **{k: Z.spread(success if k == "success" else [1.0] * len(seeds))
              for k in Z.SPREAD_KEYS}}
    return {"meta": meta, "rows": [row], "references": [{"controller": "oracle"}]}


def test_merging_seeds_joins_each_rows_values_in_seed_order_and_refuses_a_seed_twice():
    stored = _zoo_results("ppo_lstm", [0], [0.6])
    more = _zoo_results("ppo_lstm", [2, 1], [0.9, 0.7])
    merged = Z.merge_seeds(stored, more)
    (row,) = merged["rows"]
    assert row["seeds"] == [0, 1, 2] and row["success"]["values"] == [0.6, 0.7, 0.9]
    assert row["success"]["mean"] == pytest.approx(0.7333333) and row["success"]["min"] == 0.6
    assert "--seeds 0 1 2" in row["command"] and merged["meta"]["compute_s"] == 20.0
    assert merged["meta"]["seeds_per_recipe"] == {"ppo_lstm": [0, 1, 2]}
    assert merged["references"] == stored["references"]
    assert stored["rows"][0]["seeds"] == [0]  # the inputs are left as they were
    with pytest.raises(ValueError, match=r"seeds \[0\] twice"):
        Z.merge_seeds(stored, _zoo_results("ppo_lstm", [0], [0.5]))
    with pytest.raises(ValueError, match="timesteps"):
        Z.merge_seeds(stored, _zoo_results("ppo_lstm", [1], [0.5], timesteps=2000))
