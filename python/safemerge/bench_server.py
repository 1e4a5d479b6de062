"""`safemerge serve --bench`: the server's step round trip and throughput over loopback, beside
the in-process vector env and a minimal pure-Python dm_env_rpc server that only echoes a step
response of the same size. Every row is measured in each round, rounds interleaved; the table
gives medians over rounds and the ratios of the goals (BENCHMARKS.md, "Server"; the server itself: docs/server.md).

Also the helpers that start a server process (the tests use them) and the echo server itself
(`python -m safemerge.bench_server --echo FILE`)."""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent import futures

import numpy as np

SERVE = [sys.executable, "-c", "import sys; from safemerge.cli import main; sys.exit(main())", "serve", "--port", "0"]
ECHO = [sys.executable, "-m", "safemerge.bench_server", "--echo"]


class ServerProcess:
    """A server process on a free loopback port; `addr` is read from its first line."""

    def __init__(self, command):
        self.proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        if " on " not in line:
            self.proc.kill()
            err = self.proc.stderr.read()
            self.proc.wait()
            raise RuntimeError(f"the server did not start: {line!r} {err!r}")
        self.addr = line.strip().rsplit(" on ", 1)[1]

    def stop(self, sig=signal.SIGTERM) -> int:
        """Signals the process and waits; its exit code (killed after 20 s)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=20)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
            self.proc.stdout.close()
            self.proc.stderr.close()


def start_server(*args: str) -> ServerProcess:
    """`safemerge serve --port 0 ARGS`."""
    return ServerProcess([*SERVE, *args])


def _connect(addr):
    import grpc
    from dm_env_rpc.v1 import connection

    channel = grpc.insecure_channel(addr, options=[("grpc.max_receive_message_length", 1 << 30)])
    grpc.channel_ready_future(channel).result(timeout=10)
    return connection.Connection(channel)


def _step_request(specs):
    from dm_env_rpc.v1 import dm_env_rpc_pb2 as pb, tensor_utils

    shape = tuple(specs.actions[1].shape)
    return pb.StepRequest(actions={1: tensor_utils.pack_tensor(np.zeros(shape))}, requested_observations=sorted(specs.observations))


def _python_client_seconds(addr, num_envs, steps):
    """Seconds per step of dm_env_rpc's Python client, every observation requested."""
    from dm_env_rpc.v1 import dm_env_rpc_pb2 as pb, tensor_utils

    conn = _connect(addr)
    world = conn.send(pb.CreateWorldRequest(settings={"num_envs": tensor_utils.pack_tensor(num_envs)})).world_name
    specs = conn.send(pb.JoinWorldRequest(world_name=world)).specs
    req = _step_request(specs)
    dt = _seconds_per_call(lambda: conn.send(req), steps, max(10, steps // 10))
    conn.close()
    return dt


def _seconds_per_call(call, steps, warmup):
    """Seconds per call of `call`, over `steps` calls after `warmup` untimed ones."""
    for _ in range(warmup):
        call()
    t0 = time.perf_counter()
    for _ in range(steps):
        call()
    return (time.perf_counter() - t0) / steps


def _gym_seconds(num_envs, steps, **server):
    """Seconds per step of the Gymnasium vector env, in process or (server=...) remote."""
    import gymnasium as gym

    import safemerge  # noqa: F401

    venv = gym.make_vec("SafeMerge-v0", num_envs=num_envs, vectorization_mode="vector_entry_point", **server)
    venv.reset(seed=0)
    a = np.zeros((num_envs, 1))
    dt = _seconds_per_call(lambda: venv.step(a), steps, max(5, steps // 10))
    venv.close()
    return dt


def _echo_files(addr, directory):
    """A real join response and step response (N = 1, every observation) of the server, for the
    echo server to send back."""
    from dm_env_rpc.v1 import dm_env_rpc_pb2 as pb

    conn = _connect(addr)
    world = conn.send(pb.CreateWorldRequest()).world_name
    join = pb.JoinWorldResponse(specs=conn.send(pb.JoinWorldRequest(world_name=world)).specs)
    req = _step_request(join.specs)
    conn.send(req)
    step = conn.send(req)
    conn.close()
    paths = []
    for name, msg in [("join", pb.EnvironmentResponse(join_world=join)), ("step", pb.EnvironmentResponse(step=step))]:
        path = os.path.join(directory, name + ".pb")
        with open(path, "wb") as f:
            f.write(msg.SerializeToString())
        paths.append(path)
    return paths, step.ByteSize()


def run(rounds: int = 5, seconds: float = 0.5, big: int = 1024) -> dict:
    """Measures every row once per round, interleaved; returns the medians (µs per step and
    steps per second) and the ratios."""
    from . import _core

    rust = start_server()
    tmp = tempfile.mkdtemp()
    echo = None
    try:
        (join_path, step_path), size = _echo_files(rust.addr, tmp)
        echo = ServerProcess([*ECHO, join_path, step_path])
        # Step counts sized from one quick probe of each kind, so that a row takes ~`seconds`.
        n_py = max(50, int(seconds / max(_python_client_seconds(echo.addr, 1, 50), 1e-6)))
        n_rust = max(200, int(seconds / max(_core.client_step_seconds(rust.addr, 1, 50, 200), 1e-7)))
        n_big = max(5, int(seconds / max(_gym_seconds(big, 5), 1e-6)))
        rows = {}

        def add(name, value):
            rows.setdefault(name, []).append(value)

        for _ in range(rounds):
            add("in-process vector env, N=1", _gym_seconds(1, n_rust))
            add("Rust client, N=1", _core.client_step_seconds(rust.addr, 1, 100, n_rust))
            add("dm_env_rpc Python client -> safemerge server, N=1", _python_client_seconds(rust.addr, 1, n_py))
            add("dm_env_rpc Python client -> Python echo server, N=1", _python_client_seconds(echo.addr, 1, n_py))
            add("safemerge.remote vector env, N=1", _gym_seconds(1, n_py, server=rust.addr))
            add(f"in-process vector env, N={big}", _gym_seconds(big, n_big))
            add(f"Rust client, N={big}", _core.client_step_seconds(rust.addr, big, 3, n_big))
            add(f"safemerge.remote vector env, N={big}", _gym_seconds(big, n_big, server=rust.addr))
    finally:
        if echo is not None:
            echo.stop()
        rust.stop()
        for f in os.listdir(tmp):
            os.remove(os.path.join(tmp, f))
        os.rmdir(tmp)
    med = {k: statistics.median(v) for k, v in rows.items()}
    ratios = {
        "Rust client round trip at N=1 [us] (goal <= 50)": med["Rust client, N=1"] * 1e6,
        "Python client: safemerge / echo round trip (goal <= 0.5)":
            med["dm_env_rpc Python client -> safemerge server, N=1"] / med["dm_env_rpc Python client -> Python echo server, N=1"],
        f"N={big}: Rust client / in-process throughput (goal >= 0.5)":
            med[f"in-process vector env, N={big}"] / med[f"Rust client, N={big}"],
        f"N={big}: safemerge.remote / in-process throughput":
            med[f"in-process vector env, N={big}"] / med[f"safemerge.remote vector env, N={big}"],
    }
    return {"medians": med, "ratios": ratios, "rounds": rounds, "step_response_bytes": size, "big": big}


def report(result: dict) -> str:
    lines = [f"{'row':<52} {'us/step':>10} {'env steps/s':>12}"]
    for name, sec in result["medians"].items():
        n = int(name.rsplit("N=", 1)[1])
        lines.append(f"{name:<52} {sec * 1e6:>10.1f} {n / sec:>12,.0f}")
    lines.append("")
    for name, value in result["ratios"].items():
        lines.append(f"{name:<60} {value:>8.2f}")
    lines.append(f"(medians of {result['rounds']} interleaved rounds; the echoed step response is {result['step_response_bytes']} bytes)")
    return "\n".join(lines)


def main(args) -> int:
    print(report(run(rounds=args.bench_rounds, seconds=args.bench_seconds)))
    return 0


# --- the echo server ---------------------------------------------------------------------------


def _serve_echo(join_path: str, step_path: str) -> None:
    """A pure-Python dm_env_rpc server: canned responses, a stored step response for every step."""
    import grpc
    from dm_env_rpc.v1 import dm_env_rpc_pb2 as pb, dm_env_rpc_pb2_grpc as pb_grpc

    with open(join_path, "rb") as f:
        join = pb.EnvironmentResponse.FromString(f.read())
    with open(step_path, "rb") as f:
        step = pb.EnvironmentResponse.FromString(f.read())
    canned = {
        "create_world": pb.EnvironmentResponse(create_world=pb.CreateWorldResponse(world_name="echo")),
        "join_world": join,
        "step": step,
        "reset": pb.EnvironmentResponse(reset=pb.ResetResponse(specs=join.join_world.specs)),
        "reset_world": pb.EnvironmentResponse(reset_world=pb.ResetWorldResponse()),
        "leave_world": pb.EnvironmentResponse(leave_world=pb.LeaveWorldResponse()),
        "destroy_world": pb.EnvironmentResponse(destroy_world=pb.DestroyWorldResponse()),
    }

    class Echo(pb_grpc.EnvironmentServicer):
        def Process(self, request_iterator, context):
            for req in request_iterator:
                yield canned[req.WhichOneof("payload")]

    server = grpc.server(futures.ThreadPoolExecutor(max_workers=4))
    pb_grpc.add_EnvironmentServicer_to_server(Echo(), server)
    port = server.add_insecure_port("127.0.0.1:0")
    server.start()
    print(f"echo server on 127.0.0.1:{port}", flush=True)
    signal.signal(signal.SIGTERM, lambda *_: server.stop(0))
    server.wait_for_termination()


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--echo", nargs=2, metavar=("JOIN", "STEP"), required=True)
    _serve_echo(*p.parse_args().echo)
