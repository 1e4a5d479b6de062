"""The `safemerge` command: demo, render, bench, experiment."""

from __future__ import annotations

import argparse
import sys

from . import _core


def _demo(args) -> int:
    import numpy as np

    import safemerge as sm

    print(f"scenario {args.scenario!r}, nominal acceleration from the scenario, filter modes side by side\n")
    print(f"{'mode':<9} {'min dist [m]':>12} {'collision':>9} {'active steps':>12} {'infeasible':>10} {'max alpha':>9} {'alpha*dt>1':>10}")
    for mode in _core.FILTER_MODES:
        sim = sm.Simulator(args.scenario, sm.SafetyFilter(**{**sm.load_scenario(args.scenario)["filter"], "mode": mode}), seed=args.seed)
        tr = sim.rollout(None, args.steps)
        print(
            f"{mode:<9} {np.min(tr['distances']):>12.2f} {str(bool(tr['collision'].any())):>9} "
            f"{int(tr['active'].sum()):>12} {int((~tr['feasible']).sum()):>10} {np.nanmax(tr['alpha']):>9.2f} "
            f"{int(tr['alpha_dt_exceeds'].sum()):>10}"
        )
    return 0


def _render(args) -> int:
    from .render import write_gif

    path = write_gif(args.out, env_id=args.env, filter=args.filter, policy=args.policy, seed=args.seed, max_steps=args.steps)
    print(f"wrote {path}")
    return 0


def _bench(args) -> int:
    from .bench import main as bench_main

    return bench_main(args)


def _serve(args) -> int:
    import signal

    def _terminate(signum, frame):  # SIGTERM stops the server as Ctrl-C does
        raise SystemExit(0)

    if args.bench:
        from .bench_server import main as bench_main

        return bench_main(args)
    if args.port > 65535:
        raise ValueError(f"invalid value for `--port`: {args.port} (expected 0..=65535)")
    signal.signal(signal.SIGTERM, _terminate)
    try:
        _core.serve(args.host, args.port, max_worlds=args.max_worlds, max_num_envs=args.max_num_envs, max_message_bytes=args.max_message_bytes)
    except KeyboardInterrupt:
        pass
    return 0


def _count(text: str) -> int:
    """An argparse type: an int >= 0."""
    n = int(text)
    if n < 0:
        raise argparse.ArgumentTypeError(f"expected an int >= 0, got {n}")
    return n


def main(argv=None) -> int:
    from .experiments.report import EXPERIMENTS, main as experiment_main

    p = argparse.ArgumentParser(prog="safemerge", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)

    d = sub.add_parser("demo", help="roll out a scenario under every filter mode and print the filter at work")
    d.add_argument("--scenario", default="default")
    d.add_argument("--steps", type=int, default=300)
    d.add_argument("--seed", type=int, default=0)
    d.set_defaults(func=_demo)

    r = sub.add_parser("render", help="write a GIF of one episode")
    r.add_argument("--env", default="SafeMerge-v0")
    r.add_argument("--filter", default="adaptive", choices=_core.FILTER_MODES)
    r.add_argument("--policy", default="random", help="random, constant, or a path to a trained SB3 model")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--steps", type=int, default=300)
    r.add_argument("--out", default="episode.gif")
    r.set_defaults(func=_render)

    b = sub.add_parser("bench", help="steps per second of the filter, the env and the vector env")
    b.add_argument("--seconds", type=float, default=1.0, help="time budget per measurement")
    b.add_argument("--repeats", type=int, default=5)
    b.add_argument(
        "--filters", nargs="+", default=["adaptive", "backup", "none"], choices=_core.FILTER_MODES,
        help="filter modes of the vector-env rows (default: adaptive backup none)",
    )
    b.set_defaults(func=_bench)

    s = sub.add_parser("serve", help="serve the env over gRPC (dm_env_rpc v1) until Ctrl-C or SIGTERM")
    s.add_argument("--host", default="127.0.0.1", help="address to bind (default: loopback only)")
    s.add_argument("--port", type=_count, default=50051, help="port (0: a free one; the address is printed)")
    s.add_argument("--max-worlds", type=int, default=None, help="worlds alive at once (default 64)")
    s.add_argument("--max-num-envs", type=int, default=None, help="envs in one world (default 8192)")
    s.add_argument("--max-message-bytes", type=int, default=None, help="largest message (default 16 MiB)")
    s.add_argument("--bench", action="store_true", help="measure instead: round trips and throughput against a server on a free port, beside the in-process env and a Python echo server")
    s.add_argument("--bench-rounds", type=int, default=5, help="--bench: interleaved rounds (the table gives medians)")
    s.add_argument("--bench-seconds", type=float, default=0.5, help="--bench: time per row and round")
    s.set_defaults(func=_serve)

    e = sub.add_parser("experiment", help="reproduce an experiment of the paper's Section IV: print its tables, write its figures")
    e.add_argument("name", choices=[*EXPERIMENTS, "all"])
    e.add_argument("--trials", type=_count, default=None, help="trials of the validity study (default: 400; beyond: 100000)")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--out", default="docs/figures", help="directory for the PNG figures ('' to write none)")
    e.add_argument("--chance", default="exact", choices=[*_core.CHANCE_MODES, "all"], help="validity: chance-constraint form")
    e.add_argument("--mode", default="adaptive", choices=[*_core.FILTER_MODES, "all"], help="validity: filter mode")
    e.add_argument("--alpha-range", type=float, nargs=2, default=None, metavar=("LO", "HI"), help="validity: range of the nominal alpha (default 0.1 1.0)")
    e.add_argument("--sample", type=int, default=60, help="validity: trials drawn in the figure")
    e.set_defaults(func=experiment_main)

    args = p.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as e:  # bad input found past argparse (a model file, a scenario): a usage error
        p.error(str(e))


if __name__ == "__main__":
    sys.exit(main())
