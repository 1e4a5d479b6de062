"""The `safemerge` command: demo, render, bench, serve, experiment."""

from __future__ import annotations

import argparse
import sys

from . import _core
from ._preflight import PREFLIGHT_ERRORS, refuse_overwrite, require_extra
from ._registration import ENV_IDS
from .sumo_env import SUMO_ID

#: Errors found past argparse that are the user's (a scenario, a model file, an existing output,
#: a missing extra): one line on stderr and exit status 2, as argparse does for a bad flag.
USAGE_ERRORS = (ValueError, ConnectionError, *PREFLIGHT_ERRORS)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Every option's help ends with its default, unless the help text states it as "(default: ..."
    (the colon counts: a list of scenarios that begins "(default, random, ..." states no default);
    the description keeps its line breaks. Shared by `safemerge` and the `training` scripts."""

    def _get_help_string(self, action):
        text = action.help or ""
        if not action.option_strings or action.default is argparse.SUPPRESS or "(default:" in text:
            return text
        d = action.default
        if isinstance(action, argparse._StoreTrueAction):
            shown = "off"
        elif isinstance(d, (list, tuple)):
            shown = " ".join(map(str, d)) or "none"
        else:
            shown = repr(d) if d == "" else str(d)
        return f"{text} (default: {shown.replace('%', '%%')})".strip()


def _scenario_help() -> str:
    return f"an embedded scenario ({', '.join(_core.scenario_names())}) or a path to a .toml file"


def _demo(args) -> int:
    import numpy as np

    import safemerge as sm

    scenario = sm.load_scenario(args.scenario)  # a bad name fails here, before anything is printed
    print(f"scenario {args.scenario!r}, nominal acceleration from the scenario, filter modes side by side\n")
    print(f"{'mode':<9} {'min dist [m]':>12} {'collision':>9} {'active steps':>12} {'infeasible':>10} {'max alpha':>9} {'alpha*dt>1':>10}")
    for mode in _core.FILTER_MODES:
        sim = sm.Simulator(args.scenario, sm.SafetyFilter(**{**scenario["filter"], "mode": mode}), seed=args.seed)
        tr = sim.rollout(None, args.steps)
        print(
            f"{mode:<9} {np.min(tr['distances']):>12.2f} {str(bool(tr['collision'].any())):>9} "
            f"{int(tr['active'].sum()):>12} {int((~tr['feasible']).sum()):>10} {tr['alpha'].max():>9.2f} "
            f"{int(tr['alpha_dt_exceeds'].sum()):>10}"
        )
    return 0


def _render(args) -> int:
    from .render import check_out, write_gif

    check_out(args.out)
    require_extra("PIL.Image", "render", "safemerge render (writing a GIF)")
    if args.env == SUMO_ID:
        require_extra("libsumo", "sumo", f"safemerge render --env {SUMO_ID}")
    refuse_overwrite([args.out], args.force)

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
    # Ctrl-C stops it even where SIGINT came in ignored (a job a script put in the background):
    # Python leaves an inherited SIG_IGN in place, so SIGINT would never reach the poll below.
    signal.signal(signal.SIGINT, signal.default_int_handler)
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


def positive_int(text: str) -> int:
    """An argparse type: an int >= 1 (the `training` scripts use it too)."""
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected an int >= 1, got {n}")
    return n


def main(argv=None) -> int:
    from .experiments.lookahead import CHUNK as LOOKAHEAD_CHUNK, SQUEEZES as LOOKAHEAD_SQUEEZES
    from .experiments.report import EXPERIMENTS, main as experiment_main

    p = argparse.ArgumentParser(prog="safemerge", description=__doc__, formatter_class=HelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)

    def command(name: str, help: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=help, description=help, formatter_class=HelpFormatter)

    d = command("demo", "roll out a scenario under every filter mode and print the filter at work")
    d.add_argument("--scenario", default="default", help=_scenario_help())
    d.add_argument("--steps", type=_count, default=300, help="steps per rollout")
    d.add_argument("--seed", type=int, default=0, help="seed of the simulator's noise")
    d.set_defaults(func=_demo)

    r = command("render", "write a GIF (or animated PNG) of one episode, with time, filter mode, u and α drawn on every frame, and a key to its colours")
    render_ids = [*ENV_IDS, SUMO_ID]
    r.add_argument("--env", default="SafeMerge-v0", choices=render_ids, metavar="ID", help=f"a registered env id: {', '.join(render_ids)} (SUMO's traffic: the sumo extra)")
    r.add_argument("--filter", default="adaptive", choices=_core.FILTER_MODES, help="filter mode")
    r.add_argument(
        "--policy", default="random",
        help="random, constant, or a trained SB3 model (its .zip or run folder; run with the env keywords in the config.json beside it)",
    )
    r.add_argument("--seed", type=int, default=0, help="seed of the env's start and of the random policy")
    r.add_argument("--steps", type=_count, default=300, help="most steps drawn (the episode may end before)")
    r.add_argument("--out", default="episode.gif", help="the file to write: .gif, or .png for an animated PNG")
    r.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    r.set_defaults(func=_render)

    b = command("bench", "steps per second of the filter, the env and the vector env")
    b.add_argument("--seconds", type=float, default=1.0, help="time budget per measurement [s]")
    b.add_argument("--repeats", type=positive_int, default=5, help="measurements per row; the median is reported")
    b.add_argument("--filters", nargs="+", default=["adaptive", "backup", "none"], choices=_core.FILTER_MODES, help="filter modes of the vector-env rows")
    b.set_defaults(func=_bench)

    s = command("serve", "serve the env over gRPC (dm_env_rpc v1) until Ctrl-C or SIGTERM")
    s.add_argument("--host", default="127.0.0.1", help="address to bind (default: 127.0.0.1, loopback only)")
    s.add_argument("--port", type=_count, default=50051, help="port (0: a free one; the address is printed)")
    s.add_argument("--max-worlds", type=int, default=None, help="worlds alive at once (default: 64)")
    s.add_argument("--max-num-envs", type=int, default=None, help="envs in one world (default: 8192)")
    s.add_argument("--max-message-bytes", type=int, default=None, help="largest message (default: 16 MiB)")
    s.add_argument("--bench", action="store_true", help="measure instead: round trips and throughput against a server on a free port, beside the in-process env and a Python echo server")
    s.add_argument("--bench-rounds", type=int, default=5, help="--bench: interleaved rounds (the table gives medians)")
    s.add_argument("--bench-seconds", type=float, default=0.5, help="--bench: time per row and round")
    s.set_defaults(func=_serve)

    e = command("experiment", "reproduce an experiment of the paper's Section IV: print its tables, write its figures")
    # The positional's name is the one argparse gives in an error: "argument experiment: invalid choice".
    e.add_argument("experiment", choices=[*EXPERIMENTS, "all"], help="the experiment ('all' runs every one)")
    e.add_argument(
        "--trials", type=_count, default=None,
        help="trials of the validity study (default: 400; beyond: 100000; lookahead: episodes per policy and mode, 20000)",
    )
    e.add_argument("--seed", type=int, default=0, help="seed of the studies' starts and noise (lookahead: episode i starts from 10000 + seed + i)")
    e.add_argument(
        "--out", default="runs/experiments",
        help="directory for the PNG figures ('' writes none; the committed figures: docs/figures with --force)",
    )
    e.add_argument("--force", action="store_true", help="overwrite figures that exist in --out")
    e.add_argument("--chance", default="exact", choices=[*_core.CHANCE_MODES, "all"], help="validity: chance-constraint form")
    e.add_argument("--mode", default="adaptive", choices=[*_core.FILTER_MODES, "all"], help="validity: filter mode")
    e.add_argument("--alpha-range", type=float, nargs=2, default=None, metavar=("LO", "HI"), help="validity: range of the nominal alpha (default: 0.1 1.0)")
    e.add_argument("--sample", type=_count, default=60, help="validity: trials drawn in the figure")
    e.add_argument("--chunk", type=positive_int, default=LOOKAHEAD_CHUNK, help="lookahead: envs per Rust batch")
    e.add_argument("--squeezes", type=positive_int, default=LOOKAHEAD_SQUEEZES, help="lookahead: rows of the squeeze table")
    e.add_argument(
        "--ray", nargs="?", const="", default=None, metavar="ADDRESS",
        help="validity: run the trials as Ray tasks, bit-identical to a local run (ADDRESS: a cluster, e.g. auto or host:6379; none: $RAY_ADDRESS or a local Ray)",
    )
    e.set_defaults(func=experiment_main)

    args = p.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except USAGE_ERRORS as err:
        sub.choices[args.cmd].exit(2, f"{sub.choices[args.cmd].prog}: error: {err}\n")


if __name__ == "__main__":
    sys.exit(main())
