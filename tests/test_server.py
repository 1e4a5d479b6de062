"""The dm_env_rpc server (`safemerge serve`) and its Gymnasium client (`safemerge.remote`).

Every test talks to a real server process that a fixture starts on a free loopback port
(`--port 0`, the address read from its first line) and stops with SIGTERM."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

pytest.importorskip("dm_env_rpc")
import grpc  # noqa: E402
import gymnasium as gym  # noqa: E402
from dm_env_rpc.v1 import compliance, connection, dm_env_adaptor, dm_env_rpc_pb2 as pb, error, tensor_utils  # noqa: E402
from gymnasium.error import ResetNeeded  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import safemerge  # noqa: E402,F401  (registers the ids)
from safemerge.bench_server import start_server  # noqa: E402

MAX_MESSAGE = 1 << 20


@pytest.fixture(scope="module")
def server():
    s = start_server("--max-message-bytes", str(MAX_MESSAGE))
    _ADDR[0] = s.addr
    yield s
    assert s.stop() == 0


_ADDR = [None]


def connect(addr: str) -> connection.Connection:
    channel = grpc.insecure_channel(addr, options=[("grpc.max_send_message_length", 1 << 26)])
    grpc.channel_ready_future(channel).result(timeout=10)
    return connection.Connection(channel)


def pack(x):
    return tensor_utils.pack_tensor(np.asarray(x))


# --- dm_env_rpc's compliance suites -----------------------------------------------------------


class _Connected:
    """A connection per test, and a world of two envs when the suite needs one."""

    world_settings = {"num_envs": 2}

    def setUp(self):
        super().setUp()
        self._connection = connect(_ADDR[0])
        self._world = self._connection.send(
            pb.CreateWorldRequest(settings={k: pack(v) for k, v in self.world_settings.items()})
        ).world_name

    def tearDown(self):
        try:
            super().tearDown()
        finally:
            self._connection.send(pb.LeaveWorldRequest())
            self._connection.send(pb.DestroyWorldRequest(world_name=self._world))
            self._connection.close()

    @property
    def connection(self):
        return self._connection

    @property
    def world_name(self):
        return self._world


@pytest.mark.usefixtures("server")
class TestCreateDestroyWorld(compliance.CreateDestroyWorld):
    def setUp(self):
        super().setUp()
        self._connection = connect(_ADDR[0])

    def tearDown(self):
        self._connection.close()
        super().tearDown()

    @property
    def connection(self):
        return self._connection

    @property
    def required_world_settings(self):
        return {}

    @property
    def invalid_world_settings(self):
        return {
            "fitler": pack("adaptive"),
            "filter": pack("adaptve"),
            "num_envs": pack(0),
            "alpha": pack(np.nan),
            "scenario": pack("/etc/passwd"),
            "k_nearest": pack("four"),
        }

    @property
    def has_multiple_world_support(self):
        return True


@pytest.mark.usefixtures("server")
class TestJoinLeaveWorld(_Connected, compliance.JoinLeaveWorld):
    @property
    def invalid_join_settings(self):
        return {"num_envs": pack(3)}


@pytest.mark.usefixtures("server")
class TestStep(_Connected, compliance.Step):
    def setUp(self):
        super().setUp()
        self._specs = self._connection.send(pb.JoinWorldRequest(world_name=self._world)).specs

    @property
    def specs(self):
        return self._specs

    @property
    def required_actions(self):
        return {1: pack(np.zeros((2, 1)))}


@pytest.mark.usefixtures("server")
class TestReset(_Connected, compliance.Reset):
    def join_world(self):
        return self._connection.send(pb.JoinWorldRequest(world_name=self._world)).specs


@pytest.mark.usefixtures("server")
class TestResetWorld(_Connected, compliance.ResetWorld):
    pass


def test_dm_env_adaptor_runs_episodes_as_the_in_process_env(server):
    """dm_env's view: first, mid and last steps, rewards and discounts from the world's specs,
    the same numbers as the in-process vector env of one env (seed 0 is the world's default)."""
    conn = connect(server.addr)
    world = conn.send(pb.CreateWorldRequest(settings={"filter": pack("fixed")})).world_name
    specs = conn.send(pb.JoinWorldRequest(world_name=world)).specs
    env = dm_env_adaptor.DmEnvAdaptor(conn, specs)
    ref = gym.make_vec("SafeMerge-v0", num_envs=1, vectorization_mode="vector_entry_point", filter="fixed")
    ref.reset(seed=0)  # the world's creation (seed 0)...
    ref_obs, _ = ref.reset()  # ...then the adaptor's unseeded reset
    ts = env.reset()
    assert ts.first()
    np.testing.assert_array_equal(ts.observation["observation"], ref_obs)
    assert env.action_spec()["action"].shape == (1, 1)
    rng = np.random.default_rng(0)
    lengths, steps = [], 0
    while len(lengths) < 2:
        a = rng.uniform(-1, 1, (1, 1))
        ts = env.step({"action": a})
        r_obs, r_rew, r_term, r_trunc, _ = ref.step(a)
        steps += 1
        np.testing.assert_array_equal(ts.observation["observation"], r_obs)
        np.testing.assert_array_equal(ts.reward, r_rew)
        np.testing.assert_array_equal(ts.discount, np.where(r_term, 0.0, 1.0))
        if ts.last():
            assert r_term[0] or r_trunc[0]
            lengths.append(steps)
            steps = 0
            ts = env.reset()
            ref_obs, _ = ref.reset()
            np.testing.assert_array_equal(ts.observation["observation"], ref_obs)
        else:
            assert not (r_term[0] or r_trunc[0])
    assert all(0 < n <= 300 for n in lengths)
    env.close()
    ref.close()


# --- the Gymnasium client ---------------------------------------------------------------------


def _rollout_vec(venv, seed, steps, rng_seed=1, scale=1.5):
    rng = np.random.default_rng(rng_seed)
    out = [venv.reset(seed=seed)[0]]
    for _ in range(steps):
        out.append(venv.step(rng.uniform(-scale, scale, venv.action_space.shape)))
    return out


def _assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        if isinstance(x, tuple):
            for u, v in zip(x[:4], y[:4]):
                np.testing.assert_array_equal(u, v)
                assert np.asarray(u).dtype == np.asarray(v).dtype
            assert sorted(x[4]) == sorted(y[4])
            for k in x[4]:
                np.testing.assert_array_equal(x[4][k], y[4][k], err_msg=k)
        else:
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("keywords", [{}, {"filter": "backup", "action": "accel_alpha", "k_nearest": 2, "reward": {"w_speed": 0.3}}])
def test_vector_env_is_bit_identical_to_in_process(server, keywords):
    """Actions beyond [-1, 1] (clipped alike), episode ends and NEXT_STEP autoresets included."""
    ref = gym.make_vec("SafeMerge-v0", num_envs=6, vectorization_mode="vector_entry_point", **keywords)
    rem = gym.make_vec("SafeMerge-v0", num_envs=6, vectorization_mode="vector_entry_point", server=server.addr, **keywords)
    assert rem.single_observation_space == ref.single_observation_space
    assert rem.single_action_space == ref.single_action_space
    a, b = _rollout_vec(ref, 7, 400), _rollout_vec(rem, 7, 400)
    assert any(t[2].any() or t[3].any() for t in a[1:])  # episodes did end
    _assert_same(a, b)
    # Per-env seeds, a reset mask, and unseeded resets continue the same streams.
    for kwargs in [dict(seed=[3, None, 5, 6, None, 8]), dict(options={"reset_mask": np.array([True, False] * 3)}), {}]:
        np.testing.assert_array_equal(ref.reset(**kwargs)[0], rem.reset(**kwargs)[0])
        a = [ref.step(np.full((6, ref.single_action_space.shape[0]), 0.3)) for _ in range(20)]
        b = [rem.step(np.full((6, rem.single_action_space.shape[0]), 0.3)) for _ in range(20)]
        _assert_same(a, b)
    ref.close()
    rem.close()


def test_single_env_is_bit_identical_and_passes_the_checker(server):
    rem = gym.make("SafeMerge-v0", server=server.addr, filter="adaptive")
    check_env(rem.unwrapped, skip_render_check=True)
    ref = gym.make("SafeMerge-v0", filter="adaptive")
    trajectories = []
    for env in (ref, rem):
        rng = np.random.default_rng(3)
        obs, _ = env.reset(seed=11)
        traj = [obs]
        episodes = 0
        while episodes < 3:
            obs, r, term, trunc, info = env.step(rng.uniform(-1.2, 1.2, (1,)).astype(np.float32))
            traj.append((obs, r, term, trunc, info))
            if term or trunc:
                episodes += 1
                traj.append(env.reset()[0])
        trajectories.append(traj)
    a, b = trajectories
    assert len(a) == len(b)
    for x, y in zip(a, b):
        if isinstance(x, tuple):
            np.testing.assert_array_equal(x[0], y[0])
            assert x[1:4] == y[1:4]
            assert x[4].keys() == y[4].keys()
            for k in x[4]:
                assert x[4][k] == y[4][k] or (np.isnan(x[4][k]) and np.isnan(y[4][k])), k
                assert type(x[4][k]) is type(y[4][k]), k
        else:
            np.testing.assert_array_equal(x, y)
    rem.close()
    ref.close()


def test_a_dict_scenario_runs_remotely_as_in_process(server):
    # The in-process env takes a scenario dict; the remote one sends it as the TOML text of the
    # same scenario: the same trajectories bit for bit.
    scn = safemerge.load_scenario("random")
    scn["filter"]["alpha"] = 0.3
    scn["random"]["n_merging"] = [2, 2]
    out = []
    for kw in ({}, {"server": server.addr}):
        venv = gym.make_vec("SafeMerge-v0", num_envs=4, vectorization_mode="vector_entry_point", scenario=scn, max_episode_steps=60, **kw)
        out.append(_rollout_vec(venv, 5, 130))
        venv.close()
    _assert_same(*out)
    env = gym.make("SafeMerge-v0", server=server.addr, scenario={"steps": 5})
    ref = gym.make("SafeMerge-v0", scenario={"steps": 5})
    np.testing.assert_array_equal(env.reset(seed=2)[0], ref.reset(seed=2)[0])
    env.close()


def test_a_remote_env_asks_for_reset_after_an_episode_ends(server):
    # In-process, a step after the end goes on in the ended episode; the server's world would
    # start a new one at that step, so the remote env raises ResetNeeded (remote.py says why).
    local = gym.make("SafeMerge-v0").unwrapped
    remote = gym.make("SafeMerge-v0", server=server.addr).unwrapped
    full = np.ones(1, np.float32)
    ends = []
    for env in (local, remote):
        env.reset(seed=1)
        for k in range(400):
            *_, terminated, _, info = env.step(full)
            if terminated:
                ends.append((k, info["success"], info["collision"]))
                break
    assert len(ends) == 2 and ends[0] == ends[1]  # the same episode, ended at the same step
    assert local.step(full)[2]  # steps on, still terminated
    with pytest.raises(ResetNeeded, match="after an episode's end"):
        remote.step(full)
    obs, _ = remote.reset(seed=1)
    np.testing.assert_array_equal(obs, local.reset(seed=1)[0])
    remote.step(full)
    remote.close()


def test_two_clients_at_once(server):
    """Two clients stepping at the same time in two threads each see their own world."""
    refs = [_rollout_vec(gym.make_vec("SafeMerge-v0", num_envs=n, vectorization_mode="vector_entry_point"), s, 150, s)
            for n, s in [(3, 1), (5, 2)]]
    results = [None, None]

    def run(i, n, s):
        venv = gym.make_vec("SafeMerge-v0", num_envs=n, vectorization_mode="vector_entry_point", server=server.addr)
        results[i] = _rollout_vec(venv, s, 150, s)
        venv.close()

    threads = [threading.Thread(target=run, args=(i, n, s)) for i, (n, s) in enumerate([(3, 1), (5, 2)])]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for ref, res in zip(refs, results):
        _assert_same(ref, res)


# --- limits, a killed client, bad requests, signals -------------------------------------------

_CLIENT = textwrap.dedent(
    """
    import sys, time, numpy as np, gymnasium as gym, safemerge
    venv = gym.make_vec("SafeMerge-v0", num_envs=8, vectorization_mode="vector_entry_point", server=sys.argv[1])
    venv.reset(seed=0)
    for _ in range(10):
        venv.step(np.zeros((8, 1)))
    print("mid-episode", flush=True)
    time.sleep(600)
    """
)


def _create(conn, **settings):
    return conn.send(pb.CreateWorldRequest(settings={k: pack(v) for k, v in settings.items()})).world_name


def test_a_killed_client_frees_its_world_and_others_go_on():
    srv = start_server("--max-worlds", "2")
    client = subprocess.Popen([sys.executable, "-c", _CLIENT, srv.addr], stdout=subprocess.PIPE, text=True)
    try:
        assert client.stdout.readline().strip() == "mid-episode"
        other = gym.make_vec("SafeMerge-v0", num_envs=2, vectorization_mode="vector_entry_point", server=srv.addr)
        ref = gym.make_vec("SafeMerge-v0", num_envs=2, vectorization_mode="vector_entry_point")
        first_ref, first = ref.reset(seed=4)[0], other.reset(seed=4)[0]
        np.testing.assert_array_equal(first_ref, first)
        probe = connect(srv.addr)
        with pytest.raises(error.DmEnvRpcError) as full:
            _create(probe)
        assert "limit of 2 worlds" in full.value.message
        client.kill()
        client.wait()
        deadline = time.monotonic() + 10
        while True:  # the server sees the connection go within moments
            try:
                name = _create(probe)
                break
            except error.DmEnvRpcError:
                assert time.monotonic() < deadline, "the killed client's world was not freed"
                time.sleep(0.05)
        probe.send(pb.DestroyWorldRequest(world_name=name))
        for _ in range(50):
            a = np.full((2, 1), -0.5)
            _assert_same([ref.step(a)], [other.step(a)])
        other.close()
        probe.close()
    finally:
        if client.poll() is None:
            client.kill()
            client.wait()
        client.stdout.close()
        assert srv.stop() == 0


def test_malformed_requests_get_clear_errors_and_the_server_goes_on(server):
    conn = connect(server.addr)

    def fails(request, pattern):
        with pytest.raises(error.DmEnvRpcError) as e:
            conn.send(request)
        assert re.search(pattern, e.value.message), e.value.message

    fails(pb.CreateWorldRequest(settings={"fitler": pack("adaptive")}), "unknown setting `fitler`")
    fails(pb.CreateWorldRequest(settings={"filter": pack("adaptve")}), "invalid value for `filter`: \"adaptve\"")
    fails(pb.CreateWorldRequest(settings={"num_envs": pack(10**9)}), r"`num_envs`: 1000000000 \(expected an int in 1..=8192\)")
    fails(pb.CreateWorldRequest(settings={"scenario": pack("/etc/passwd")}), "`scenario`")
    fails(pb.JoinWorldRequest(world_name="world-nowhere"), 'no world named "world-nowhere"')
    fails(pb.ResetWorldRequest(world_name="world-nowhere"), 'no world named "world-nowhere"')
    fails(pb.StepRequest(), "no world joined")
    world = _create(conn, num_envs=3)
    conn.send(pb.JoinWorldRequest(world_name=world))
    conn.send(pb.StepRequest())  # the sequence's start
    fails(pb.StepRequest(actions={1: pack(np.zeros((2, 1)))}), r"shape \[2, 1\], expected \[3, 1\]")
    fails(pb.StepRequest(actions={1: pack(np.zeros((3, 1), np.float32))}), "dtype float, expected double")
    fails(pb.StepRequest(actions={1: pack(np.array([[0.0], [np.nan], [0.0]]))}), r"`action\[1, 0\]` = NaN is not a finite number")
    fails(pb.StepRequest(actions={1: pack(np.array([[0.0], [0.0], [2.0]]))}), r"`action\[2, 0\]` = 2 is outside")
    fails(pb.StepRequest(actions={9: pack(np.zeros((3, 1)))}), "unknown action uid 9")
    fails(pb.ResetRequest(settings={"seeds": pack([1, 2])}), "`seeds`")
    fails(pb.ResetRequest(settings={"sed": pack(1)}), "unknown reset setting `sed`")
    # An oversized message: the transport refuses it before decoding, with a gRPC status that
    # names the size and the limit...
    with pytest.raises(grpc.RpcError) as big:
        conn.send(pb.CreateWorldRequest(settings={"scenario": pack("x" * (2 * MAX_MESSAGE))}))
    assert big.value.code() == grpc.StatusCode.OUT_OF_RANGE
    assert f"the limit is: {MAX_MESSAGE} bytes" in big.value.details()
    conn.close()
    # ...and the server serves on (that connection's world went with it).
    venv = gym.make_vec("SafeMerge-v0", num_envs=2, vectorization_mode="vector_entry_point", server=server.addr)
    venv.reset(seed=0)
    venv.step(np.zeros((2, 1)))
    with pytest.raises(ValueError, match="not a finite number"):
        venv.step(np.array([[0.0], [np.nan]]))
    with pytest.raises(ValueError, match="wrong shape for `actions`"):
        venv.step(np.zeros((3, 1)))
    venv.close()
    with pytest.raises(ValueError, match="invalid value for `filter`"):
        gym.make("SafeMerge-v0", server=server.addr, filter="adaptve")
    with pytest.raises(ValueError, match=r"scenario\.bogus"):
        gym.make("SafeMerge-v0", server=server.addr, scenario={"bogus": 1})


def test_server_stops_on_sigint_it_inherited_ignored():
    """A server a script started in the background (which ignores SIGINT in its jobs, and Python
    keeps an inherited SIG_IGN) still stops on SIGINT."""
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)  # the child inherits it
    try:
        srv = start_server()
    finally:
        signal.signal(signal.SIGINT, before)
    assert srv.stop(signal.SIGINT) == 0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_server_stops_cleanly_on_a_signal_with_a_client_connected(sig):
    srv = start_server()
    venv = gym.make_vec("SafeMerge-v0", num_envs=2, vectorization_mode="vector_entry_point", server=srv.addr)
    venv.reset(seed=0)
    assert srv.stop(sig) == 0
    with pytest.raises(Exception):
        venv.step(np.zeros((2, 1)))
    venv.close()


def test_serve_binds_loopback_by_default_and_reports_bad_limits():
    srv = start_server()
    try:
        assert srv.addr.startswith("127.0.0.1:")
    finally:
        assert srv.stop() == 0
    with pytest.raises(ValueError, match="`max_worlds`: 0"):
        safemerge.serve(port=0, max_worlds=0)
    with pytest.raises(OSError, match="cannot listen"):
        safemerge.serve(host="256.0.0.1", port=0)
