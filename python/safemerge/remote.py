"""Gymnasium envs over a safemerge server (`safemerge serve`, dm_env_rpc v1 over gRPC).

    venv = gym.make_vec("SafeMerge-v0", num_envs=64, vectorization_mode="vector_entry_point",
                        server="127.0.0.1:50051", filter="adaptive")
    env = gym.make("SafeMerge-v0", server="127.0.0.1:50051")

The keywords are those of the in-process envs; the server builds the same core batch env from
them, so the same seed gives the same trajectories bit for bit. A world lives as long as its
client's connection (`close()` ends it). Needs the `remote` extra (`pip install '.[remote]'`).
"""

from __future__ import annotations

from typing import Any, Optional, Sequence, Union

import numpy as np
import gymnasium as gym
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ._config import check_keywords
from .envs import SafeMergeEnv, SafeMergeVectorEnv, _add_masks, _seed_from, _vector_reset_arguments

# Observation and action uids of a world (the server's `world.rs`): the first six observations,
# then one per info key.
_ACTION = 1
_OBS, _REWARD, _TERMINATED, _TRUNCATED, _RESET = "observation", "reward", "terminated", "truncated", "reset"
_NOT_INFO = {_OBS, _REWARD, "discount", _TERMINATED, _TRUNCATED, _RESET}


# Packed repeated fields of fixed-size elements travel as raw little-endian bytes after a tag
# (field 1, length-delimited) and a varint length: reading and writing those bytes directly
# skips a Python-level loop over the elements (dm_env_rpc's tensor_utils does the general case).
_RAW = {"floats": np.dtype("<f4"), "doubles": np.dtype("<f8"), "bools": np.dtype("u1")}


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        out.append((n & 0x7F) | (0x80 if n > 0x7F else 0))
        n >>= 7
        if not n:
            return bytes(out)


def _unpack(t, tensor_utils) -> np.ndarray:
    kind = t.WhichOneof("payload")
    if kind not in _RAW:
        return tensor_utils.unpack_tensor(t)
    raw = getattr(t, kind).SerializeToString()
    start = 1
    while raw and raw[start] & 0x80:  # skip the varint length
        start += 1
    values = np.frombuffer(raw, _RAW[kind], offset=start + 1 if raw else 0)
    values = values.astype(np.bool_) if kind == "bools" else values.astype(values.dtype.newbyteorder("="))
    return values.reshape(tuple(t.shape))


def _pack_doubles(t, values: np.ndarray) -> None:
    data = np.ascontiguousarray(values, dtype="<f8").tobytes()
    t.doubles.MergeFromString(b"\x0a" + _varint(len(data)) + data)
    t.shape.extend(values.shape)


def world_settings(num_envs: int, scenario: Any = "random", max_episode_steps: Optional[int] = None, **keywords: Any) -> dict:
    """The create_world settings (name -> value) of the in-process env's arguments. None keeps a
    default; `reward={...}` becomes `reward.<weight>` settings; a scenario is an embedded name or
    TOML text (the server reads no files), and a dict is sent as the TOML text of the scenario the
    core reads from it (the fields it leaves out at their built-in defaults, as in-process)."""
    if isinstance(scenario, dict):
        scenario = scenario_toml(scenario)
    settings = {"num_envs": int(num_envs), "scenario": scenario}
    if max_episode_steps is not None:
        settings["max_episode_steps"] = int(max_episode_steps)
    for k, v in keywords.items():
        if v is None:
            continue
        if k == "reward":
            if not isinstance(v, dict):
                raise ValueError(f"invalid value for `reward`: {v!r} (expected a dict of reward weights)")
            settings.update({f"reward.{w}": float(x) for w, x in v.items()})
        else:
            settings[k] = v
    return settings


def scenario_toml(scenario: dict) -> str:
    """A scenario dict as the TOML text of the whole scenario the core parses from it; a bad
    dict raises `ValueError` naming the field (`scenario.<field>`), as in-process."""
    from ._core import Simulator

    return Simulator(scenario).scenario_toml()


