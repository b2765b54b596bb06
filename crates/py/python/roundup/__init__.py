"""roundup: multi-UAV multi-target roundup scenarios (the HCCL paper's) for Python.

    import roundup
    env = roundup.parallel_env("s2-simple-v4")            # a PettingZoo ParallelEnv
    obs, infos = env.reset(seed=0)
    while env.agents:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)

    venv = roundup.VectorEnv("s2-simple-v4", num_envs=1024, seed=0)   # numpy [B, N, obs]

The simulator is the Rust crate `roundup-env`; scenarios are the CLI's (`roundup scenarios`),
a scenario `.toml` file, and `--set`-style overrides (`{"target.max_speed": 1.0}` or
`target__max_speed=1.0`).
"""

from __future__ import annotations

import functools
import os
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from . import _core

__all__ = [
    "parallel_env",
    "env",
    "RoundupParallelEnv",
    "MpeTagParallelEnv",
    "VectorEnv",
    "Team",
    "load_team",
    "scenarios",
    "mix_seed",
    "component_names",
    "N_ACTIONS",
    "DEFAULT_SCENARIO",
]

N_ACTIONS: int = _core.N_ACTIONS
#: The scenario every constructor uses unless told otherwise (the CLI's default too).
DEFAULT_SCENARIO: str = _core.DEFAULT_SCENARIO
__version__: str = _core.VERSION
mix_seed = _core.mix_seed
#: The seed of the fixed evaluation episodes: evaluation episode e is reset from
#: `mix_seed(EVAL_SEED, e)`, for every run and learner (`roundup eval`).
EVAL_SEED: int = _core.EVAL_SEED
component_names = _core.component_names


def scenarios() -> List[Tuple[str, str]]:
    """`(id, description)` of every registered scenario."""
    return list(_core.scenarios())


