"""The batched runner (train.batched) runs the episodes of the one-case path: every case a row
of the batched env, the compiled controllers and the learned one in one call for all rows, a
controller written for one observation row by row."""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
import pytest

from train.batched import Job, RowExactModel, run_episodes, takes_batches
from train.benchmark import SUITES, make_cases, run_benchmark
from train.benchmark.running import _case_env_kwargs, case_blocks, load
from train.evaluation import _policy_env_kwargs, make_env, run_episode


def _one_case(policy, label, cases):
    out = []
    for c in cases:
        env = make_env(c.config, **_policy_env_kwargs(policy, _case_env_kwargs(policy, c)))
        try:
            out.append(run_episode(policy, env, c.seed, c.id, label)[0])
        finally:
            env.close()
    return out


def _jobs(policy, cases):
    return [Job(c.config, c.seed, c.id, _case_env_kwargs(policy, c)) for c in cases]


def test_the_benchmark_rows_are_the_one_case_paths_bit_for_bit():
    """Every suite, the compiled controllers, the oracle and best-fixed row by row: the same
    row dicts, value for value."""
    specs = ["slip", "slip-bare", "best-fixed+magnet"]
    batched = run_benchmark(specs, SUITES, cases=2, workers=1, batched=True)
    one = run_benchmark(specs, SUITES, cases=2, workers=1, batched=False)
    assert [(r["case"], r["policy"]) for r in batched] == [(r["case"], r["policy"]) for r in one]
    assert {r["policy"] for r in batched} == {"slip", "slip-bare", "best-fixed+magnet", "oracle"}
    for a, b in zip(batched, one):
        assert a == b, (a["case"], a["policy"], {k: (a[k], b[k]) for k in a if a[k] != b[k]})
    assert any(r["supervised"] and r["fault_active"] for r in batched)  # faults were run


def test_the_learned_controller_runs_batched_with_the_one_case_paths_episodes():
    policy, label = load("default")
    assert takes_batches(policy) and takes_batches(policy.inner)
    cases = make_cases("stress", 3) + make_cases("faults", 3)
    ref = _one_case(policy, label, cases)
    new = run_episodes(policy, _jobs(policy, cases), label)
    for a, b in zip(ref, new):
        assert asdict(a) == asdict(b), a.scenario


@pytest.mark.slow
def test_the_learned_controller_on_the_first_20_cases_of_every_suite():
    """The torch policy in batches: the same outcome and, to float tolerance, the same
    episode as the one-case path on the first 20 cases of every suite."""
    policy, label = load("default")
    for suite in SUITES:
        cases = make_cases(suite, 20)
        ref = _one_case(policy, label, cases)
        new = run_episodes(policy, _jobs(policy, cases), label)
        for a, b in zip(ref, new):
            assert (a.success, a.stopped, a.end_reason, a.steps) == \
                (b.success, b.stopped, b.end_reason, b.steps), a.scenario
            for k in ("distance_m", "episode_return", "peak_slip", "magnet_on_s"):
                assert math.isclose(getattr(a, k), getattr(b, k), rel_tol=1e-6, abs_tol=1e-9), \
                    (a.scenario, k)


def test_row_exact_model_gives_each_row_its_one_row_prediction():
    policy, _ = load("default-bare")
    model = policy.sb3.model
    exact = RowExactModel(model)
    assert exact.layers is not None
    obs = np.random.default_rng(3).standard_normal((17, model.observation_space.shape[0]))
    obs = obs.astype(np.float32)
    batch, _ = exact.predict(obs, deterministic=True)
    rows = np.stack([model.predict(o[None], deterministic=True)[0][0] for o in obs])
    assert batch.shape == rows.shape and np.array_equal(batch, rows)


class OneVector:
    """A controller written for one observation vector (docs/controllers.md), with memory."""

    name = "one-vector"
    env_kwargs = {"observation": "sensors", "per_axle": True}

    def __init__(self):
        self.bound = None
        self.reset()

    def bind(self, env):
        self.bound = env.unwrapped.config

    def reset(self):
        self.torque = 0.0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        if obs.shape != (16,) or np.shape(episode_start) != (1,):
            raise AssertionError(f"one observation expected, got {obs.shape}")
        self.torque = min(self.torque + 0.1, 0.8 - 0.5 * float(obs[3] > 0.6))
        return np.array([self.torque * 2 - 1, self.torque * 2 - 1, 1.0], np.float32), state


def test_a_controller_for_one_vector_runs_row_by_row_with_its_own_copy():
    policy = OneVector()
    assert not takes_batches(policy)
    cases = make_cases("sensors", 3) + make_cases("faults", 2)
    ref = _one_case(policy, "one-vector", cases)
    new = run_episodes(policy, _jobs(policy, cases), "one-vector")
    assert [asdict(e) for e in new] == [asdict(e) for e in ref]
    # the rows ran on copies; the supervisor around it (not batched either) too
    from agents.supervisor import Supervisor

    sup = Supervisor(OneVector())
    assert not takes_batches(sup)
    ref = _one_case(sup, "sup", cases)
    assert [asdict(e) for e in run_episodes(sup, _jobs(sup, cases), "sup")] == \
        [asdict(e) for e in ref]


def test_the_blocks_follow_the_suites_not_the_workers():
    cases = make_cases("random", 40) + make_cases("adhesion", 7)
    blocks = case_blocks(cases)
    assert [len(b) for b in blocks] == [20, 20, 7]
    assert all(len({c.suite for c in b}) == 1 for b in blocks)
    assert [c for b in blocks for c in b] == cases


def test_bad_input_is_named():
    policy, label = load("slip")
    with pytest.raises(ValueError, match="max_rows"):
        run_episodes(policy, [], label, max_rows=0)

    class Bad(OneVector):
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.zeros(2, np.float32), state

    case = make_cases("random", 1)[0]
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        run_episodes(Bad(), [Job(case.config, case.seed)], "bad")