class _World:
    """One connection to a server, with one world created and joined; errors of the server
    become ValueError (bad input) or RuntimeError."""

    def __init__(self, server: str, settings: dict, timeout: float):
        import grpc
        from dm_env_rpc.v1 import connection, dm_env_rpc_pb2 as pb, tensor_utils

        self._pb, self._tensors = pb, tensor_utils
        limit = 1 << 30  # the server enforces its own limit
        options = [("grpc.max_send_message_length", limit), ("grpc.max_receive_message_length", limit)]
        channel = grpc.insecure_channel(server, options=options)
        try:
            grpc.channel_ready_future(channel).result(timeout=timeout)
        except grpc.FutureTimeoutError:
            channel.close()
            raise ConnectionError(f"no safemerge server at {server!r} (waited {timeout:g} s)") from None
        self._conn = connection.Connection(channel)
        packed = {k: tensor_utils.pack_tensor(np.asarray(v)) for k, v in settings.items()}
        self.name = self.send(pb.CreateWorldRequest(settings=packed)).world_name
        self.specs = self.send(pb.JoinWorldRequest(world_name=self.name)).specs
        self.uids = {spec.name: uid for uid, spec in self.specs.observations.items()}
        self.names = {uid: name for name, uid in self.uids.items()}
        self.action_shape = tuple(self.specs.actions[_ACTION].shape)
        self.all_uids = sorted(self.names)

    def send(self, request):
        from dm_env_rpc.v1 import error

        try:
            return self._conn.send(request)
        except error.DmEnvRpcError as e:
            kind = ValueError if e.code == 3 else RuntimeError  # google.rpc.Code INVALID_ARGUMENT
            raise kind(e.message) from None

    def reset(self, settings: dict) -> np.ndarray:
        """Resets (settings: seed, seeds, reset_mask) and starts the sequence: the observation."""
        pb = self._pb
        packed = {k: self._tensors.pack_tensor(np.asarray(v)) for k, v in settings.items()}
        self.send(pb.ResetRequest(settings=packed))
        return self.step(None, [self.uids[_OBS]])[_OBS]

    def step(self, actions: Optional[np.ndarray], uids: Sequence[int]) -> dict:
        pb = self._pb
        req = pb.StepRequest(requested_observations=uids)
        if actions is not None:
            _pack_doubles(req.actions[_ACTION], actions)
        resp = self.send(req)
        tu = self._tensors
        return {self.names[uid]: _unpack(t, tu) for uid, t in resp.observations.items()}

    def close(self):
        # Closing the connection ends the stream; the server frees the world with it.
        self._conn.close()


def _actions(world: _World, actions) -> np.ndarray:
    """(N, d) float64 actions, finite values clipped to [-1, 1] as the in-process env does
    (NaN stays, and the server names it)."""
    n, d = world.action_shape
    a = np.asarray(actions, dtype=np.float64)
    if d == 1 and a.shape == (n,):
        a = a.reshape(n, 1)
    if a.shape != (n, d):
        raise ValueError(f"wrong shape for `actions`: got {a.shape}, expected {(n, d)}")
    return np.clip(a, -1.0, 1.0)