def _int(name: str, value: Any, lo: int, hi: Optional[int] = None) -> int:
    """`value` as an int in [lo, hi]: a float (even 2.0), a string or a bool is refused with
    TypeError (never truncated), an integer out of range with ValueError; both name `name`."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer, not {value!r} ({type(value).__name__})")
    v = int(value)
    if v < lo or (hi is not None and v > hi):
        allowed = f"[{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ValueError(f"{name} must be an integer in {allowed}, not {v}")
    return v


#: The largest seed (seeds are unsigned 64-bit in Rust; the CLI records them in TOML, whose
#: integers are signed 64-bit).
MAX_SEED: int = 2**63 - 1
#: The largest episode seed of `reset` (an episode seed is the full unsigned 64-bit value the
#: CLI derives as `mix_seed(seed, episode)`, e.g. the `reset_seed` of `simulate --trace`).
MAX_EPISODE_SEED: int = 2**64 - 1


def _actions_of(actions: Dict[str, Any], agents: List[str], n_actions: int) -> np.ndarray:
    """The joint action of `agents` from a dict, every value checked: a key that is not a
    live agent is a KeyError, a value that is not an integer in [0, n_actions) a TypeError
    or ValueError naming the agent (never truncated, never wrapped through uint8)."""
    if not isinstance(actions, dict):
        raise TypeError(f"actions must be a dict of agent name to action, not {type(actions).__name__}")
    unknown = [k for k in actions if k not in agents]
    if unknown:
        raise KeyError(f"actions for agents that are not in the episode: {unknown}; agents: {agents}")
    a = np.zeros(len(agents), dtype=np.uint8)
    for i, agent in enumerate(agents):
        if agent not in actions:
            raise KeyError(f"no action for {agent}")
        a[i] = _int(f"action of {agent}", actions[agent], 0, n_actions - 1)
    return a


def _format(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def _overrides(overrides: Optional[Dict[str, Any]], kwargs: Dict[str, Any]) -> List[str]:
    """`key=value` strings from a dict (dotted keys) and keyword arguments (`__` for `.`)."""
    out = [f"{k}={_format(v)}" for k, v in (overrides or {}).items()]
    out += [f"{k.replace('__', '.')}={_format(v)}" for k, v in kwargs.items()]
    return out


class RoundupParallelEnv(ParallelEnv):
    """A roundup scenario as a PettingZoo `ParallelEnv`: agents `uav_0 … uav_{N-1}`, Box
    observations (the spec's per-UAV layout, `obs_dim` floats), Discrete(5) actions (stay,
    −x, +x, −y, +y; Discrete(6) with the call action of `uav.backoff_call_steps`),
    individual rewards (eq. 36). An episode ends for every agent at once:
    terminated when all targets are rounded up, truncated at the time limit.

    `infos[agent]` carries `comm` (the agent's row of the communication adjacency), `visible`
    (its row of the target visibility), `components` (its reward components by name),
    `captured_now` and `captured` (targets rounded up so far)."""

    metadata = {"name": "roundup_v1", "render_modes": ["rgb_array"], "is_parallelizable": True}
    #: `(width, height)` of the `rgb_array` frames: the CLI's trajectory figure (paths,
    #: captures, legend) of the episode so far.
    render_size = (480, 480)

    def __init__(
        self,
        scenario: str = DEFAULT_SCENARIO,
        overrides: Optional[Dict[str, Any]] = None,
        render_mode: Optional[str] = None,
        max_cycles: Optional[int] = None,
        **kwargs: Any,
    ):
        if max_cycles is not None:
            kwargs["max_steps"] = _int("max_cycles", max_cycles, 1)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, not {render_mode!r}")
        self._spec = (scenario, _overrides(overrides, kwargs))
        self._env = _core.Env(*self._spec)
        self._env.set_recording(render_mode is not None)
        self.render_mode = render_mode
        n = self._env.n_uavs
        self.possible_agents = [f"uav_{i}" for i in range(n)]
        self.agents: List[str] = []
        self._n, self._od, self._na = n, self._env.obs_dim, self._env.n_actions
        self._seed_rng = np.random.default_rng()
        self.metadata = dict(self.metadata, name=f"roundup_{self._env.scenario_id}")

    def __reduce__(self):
        # Pickling (e.g. to copy an env into vectorised wrappers) gives a fresh environment
        # of the same scenario and overrides, not the episode in progress.
        return (_rebuild, (self._spec, self.render_mode))

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, shape=(self._od,), dtype=np.float32)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Discrete:
        return spaces.Discrete(self._na)

    @property
    def scenario_id(self) -> str:
        return self._env.scenario_id

    @property
    def max_steps(self) -> int:
        return self._env.max_steps

    def state(self) -> np.ndarray:
        """The global state vector (spec §4.2)."""
        return np.frombuffer(self._env.state(), dtype=np.float32).copy()

    def _observations(self) -> Dict[str, np.ndarray]:
        obs = np.frombuffer(self._env.obs(), dtype=np.float32).reshape(self._n, self._od)
        return {a: obs[i].copy() for i, a in enumerate(self.agents)}

    def _infos(self, captured_now: int = 0) -> Dict[str, Dict[str, Any]]:
        n = self._n
        comm = np.frombuffer(self._env.comm(), dtype=np.uint8).reshape(n, n)
        vis = np.frombuffer(self._env.visible(), dtype=np.uint8).reshape(n, -1)
        comps = self._env.components()
        names = component_names()
        captured = sum(c is not None for c in self._env.captured_at())
        return {
            a: {
                "comm": comm[i].copy(),
                "visible": vis[i].copy(),
                "components": dict(zip(names, comps[i])),
                "captured_now": captured_now,
                "captured": captured,
            }
            for i, a in enumerate(self.agents)
        }

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is not None:
            episode_seed = _int("seed", seed, 0, MAX_EPISODE_SEED)
            self._seed_rng = np.random.default_rng(episode_seed)
        else:
            episode_seed = int(self._seed_rng.integers(0, 2**63))
        self._env.reset(episode_seed)
        self.agents = list(self.possible_agents)
        return self._observations(), self._infos()

    def step(self, actions: Dict[str, Any]):
        if not self.agents:
            raise RuntimeError("the episode is over: call reset()")
        a = _actions_of(actions, self.agents, self._na)
        terminal, truncated, captured_now = self._env.step(a.tobytes())
        rewards_arr = np.frombuffer(self._env.rewards(), dtype=np.float32)
        obs = self._observations()
        rewards = {agent: float(rewards_arr[i]) for i, agent in enumerate(self.agents)}
        terminations = {agent: bool(terminal) for agent in self.agents}
        truncations = {agent: bool(truncated) for agent in self.agents}
        infos = self._infos(captured_now)
        if terminal or truncated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def render(self) -> Optional[np.ndarray]:
        if self.render_mode is None:
            return None
        w, h = self.render_size
        rgb = np.frombuffer(self._env.frame(w, h), dtype=np.uint8)
        return rgb.reshape(h, w, 3)

    def close(self) -> None:
        pass


def _rebuild(spec, render_mode):
    env = RoundupParallelEnv.__new__(RoundupParallelEnv)
    scenario, overrides = spec
    RoundupParallelEnv.__init__(env, scenario, overrides=dict(o.split("=", 1) for o in overrides), render_mode=render_mode)
    return env


class MpeTagParallelEnv(ParallelEnv):
    """`mpe-tag-v0`: MPE `simple_tag` as `mpe2` 1.1.1 defines it (the Rust reproduction the
    parity test checks), as a PettingZoo `ParallelEnv` with mpe2's agent names
    (`adversary_0 …`, then `agent_0 …`), per-agent Box observations of mpe2's lengths and
    Discrete(5) actions (no-op, −x, +x, −y, +y). Episodes are truncated after `max_cycles`
    steps and never terminate, as in mpe2. Reset positions come from roundup's seeded
    streams, not numpy's, so a seed gives a different (equally distributed) start than mpe2."""

    metadata = {"name": "mpe_tag_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, adversaries: int = 3, good: int = 1, obstacles: int = 2, max_cycles: int = 25,
                 render_mode: Optional[str] = None):
        if render_mode is not None:
            raise ValueError("mpe-tag-v0 has no render mode (render_mode=None)")
        self._spec = (
            _int("adversaries", adversaries, 1),
            _int("good", good, 1),
            _int("obstacles", obstacles, 0),
            _int("max_cycles", max_cycles, 1),
        )
        self._env = _core.MpeTag(*self._spec)
        self.render_mode = None
        a = self._env.n_adversaries
        self.possible_agents = [f"adversary_{i}" for i in range(a)] + [
            f"agent_{i}" for i in range(self._env.n_agents - a)
        ]
        self._dims = dict(zip(self.possible_agents, self._env.obs_dims))
        self.agents: List[str] = []
        self._seed_rng = np.random.default_rng()

    def __reduce__(self):
        return (MpeTagParallelEnv, self._spec)

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, shape=(self._dims[agent],), dtype=np.float32)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Discrete:
        return spaces.Discrete(N_ACTIONS)

    @property
    def max_steps(self) -> int:
        return self._env.max_cycles

    def state(self) -> np.ndarray:
        """Every observation concatenated in agent order (mpe2's `state()`)."""
        return np.frombuffer(self._env.state(), dtype=np.float32).copy()

    def _observations(self) -> Dict[str, np.ndarray]:
        return {a: np.frombuffer(self._env.obs(i), dtype=np.float32).copy() for i, a in enumerate(self.agents)}

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is not None:
            episode_seed = _int("seed", seed, 0, MAX_EPISODE_SEED)
            self._seed_rng = np.random.default_rng(episode_seed)
        else:
            episode_seed = int(self._seed_rng.integers(0, 2**63))
        self._env.reset(episode_seed)
        self.agents = list(self.possible_agents)
        return self._observations(), {a: {} for a in self.agents}

    def step(self, actions: Dict[str, Any]):
        if not self.agents:
            raise RuntimeError("the episode is over: call reset()")
        a = _actions_of(actions, self.agents, N_ACTIONS)
        truncated = self._env.step(a.tobytes())
        obs = self._observations()
        r = self._env.rewards()
        rewards = {agent: float(r[i]) for i, agent in enumerate(self.agents)}
        terminations = {agent: False for agent in self.agents}
        truncations = {agent: bool(truncated) for agent in self.agents}
        infos = {agent: {} for agent in self.agents}
        if truncated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def render(self) -> None:
        return None

    def close(self) -> None:
        pass


