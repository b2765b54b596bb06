"""The Python bindings against PettingZoo's own tests and against the CLI (issue 12)."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pettingzoo.test import max_cycles_test, parallel_api_test, parallel_seed_test

import roundup

ROOT = Path(__file__).resolve().parents[3]
ROUNDUP_SCENARIOS = [s for s, _ in roundup.scenarios() if s != "mpe-tag-v0"]


@pytest.mark.parametrize("scenario", ROUNDUP_SCENARIOS)
def test_parallel_api(scenario):
    parallel_api_test(roundup.parallel_env(scenario, max_cycles=60), num_cycles=200)


@pytest.mark.parametrize("scenario", ROUNDUP_SCENARIOS)
def test_parallel_seed(scenario):
    parallel_seed_test(lambda: roundup.parallel_env(scenario, max_cycles=60), num_cycles=100)


def test_max_cycles():
    max_cycles_test(roundup)


def test_mpe_tag_passes_the_pettingzoo_tests_with_mpe2_names_and_lengths():
    env = roundup.parallel_env("mpe-tag-v0")
    parallel_api_test(env, num_cycles=100)
    parallel_seed_test(lambda: roundup.parallel_env("mpe-tag-v0"))
    max_cycles_test(_MaxCyclesMpeTag)
    assert env.possible_agents == ["adversary_0", "adversary_1", "adversary_2", "agent_0"]
    obs, _ = env.reset(seed=0)
    # mpe2 simple_tag: adversaries 4 + 2·2 + 2·3 + 2·1 = 16, the good agent 14.
    assert [obs[a].shape[0] for a in env.possible_agents] == [16, 16, 16, 14]
    with pytest.raises(ValueError, match="allowed"):
        roundup.parallel_env("mpe-tag-v0", num_adversaries=3)
    with pytest.raises(ValueError, match="adversaries"):
        roundup.parallel_env("mpe-tag-v0", adversaries=0)


class _MaxCyclesMpeTag:
    """What `max_cycles_test` expects of a module: `parallel_env(max_cycles=…)` and `env(…)`."""

    @staticmethod
    def parallel_env(max_cycles):
        return roundup.parallel_env("mpe-tag-v0", max_cycles=max_cycles)

    @staticmethod
    def env(max_cycles):
        from pettingzoo.utils.conversions import parallel_to_aec

        return parallel_to_aec(roundup.parallel_env("mpe-tag-v0", max_cycles=max_cycles))


def test_overrides_reach_the_scenario_and_bad_ones_name_the_field():
    env = roundup.parallel_env("s2-simple-v1", overrides={"uavs": 9}, target__max_speed=1.0)
    assert len(env.possible_agents) == 9
    with pytest.raises(ValueError, match="target.max_speed"):
        roundup.parallel_env("s2-simple-v1", target__max_speed=-1.0)


def test_infos_carry_comm_visibility_components_and_captures():
    env = roundup.parallel_env("s2-simple-v1")
    obs, infos = env.reset(seed=3)
    a = env.agents[0]
    assert obs[a].shape == env.observation_space(a).shape and obs[a].dtype == np.float32
    assert env.state().ndim == 1
    _, _, _, _, infos = env.step({ag: 0 for ag in env.agents})
    info = infos[a]
    assert info["comm"].shape == (6,) and info["visible"].shape == (2,)
    assert set(info["components"]) == set(roundup.component_names())
    assert info["captured"] == 0


def test_rgb_array_render_is_a_frame():
    env = roundup.parallel_env("s2-simple-v1", render_mode="rgb_array")
    env.reset(seed=0)
    start = env.render()
    assert start.shape == (480, 480, 3) and start.dtype == np.uint8
    assert (start != 255).any(), "bodies are drawn"
    for _ in range(30):
        env.step({ag: 1 for ag in env.agents})
    assert (env.render() != start).any(), "the CLI's figure: the paths so far are drawn"
    assert roundup.parallel_env("s2-simple-v1").render() is None


def _cli():
    binary = os.environ.get("ROUNDUP_BIN", str(ROOT / "target" / "release" / "roundup"))
    if not Path(binary).exists():
        pytest.skip(f"no roundup binary at {binary} (cargo build --release -p roundup)")
    return binary


@pytest.mark.parametrize("policy,seed", [("random", 3), ("heuristic", 11)])
def test_an_episode_equals_the_cli_simulate_episode_bit_for_bit(tmp_path, policy, seed):
    trace = tmp_path / "trace.jsonl"
    subprocess.run(
        [_cli(), "simulate", "--scenario", "s2-simple-v1", "--policy", policy, "--episodes", "1",
         "--seed", str(seed), "--trace", str(trace)],
        check=True, capture_output=True,
    )
    lines = [json.loads(l) for l in trace.read_text().splitlines()]
    head, steps = lines[0], lines[1:]
    assert head["reset_seed"] == roundup.mix_seed(seed, 0)
    env = roundup.parallel_env("s2-simple-v1")
    obs, _ = env.reset(seed=head["reset_seed"])
    stack = lambda o: np.stack([o[a] for a in env.possible_agents]).ravel()
    assert np.array_equal(stack(obs), np.array(head["obs"], dtype=np.float32))
    for s in steps:
        obs, rew, term, trunc, infos = env.step(dict(zip(env.possible_agents, s["actions"])))
        assert np.array_equal(stack(obs), np.array(s["obs"], dtype=np.float32)), f"obs at t={s['t']}"
        got = np.array([rew[a] for a in env.possible_agents], dtype=np.float32)
        assert np.array_equal(got, np.array(s["rewards"], dtype=np.float32)), f"rewards at t={s['t']}"
        assert all(term.values()) == s["terminal"] and all(trunc.values()) == s["truncated"]
        assert infos[env.possible_agents[0]]["captured_now"] == s["captured_now"]
    assert not env.agents, "the episodes end at the same step"


def test_the_default_scenario_is_the_cli_default(tmp_path):
    trace = tmp_path / "trace.jsonl"
    subprocess.run([_cli(), "simulate", "--episodes", "1", "--seed", "5", "--trace", str(trace)],
                   check=True, capture_output=True)
    head = json.loads(trace.read_text().splitlines()[0])
    assert head["scenario"] == roundup.DEFAULT_SCENARIO
    env = roundup.parallel_env()
    obs, _ = env.reset(seed=head["reset_seed"])
    got = np.stack([obs[a] for a in env.possible_agents]).ravel()
    assert np.array_equal(got, np.array(head["obs"], dtype=np.float32))
    assert roundup.VectorEnv(num_envs=1).n_agents == len(env.possible_agents)


def test_vector_env_shapes_auto_reset_and_seeded():
    v = roundup.VectorEnv("s2-simple-v1", num_envs=8, seed=5, max_steps=20)
    w = roundup.VectorEnv("s2-simple-v1", num_envs=8, seed=5, max_steps=20)
    obs = v.reset()
    assert obs.shape == (8, 6, v.obs_dim) and obs.dtype == np.float32
    assert np.array_equal(obs, w.reset())
    rng = np.random.default_rng(0)
    ended = 0
    for t in range(45):
        a = rng.integers(0, roundup.N_ACTIONS, size=(8, 6))
        o1, r1, te1, tr1, i1 = v.step(a)
        o2, r2, te2, tr2, i2 = w.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2)
        assert r1.shape == (8, 6) and te1.shape == (8,) and tr1.dtype == bool
        ended += len(i1["ended"])
        if t == 19:
            assert (te1 | tr1).all(), "20-step episodes all end at step 20"
    assert ended >= 16, "every environment ended twice and was reset"
    with pytest.raises(ValueError, match="shape"):
        v.step(np.zeros((3, 6)))


def test_vector_env_throughput_from_python(capsys):
    """Env-steps/s of the vector env driven from Python (random actions drawn in numpy);
    the figure goes to results/bench_env.md by scripts/bench_python.sh, not asserted here."""
    v = roundup.VectorEnv("s2-simple-v1", num_envs=256, seed=0)
    a = np.zeros((256, 6), dtype=np.uint8)
    v.step(a)
    t0 = time.perf_counter()
    for _ in range(20):
        v.step(a)
    dt = time.perf_counter() - t0
    print(f"vector env: {256 * 20 / dt:.0f} env-steps/s at 256 envs")


def test_report_export_loads_into_marl_eval(tmp_path):
    """`roundup report` writes PREFIX.marl_eval.json; marl-eval's own processing reads it
    (data_process_pipeline, then the rliable matrices of its aggregate plots)."""
    mp = pytest.importorskip("marl_eval.utils.data_processing_utils")
    runs = ROOT / "results" / "learnability" / "v1c_nstep5" / "vdn"
    out = tmp_path / "r"
    subprocess.run([_cli(), "report", "--runs", str(runs), "--out", str(out)], check=True, capture_output=True)
    raw = json.loads(out.with_suffix(".marl_eval.json").read_text())
    processed = mp.data_process_pipeline(raw, metrics_to_normalize=["return"])
    assert processed["extra"]["number_of_runs"] == 2
    # The runs were made at train_every = 1; the built-in default is 2 since issue 37.
    assert processed["extra"]["algorithm_list"] == ["vdn [n_step=5; train_every=1]"]
    final, curves = mp.create_matrices_for_rliable(processed, environment_name="roundup", metrics_to_normalize=["return"])
    assert final["mean_success_rate"]["vdn [n_step=5; train_every=1]"].shape == (2, 1)


def test_ray_sweep_runs_a_grid_and_a_rerun_skips_finished_trials(tmp_path):
    """scripts/sweep_ray.py in Ray's local mode with two workers (skipped without ray[tune]):
    a 2-algorithm grid of tiny runs, reported by `roundup report`; run again, every trial is
    found finished (run_job.sh skips it) and no run directory is added."""
    pytest.importorskip("ray.tune")
    binary = _cli()
    cmd = [sys.executable, str(ROOT / "scripts" / "sweep_ray.py"), "--algos", "vdn", "idqn", "--seeds", "0",
           "--episodes", "2", "--set", "warmup=64", "final_eval_episodes=2", "eval_episodes=1",
           "--workers", "2", "--bin", binary, "--out", str(tmp_path / "runs"), "--report", str(tmp_path / "t")]
    subprocess.run(cmd, check=True, capture_output=True, timeout=600)
    dirs = sorted(p.parent for p in (tmp_path / "runs").glob("*/*/*/summary.json"))
    assert len(dirs) == 2
    rows = json.loads((tmp_path / "t.json").read_text())
    assert sorted(r["algo"] for r in rows) == ["idqn", "vdn"]
    subprocess.run(cmd, check=True, capture_output=True, timeout=600)
    assert sorted(p.parent for p in (tmp_path / "runs").glob("*/*/*/summary.json")) == dirs
    logs = "".join(p.read_text() for p in (tmp_path / "runs").glob("*/*/*.log"))
    assert logs.count('"success_rate"') >= 2


def test_a_pickled_env_is_a_fresh_env_of_the_same_scenario():
    import pickle

    env = roundup.parallel_env("s2-simple-v1", target__max_speed=1.0, max_cycles=30)
    copy = pickle.loads(pickle.dumps(env))
    assert copy.scenario_id == env.scenario_id and copy.max_steps == 30
    o1, _ = env.reset(seed=4)
    o2, _ = copy.reset(seed=4)
    assert all(np.array_equal(o1[a], o2[a]) for a in env.agents)


def test_the_call_action_widens_the_action_spaces():
    env = roundup.parallel_env("s2-simple-v3", {"uav.backoff_call_steps": 10})
    assert env.action_space("uav_0").n == roundup.N_ACTIONS + 1
    env.reset(seed=0)
    env.step({a: 5 for a in env.agents})  # a call with no pinned target is a no-op
    with pytest.raises(ValueError, match=r"uav_0 must be an integer in \[0, 5\]"):
        env.step({a: 6 for a in env.agents})
    venv = roundup.VectorEnv("s2-simple-v3", num_envs=2, overrides={"uav.backoff_call_steps": 10})
    assert list(venv.single_action_space.nvec) == [6] * venv.n_agents
    assert roundup.parallel_env("s2-simple-v3").action_space("uav_0").n == roundup.N_ACTIONS


# ---- bad input (issue 39): refused with the agent and the value, never played ----------


@pytest.mark.parametrize("bad", [2.7, 1.0, "3", float("nan"), None, True, np.float32(1.0), [1]])
def test_parallel_env_refuses_actions_that_are_not_integers(bad):
    env = roundup.parallel_env("s2-simple-v4")
    env.reset(seed=0)
    actions = {a: 0 for a in env.agents}
    actions["uav_1"] = bad
    with pytest.raises(TypeError, match="uav_1"):
        env.step(actions)


@pytest.mark.parametrize("bad", [-1, 5, 256, 261, np.int64(2**40)])
def test_parallel_env_refuses_actions_out_of_range_instead_of_wrapping(bad):
    env = roundup.parallel_env("s2-simple-v4")
    env.reset(seed=0)
    actions = {a: 0 for a in env.agents}
    actions["uav_2"] = bad
    with pytest.raises(ValueError, match=r"uav_2.*\[0, 4\]"):
        env.step(actions)


def test_parallel_env_refuses_actions_for_agents_that_do_not_exist():
    for env in (roundup.parallel_env("s2-simple-v4"), roundup.parallel_env("mpe-tag-v0")):
        env.reset(seed=0)
        actions = {a: 0 for a in env.agents}
        actions["uav_99"] = 1
        with pytest.raises(KeyError, match="uav_99"):
            env.step(actions)
    # numpy integers are integers
    env = roundup.parallel_env("s2-simple-v4")
    env.reset(seed=0)
    env.step({a: np.int64(1) for a in env.agents})


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.bool_])
def test_vector_env_refuses_actions_that_are_not_integers(dtype):
    v = roundup.VectorEnv("s2-simple-v4", num_envs=2)
    with pytest.raises(TypeError, match="dtype"):
        v.step(np.ones((2, v.n_agents), dtype=dtype))


def test_vector_env_refuses_out_of_range_actions_naming_env_and_agent():
    v = roundup.VectorEnv("s2-simple-v4", num_envs=3)
    a = np.zeros((3, v.n_agents), dtype=np.int64)
    a[2, 4] = 261  # 261 would wrap to 5 through uint8
    with pytest.raises(ValueError, match="env 2, uav_4"):
        v.step(a)
    a[2, 4] = -1
    with pytest.raises(ValueError, match="env 2, uav_4"):
        v.step(a)


@pytest.mark.parametrize(
    "make",
    [
        lambda: roundup.VectorEnv(num_envs=2.5),
        lambda: roundup.VectorEnv(num_envs="4"),
        lambda: roundup.VectorEnv(seed=1.0),
        lambda: roundup.parallel_env("s2-simple-v4", max_cycles=2.5),
        lambda: roundup.parallel_env("mpe-tag-v0", max_cycles=2.5),
        lambda: roundup.parallel_env("mpe-tag-v0", adversaries=2.0),
    ],
)
def test_sizes_that_are_not_integers_are_refused_not_truncated(make):
    with pytest.raises(TypeError, match="must be an integer"):
        make()


def test_sizes_out_of_range_and_beyond_memory_are_refused():
    with pytest.raises(ValueError, match="num_envs"):
        roundup.VectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="seed"):
        roundup.VectorEnv(seed=2**63)
    with pytest.raises(ValueError, match="GiB"):
        roundup.VectorEnv(num_envs=10**9)
    env = roundup.parallel_env("s2-simple-v4")
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=2**64)
    env.reset(seed=2**64 - 1)  # an episode seed spans the full unsigned 64-bit range


def test_an_absurd_thread_count_is_refused(tmp_path):
    code = "import roundup\ntry:\n    roundup.VectorEnv(num_envs=2)\nexcept ValueError as e:\n    print('refused', e)\n"
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=dict(os.environ, RAYON_NUM_THREADS="100000000"),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert "refused" in out.stdout and "RAYON_NUM_THREADS" in out.stdout, out.stdout + out.stderr


_MODELS = Path(__file__).resolve().parents[3] / "models"


@pytest.mark.parametrize("model", ["vdn-s2-simple-v4", "hccl-s2-simple-v4"])
def test_a_loaded_team_plays_the_evaluation_episodes_as_roundup_eval(model):
    episodes = 10
    out = subprocess.run([_cli(), "eval", "--run", str(_MODELS / model), "--episodes", str(episodes), "--json"],
                         check=True, capture_output=True, text=True)
    want = json.loads(out.stdout.strip().splitlines()[-1])
    team = roundup.load_team(_MODELS / model)
    assert team.scenario_id == "s2-simple-v4" and team.algo == model.split("-")[0]
    env = roundup.parallel_env(team.scenario_id)
    wins, steps = 0, []
    for e in range(episodes):
        obs, infos = env.reset(seed=roundup.mix_seed(roundup.EVAL_SEED, e))
        t = 0
        while env.agents:
            obs, rew, term, trunc, infos = env.step(team.act(obs, infos))
            t += 1
        if all(term.values()):
            wins += 1
            steps.append(t)
    assert wins / episodes == want["success_rate"]
    if steps:
        assert np.mean(steps) == pytest.approx(want["mean_steps"], abs=1e-9)


def test_a_loaded_team_acts_in_batches_as_one_by_one_and_refuses_bad_input():
    team = roundup.load_team(_MODELS / "hccl-s2-simple-v4")
    env = roundup.parallel_env(team.scenario_id)
    obs, infos = env.reset(seed=3)
    one = team.act(obs, infos)
    o = np.stack([obs[a] for a in team.agents])[None]
    c = np.stack([infos[a]["comm"] for a in team.agents])[None]
    batch = team.act_batch(np.repeat(o, 4, axis=0), np.repeat(c, 4, axis=0))
    assert batch.shape == (4, team.n_agents)
    assert all(list(row) == [one[a] for a in team.agents] for row in batch)
    with pytest.raises(KeyError, match="comm"):
        team.act(obs, {})
    with pytest.raises(ValueError, match="shape"):
        team.act_batch(o[:, :, :3], c)
    with pytest.raises(ValueError, match="epsilon"):
        roundup.load_team(_MODELS / "vdn-s2-simple-v4", epsilon=2.0)
    with pytest.raises(ValueError, match="bad run directory"):
        roundup.load_team(_MODELS / "no-such-model")