class RemoteVectorEnv(VectorEnv):
    """N SafeMerge envs stepped on a server: the in-process `SafeMergeVectorEnv`'s behaviour
    (autoreset NEXT_STEP, `info` a dict of arrays with "_" + key masks), over dm_env_rpc."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, scenario: Any = "random", render_mode: Optional[str] = None,
                 max_episode_steps: Optional[int] = None, *, server: str, connect_timeout: float = 10.0, **keywords: Any):
        if render_mode is not None:
            raise ValueError(f"invalid value for `render_mode`: {render_mode!r} (a remote env does not render)")
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"invalid value for `num_envs`: {num_envs!r} (expected an int >= 1)")
        check_keywords(keywords, ("num_envs", "scenario", "render_mode", "max_episode_steps", "server", "connect_timeout"))
        self._world = _World(server, world_settings(num_envs, scenario, max_episode_steps, **keywords), connect_timeout)
        self.num_envs = int(num_envs)
        self.render_mode = None
        specs = self._world.specs
        n_act = self._world.action_shape[1]
        n_obs = specs.observations[self._world.uids[_OBS]].shape[1]
        self.single_action_space = spaces.Box(-1.0, 1.0, (n_act,), np.float32)
        self.single_observation_space = spaces.Box(-1.0, 1.0, (n_obs,), np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._step_uids = [u for u in self._world.all_uids if self._world.names[u] != "discount"]
        self._needs_reset = True
        self._core_seeded = False

    def reset(self, *, seed: Optional[Union[int, Sequence[Optional[int]]]] = None, options: Optional[dict] = None):
        settings: dict = {}
        mask, seeds, seed = _vector_reset_arguments(self, seed, options)
        if mask is not None:
            settings["reset_mask"] = mask
        if seeds is not None:
            settings["seeds"] = np.array([-1 if s is None else int(s) for s in seeds], dtype=np.int64)
        elif seed is not None:
            settings["seed"] = np.int64(seed)
        obs = self._world.reset(settings)
        self._core_seeded = True
        self._needs_reset = False
        return obs, {}

    def step(self, actions):
        if self._needs_reset:
            raise ResetNeeded("Cannot call env.step() before calling env.reset()")
        out = self._world.step(_actions(self._world, actions), self._step_uids)
        info = {key: value for key, value in out.items() if key not in _NOT_INFO}
        info = _add_masks(info, ["_" + key for key in info], out[_RESET])
        return out[_OBS], out[_REWARD], out[_TERMINATED], out[_TRUNCATED], info

    def close_extras(self, **kwargs):
        self._world.close()


class RemoteEnv(gym.Env):
    """One SafeMerge env stepped on a server (a world of one env whose time limit is
    Gymnasium's `TimeLimit`, as in-process): `SafeMergeEnv`'s behaviour over dm_env_rpc."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: Any = "random", render_mode: Optional[str] = None, *, server: str,
                 connect_timeout: float = 10.0, **keywords: Any):
        if render_mode is not None:
            raise ValueError(f"invalid value for `render_mode`: {render_mode!r} (a remote env does not render)")
        check_keywords(keywords, ("scenario", "render_mode", "server", "connect_timeout"))
        settings = {**world_settings(1, scenario, **keywords), "time_limit": False}
        self._world = _World(server, settings, connect_timeout)
        n_act = self._world.action_shape[1]
        n_obs = self._world.specs.observations[self._world.uids[_OBS]].shape[1]
        self.action_space = spaces.Box(-1.0, 1.0, (n_act,), np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, (n_obs,), np.float32)
        self._step_uids = [u for u in self._world.all_uids if self._world.names[u] not in ("discount", _TRUNCATED)]
        self._needs_reset = True
        self._core_seeded = False

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        if seed is None and not self._core_seeded:
            seed = _seed_from(self.np_random)
        obs = self._world.reset({} if seed is None else {"seed": np.int64(seed)})
        self._core_seeded = True
        self._needs_reset = False
        return obs[0], {}

    def step(self, action):
        # After an episode's end the in-process env steps on in the ended episode; this one asks
        # for reset() instead, on purpose. The server's world is a batch env that autoresets
        # (NEXT_STEP, dm_env's sequences: the step after a LAST one starts a new sequence), so a
        # step here would silently return the first step of a new episode from a fresh start, not
        # the ended episode going on. Gymnasium leaves stepping past an end undefined; an error is
        # the answer that cannot be mistaken for the in-process one.
        if self._needs_reset:
            raise ResetNeeded("Cannot call env.step() before calling env.reset() (also after an episode's end)")
        a = np.asarray(action, dtype=np.float64).reshape(1, -1)
        out = self._world.step(_actions(self._world, a), self._step_uids)
        terminated = bool(out[_TERMINATED][0])
        # The world would start the next episode at the next step; Gymnasium asks for reset().
        self._needs_reset = terminated
        info = {k: v[0].item() for k, v in out.items() if k not in _NOT_INFO}
        return out[_OBS][0], float(out[_REWARD][0]), terminated, False, info

    def close(self):
        self._world.close()


def make_env(server: Optional[str] = None, **keywords: Any) -> gym.Env:
    """The entry point of the registered ids: `SafeMergeEnv`, or `RemoteEnv` with `server=`."""
    if server is None:
        return SafeMergeEnv(**keywords)
    return RemoteEnv(server=server, **keywords)


def make_vector_env(num_envs: int = 1, server: Optional[str] = None, **keywords: Any) -> VectorEnv:
    """The vector entry point: `SafeMergeVectorEnv`, or `RemoteVectorEnv` with `server=`."""
    if server is None:
        return SafeMergeVectorEnv(num_envs, **keywords)
    return RemoteVectorEnv(num_envs, server=server, **keywords)


# gym.make reads the creator's render modes: those of the in-process env (the default).
make_env.metadata = SafeMergeEnv.metadata