def parallel_env(scenario: str = DEFAULT_SCENARIO, overrides: Optional[Dict[str, Any]] = None, **kwargs: Any):
    """The scenario `scenario` (id or `.toml` path) as a PettingZoo ParallelEnv;
    `overrides={"target.max_speed": 1.0}` or `target__max_speed=1.0` changes keys,
    `max_cycles=n` the time limit; `render_mode="rgb_array"` makes `render()` return a frame.
    `"mpe-tag-v0"` gives MPE simple_tag (`MpeTagParallelEnv`; keys `adversaries`, `good`,
    `obstacles`, `max_cycles`)."""
    if scenario == "mpe-tag-v0":
        keys = dict(overrides or {}, **kwargs)
        allowed = {"adversaries", "good", "obstacles", "max_cycles", "render_mode"}
        unknown = sorted(set(keys) - allowed)
        if unknown:
            raise ValueError(f"mpe-tag-v0: unknown key(s) {unknown}; allowed: {sorted(allowed)}")
        return MpeTagParallelEnv(**keys)
    return RoundupParallelEnv(scenario, overrides=overrides, **kwargs)


def env(scenario: str = DEFAULT_SCENARIO, overrides: Optional[Dict[str, Any]] = None, **kwargs: Any):
    """The same scenario as a PettingZoo AEC environment (agents act in turn, the step
    happens when the last has acted): `pettingzoo.utils.parallel_to_aec` of `parallel_env`."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(scenario, overrides=overrides, **kwargs))


class VectorEnv:
    """`num_envs` copies of a scenario stepped together in Rust with auto-reset: `step`
    takes actions `[B, N]` and returns numpy arrays `obs [B, N, obs_dim]`, `rewards [B, N]`,
    `terminated [B]`, `truncated [B]` (an ended environment is reset at once; `obs` is then
    its new episode's first observation) and `infos` with the episodes that ended."""

    def __init__(self, scenario: str = DEFAULT_SCENARIO, num_envs: int = 1, seed: int = 0,
                 overrides: Optional[Dict[str, Any]] = None, parallel: bool = True, **kwargs: Any):
        num_envs = _int("num_envs", num_envs, 1)
        seed = _int("seed", seed, 0, MAX_SEED)
        if not isinstance(parallel, (bool, np.bool_)):
            raise TypeError(f"parallel must be True or False, not {parallel!r}")
        self._v = _core.VectorEnv(scenario, num_envs, seed, _overrides(overrides, kwargs), bool(parallel))
        self.num_envs = self._v.num_envs
        self.n_agents = self._v.n_uavs
        self.obs_dim = self._v.obs_dim
        self.state_dim = self._v.state_dim
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(self.n_agents, self.obs_dim), dtype=np.float32)
        self.n_actions = self._v.n_actions
        self.single_action_space = spaces.MultiDiscrete([self.n_actions] * self.n_agents)

    def _obs(self) -> np.ndarray:
        return np.frombuffer(self._v.obs(), dtype=np.float32).reshape(self.num_envs, self.n_agents, self.obs_dim)

    def reset(self) -> np.ndarray:
        """The current observations (each environment was reset from its seed on creation)."""
        return self._obs()

    def state(self) -> np.ndarray:
        return np.frombuffer(self._v.state(), dtype=np.float32).reshape(self.num_envs, self.state_dim)

    def step(self, actions: np.ndarray):
        raw = np.asarray(actions)
        if raw.shape != (self.num_envs, self.n_agents):
            raise ValueError(f"actions must have shape {(self.num_envs, self.n_agents)}, not {raw.shape}")
        if raw.dtype == np.bool_ or not np.issubdtype(raw.dtype, np.integer):
            raise TypeError(f"actions must be integers in [0, {self.n_actions}), not of dtype {raw.dtype}")
        bad = (raw < 0) | (raw >= self.n_actions)
        if bad.any():
            b, i = map(int, np.argwhere(bad)[0])
            raise ValueError(
                f"action of env {b}, uav_{i} must be in [0, {self.n_actions}), not {int(raw[b, i])}"
                f" ({int(bad.sum())} actions out of range)"
            )
        a = np.ascontiguousarray(raw, dtype=np.uint8)
        self._v.step(a.tobytes())
        rewards = np.frombuffer(self._v.rewards(), dtype=np.float32).reshape(self.num_envs, self.n_agents)
        terminated = np.frombuffer(self._v.terminal(), dtype=np.uint8).astype(bool)
        truncated = np.frombuffer(self._v.truncated(), dtype=np.uint8).astype(bool)
        ended = [
            {"env": i, "success": s, "steps": k, "mean_return": r} for (i, s, k, r) in self._v.ended()
        ]
        return self._obs(), rewards, terminated, truncated, {"ended": ended}


class Team:
    """A trained team (`load_team`): the learner of a `roundup train` run directory or of a
    `models/` directory, acting as `roundup eval` plays it (weights verified against the run's
    checksums, the run's own config). Greedy by default; `epsilon > 0` is the exploring policy
    of `roundup eval --epsilon` (sampled softmax for the actor-critic learners, epsilon-greedy
    for the value learners), drawn from the stream of `seed`."""

    def __init__(self, path: Any, seed: int = 0, epsilon: float = 0.0):
        seed = _int("seed", seed, 0, MAX_SEED)
        if isinstance(epsilon, (bool, np.bool_)) or not isinstance(epsilon, (int, float, np.integer, np.floating)):
            raise TypeError(f"epsilon must be a number in [0, 1], not {epsilon!r}")
        if not 0.0 <= float(epsilon) <= 1.0:
            raise ValueError(f"epsilon must be a number in [0, 1], not {epsilon!r}")
        self._t = _core.Team(os.fspath(path), seed)
        self.epsilon = float(epsilon)
        self.agents = [f"uav_{i}" for i in range(self._t.n_agents)]

    @property
    def algo(self) -> str:
        return self._t.algo

    @property
    def scenario_id(self) -> str:
        """The scenario it was trained on (`parallel_env(team.scenario_id)` plays it)."""
        return self._t.scenario_id

    @property
    def n_agents(self) -> int:
        return self._t.n_agents

    @property
    def obs_dim(self) -> int:
        return self._t.obs_dim

    def act(self, obs: Dict[str, Any], infos: Dict[str, Dict[str, Any]]) -> Dict[str, int]:
        """Actions `{agent: int}` for a `ParallelEnv`'s `obs` and `infos` (as `reset` and `step`
        return them: the communication links an agent may use are `infos[agent]["comm"]`)."""
        o, c = [], []
        for a in self.agents:
            if a not in obs:
                raise KeyError(f"obs has no {a} (the team has {self.n_agents} agents)")
            if a not in infos or "comm" not in infos[a]:
                raise KeyError(f"infos[{a!r}]['comm'] is missing: pass the infos that reset / step returned")
            v = np.asarray(obs[a], dtype=np.float32).reshape(-1)
            if v.shape != (self.obs_dim,):
                raise ValueError(f"obs[{a!r}] must have {self.obs_dim} entries, not {v.size}")
            o.append(v)
            c.append(np.asarray(infos[a]["comm"], dtype=np.uint8).reshape(-1))
        acts = self._t.act(np.stack(o).tobytes(), np.stack(c).tobytes(), 1, self.epsilon)
        return dict(zip(self.agents, (int(x) for x in acts)))

    def act_batch(self, obs: np.ndarray, comm: np.ndarray) -> np.ndarray:
        """Actions `[B, N]` for observations `[B, N, obs_dim]` and communication links
        `[B, N, N]` (1 = linked)."""
        o = np.ascontiguousarray(obs, dtype=np.float32)
        c = np.ascontiguousarray(comm, dtype=np.uint8)
        n, od = self.n_agents, self.obs_dim
        if o.ndim != 3 or o.shape[1:] != (n, od):
            raise ValueError(f"obs must have shape [B, {n}, {od}], not {list(o.shape)}")
        if c.shape != (o.shape[0], n, n):
            raise ValueError(f"comm must have shape [{o.shape[0]}, {n}, {n}], not {list(c.shape)}")
        acts = self._t.act(o.tobytes(), c.tobytes(), o.shape[0], self.epsilon)
        return np.frombuffer(bytes(acts), dtype=np.uint8).reshape(o.shape[0], n).astype(np.int64)


def load_team(path: Any, seed: int = 0, epsilon: float = 0.0) -> Team:
    """The trained team of a run or model directory (see `Team`), e.g.
    `roundup.load_team("models/hccl-s2-simple-v4")`."""
    return Team(path, seed=seed, epsilon=epsilon)
