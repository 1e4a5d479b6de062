"""`SafeMerge-SUMO-v0`: the project's ego, filter and Gymnasium API in Eclipse SUMO's traffic.

The road (an on-ramp merge: a two-lane main road, a ramp, an acceleration lane), the human drivers
and the traffic demand are SUMO's, run in-process through `libsumo` (`pip install
'safemerge[sumo]'`). The ego enters from the ramp; the agent's action is the nominal acceleration
u_bar, and the project's standalone filter (`safemerge.SafetyFilter`) computes the applied u, as
in `SafeMerge-v0`, whose action, observation layout, reward and `info` keys this env keeps.
Safety is judged by the project's own check after every step, not by SUMO: a collision is the
overlap of two bodies (oriented rectangles, `safemerge.boxes`), the cost a centre distance below
R_safe. docs/sumo.md describes the env, its keywords and the mapping of SUMO's positions and angles.
"""

from __future__ import annotations

import difflib
import math
import os
import tempfile
from functools import partial
from pathlib import Path
from typing import Any, Optional, Sequence
from xml.sax.saxutils import quoteattr

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from . import _core
from .boxes import overlaps
from ._config import CORE_KEYWORDS, core_configs

#: The network's folder: plain-XML sources, the generated merge.net.xml, the netconvert command.
NET_DIR = Path(__file__).parent / "sumo"
NET_FILE = NET_DIR / "merge.net.xml"

# The network's names and geometry (merge.nod.xml, merge.edg.xml): x along the main road, y = 0 on
# the centre line of its right lane, the merge point (the acceleration lane's start) at x = 0.
RAMP, ZONE, DOWN = "ramp", "merge_zone", "main_down"
ACCEL_LANE = "merge_zone_0"
EGO = "ego"
#: The ego's route, and the humans' routes by flow.
ROUTES = {"ego": "ramp merge_zone main_down", "main": "main_up merge_zone main_down", "ramp": "ramp merge_zone main_down"}

#: The vehicle type's attributes a driver class of `population` may set (SUMO's vType attribute
#: names; the car-following model is Krauss, the lane-change model LC2013). Length 5 m and width
#: 1.8 m are fixed: every body of the collision check is the same car.
POPULATION_KEYS = ("weight", "lcCooperative", "lcCooperativeSpeed", "lcAssertive", "lcSpeedGain", "sigma", "speedDev", "speedFactor", "tau", "accel", "decel", "minGap")

#: The default population of main-road and ramp drivers: weights (probabilities), cooperativeness
#: (lcCooperative: willingness to change lanes or slow down for a merging car, 0..1;
#: lcCooperativeSpeed: how far it adapts its speed for that, 0..1), imperfection sigma (Krauss
#: dawdling, 0..1) and speedDev (spread of each driver's desired speed around the limit).
DEFAULT_POPULATION = {
    "cooperative": {"weight": 0.3, "lcCooperative": 1.0, "lcCooperativeSpeed": 1.0, "sigma": 0.3, "speedDev": 0.1},
    "average": {"weight": 0.5, "lcCooperative": 0.5, "lcCooperativeSpeed": 0.5, "sigma": 0.5, "speedDev": 0.1},
    "selfish": {"weight": 0.2, "lcCooperative": 0.0, "lcCooperativeSpeed": 0.0, "sigma": 0.7, "speedDev": 0.15},
}

#: The env's own keywords and their defaults (docs/sumo.md describes each); the filter's and the
#: observation's and reward's keywords are SafeMerge-v0's (`safemerge._config.CORE_KEYWORDS`).
DEFAULTS: dict[str, Any] = {
    "main_flow": 2400.0,  # veh/h on the two main lanes together (Poisson arrivals)
    "ramp_flow": 0.0,  # veh/h of human drivers on the ramp
    "population": DEFAULT_POPULATION,
    "ego_s": (-200.0, -120.0),  # the ego's start on the ramp: path coordinate of its centre (m)
    "ego_v": (16.0, 24.0),  # its start speed (m/s)
    "warmup": 30.0,  # simulated seconds of traffic before the ego enters
    "noise_std": 0.2,  # per-axis std (m/s) of the others' velocities the filter assumes
    "sensing_range": 100.0,  # vehicles within this centre distance are the filter's and the observation's
    "collision_distance": None,  # None: the bodies' overlap; a number: centre distance below it (the circle)
    "lanechange_duration": 2.0,  # s a lane change takes (SUMO's --lanechange.duration)
    "sumo_args": (),  # further sumo options, appended to the env's
}


def _bad(name: str, value: Any, expected: str) -> ValueError:
    return ValueError(f"invalid value for `{name}`: {value!r} (expected {expected})")


def _number(name: str, value: Any, lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise _bad(name, value, "a number") from None
    if not math.isfinite(x) or x < lo or x > hi or (lo_open and x == lo):
        bound = f"{'>' if lo_open else '>='} {lo:g}" if hi == math.inf else f"in [{lo:g}, {hi:g}]"
        raise _bad(name, value, f"a finite number {bound}")
    return x


def _range_of(name: str, value: Any, lo: float, hi: float) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in value)
    except (TypeError, ValueError):
        raise _bad(name, value, "a pair [lo, hi]") from None
    if not (math.isfinite(a) and math.isfinite(b) and lo <= a <= b <= hi):
        raise _bad(name, value, f"a pair lo <= hi within [{lo:g}, {hi:g}]")
    return a, b


def _population(value: Any) -> dict[str, dict[str, float]]:
    if not isinstance(value, dict) or not value:
        raise _bad("population", value, "a non-empty dict: driver class name -> dict of vType attributes")
    out = {}
    for name, attrs in value.items():
        key = f"population[{name!r}]"
        if not isinstance(name, str) or not name.isidentifier():
            raise _bad("population", name, "class names that are identifiers")
        if not isinstance(attrs, dict):
            raise _bad(key, attrs, "a dict of vType attributes")
        for k in attrs:
            if k not in POPULATION_KEYS:
                near = difflib.get_close_matches(str(k), POPULATION_KEYS, n=1)
                hint = f"; did you mean `{near[0]}`?" if near else ""
                raise ValueError(f"unknown key `{k}` in `{key}` (expected one of {', '.join(POPULATION_KEYS)}{hint})")
        unit = {"lcCooperative", "lcCooperativeSpeed", "sigma"}
        out[name] = {
            k: _number(f"{key}[{k!r}]", v, 0.0, 1.0 if k in unit else math.inf, lo_open=k in ("tau", "accel", "decel", "speedFactor"))
            for k, v in attrs.items()
        }
        out[name].setdefault("weight", 1.0)
    if sum(a["weight"] for a in out.values()) <= 0.0:
        raise _bad("population", value, "weights that sum to more than 0")
    return out


def check_sumo_keywords(keywords: dict) -> tuple[dict, dict, dict]:
    """Splits and checks the keywords of `SafeMerge-SUMO-v0`: (filter dict, env dict, own dict).
    The core's keywords go through `core_configs` (the errors of SafeMerge-v0); the env's own are
    checked here. An unknown keyword or a bad value raises `ValueError` naming the keyword."""
    accepted = ("render_mode", *CORE_KEYWORDS, *DEFAULTS)
    for k in keywords:
        if k not in accepted:
            near = difflib.get_close_matches(k, accepted, n=1)
            hint = f"; did you mean `{near[0]}`?" if near else ""
            raise ValueError(f"unknown keyword `{k}` (expected one of {', '.join(f'`{a}`' for a in accepted)}{hint})")
    f, e = core_configs(**{k: v for k, v in keywords.items() if k in CORE_KEYWORDS})
    own = {**DEFAULTS, **{k: v for k, v in keywords.items() if k in DEFAULTS}}
    own["main_flow"] = _number("main_flow", own["main_flow"], 0.0, 7200.0)
    own["ramp_flow"] = _number("ramp_flow", own["ramp_flow"], 0.0, 3600.0)
    own["population"] = _population(own["population"])
    own["ego_s"] = _range_of("ego_s", own["ego_s"], -240.0, -10.0)
    own["ego_v"] = _range_of("ego_v", own["ego_v"], 0.0, 40.0)
    own["warmup"] = _number("warmup", own["warmup"], 0.0, 3600.0)
    own["noise_std"] = _number("noise_std", own["noise_std"], 0.0, 10.0)
    own["sensing_range"] = _number("sensing_range", own["sensing_range"], 0.0, 1000.0, lo_open=True)
    if own["collision_distance"] is not None:
        own["collision_distance"] = _number("collision_distance", own["collision_distance"], 0.0, 100.0, lo_open=True)
    own["lanechange_duration"] = _number("lanechange_duration", own["lanechange_duration"], 0.0, 10.0)
    if isinstance(own["sumo_args"], str) or not all(isinstance(a, str) for a in own["sumo_args"]):
        raise _bad("sumo_args", own["sumo_args"], "a sequence of strings, e.g. ('--lateral-resolution', '0.8')")
    own["sumo_args"] = tuple(own["sumo_args"])
    return f, e, own


def routes_xml(own: dict) -> str:
    """The demand of one env as a SUMO route file: the ego's type, the humans' type distribution
    (`population`), and Poisson flows on the main road and the ramp."""
    ego = '    <vType id="ego" length="5" width="1.8" minGap="2.5" accel="3" decel="5" emergencyDecel="9" sigma="0" speedDev="0" maxSpeed="40" color="1,0,0"/>'
    total = sum(a["weight"] for a in own["population"].values())
    types = []
    for name, attrs in own["population"].items():
        extra = " ".join(f"{k}={quoteattr(repr(float(v)))}" for k, v in attrs.items() if k != "weight")
        types.append(f'        <vType id="{name}" probability="{attrs["weight"] / total!r}" length="5" width="1.8" {extra}/>')
    flows = []
    for flow, rate in (("main", own["main_flow"]), ("ramp", own["ramp_flow"])):
        if rate > 0.0:
            lane = "random" if flow == "main" else "0"
            flows.append(f'    <flow id="{flow}" type="humans" route="{flow}" begin="0" end="1e7" period="exp({rate / 3600.0!r})" departLane="{lane}" departSpeed="desired" departPos="base"/>')
    routes = [f'    <route id="{r}" edges="{edges}"/>' for r, edges in ROUTES.items()]
    return "\n".join(["<routes>", ego, '    <vTypeDistribution id="humans">', *types, "    </vTypeDistribution>", *routes, *flows, "</routes>", ""])


class _RouteFile:
    """The route file SUMO reads at each load, kept out of the file system where possible: an
    anonymous in-memory file (Linux memfd, read by the in-process SUMO through /proc/self/fd);
    elsewhere a private temporary folder, removed by `close`."""

    def __init__(self, text: str):
        data = text.encode()
        self._fd, self._dir = None, None
        if hasattr(os, "memfd_create") and os.path.isdir("/proc/self/fd"):
            self._fd = os.memfd_create("safemerge-sumo-routes")
            os.write(self._fd, data)
            self.path = f"/proc/self/fd/{self._fd}"
        else:
            self._dir = tempfile.mkdtemp(prefix="safemerge-sumo-")
            self.path = os.path.join(self._dir, "demand.rou.xml")
            with open(self.path, "wb") as fh:
                fh.write(data)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if self._dir is not None:
            import shutil

            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None


def _import_libsumo():
    try:
        import libsumo
    except ImportError as err:  # pragma: no cover - the message is the point
        raise ImportError("SafeMerge-SUMO-v0 needs libsumo: pip install 'safemerge[sumo]' (libsumo==1.28.0)") from err
    return libsumo


#: The env of this process whose simulation libsumo holds (libsumo runs one per process).
_OWNER: Optional["SafeMergeSumoEnv"] = None


class SafeMergeSumoEnv(gym.Env):
    """Ramp merging in SUMO's traffic behind the project's probabilistic CBF safety filter.

    The action, observation layout, reward and `info` keys are `SafeMerge-v0`'s (its docstring,
    `gymnasium.make("SafeMerge-v0").unwrapped.__doc__`); docs/sumo.md gives what differs: the ego
    merges from the ramp, success is the completed lane change onto the main road, and a stop at
    the acceleration lane's end ends the episode as a failed merge. One env per process (libsumo):
    `gymnasium.make_vec("SafeMerge-SUMO-v0", num_envs=N)` runs N processes.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: Optional[str] = None, **keywords: Any):
        if render_mode not in (None, "rgb_array"):
            raise _bad("render_mode", render_mode, "'rgb_array' or None")
        f, e, own = check_sumo_keywords(keywords)
        base = _core.load_scenario("random")
        self.filter_config = {**base["filter"], **f}
        self.env_config = e
        self.options = own
        self.vehicle_length = float(base["road"]["vehicle_length"])
        #: None: a collision is two bodies overlapping; a distance: two centres closer than it.
        self.collision_distance = own["collision_distance"]
        self.r_safe = float(self.filter_config["r_safe"])
        self.dt = float(self.filter_config["dt"])
        self._filter = _core.SafetyFilter(**self.filter_config)
        self._u_scale = max(abs(self.filter_config["u_min"]), abs(self.filter_config["u_max"]))
        self._k = int(e["k_nearest"])
        self._action_dim = 2 if e["action"] == "accel_alpha" else 1
        n_obs = len(_core.OBS_EGO_FIELDS) + len(_core.OBS_VEHICLE_FIELDS) * self._k
        self.action_space = spaces.Box(-1.0, 1.0, (self._action_dim,), np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, (n_obs,), np.float32)
        self.render_mode = render_mode
        self._lanes: Optional[list] = None  # the network's lane shapes, read at the first rendered reset
        self._filter_state = (False, True)  # the last step's (filter active, feasible), for the picture
        self._sumo = None
        self._routes: Optional[_RouteFile] = None
        self._needs_reset = True
        self._ids: dict[str, int] = {}
        self._state: dict = {}
        self._prev_u = 0.0
        #: SUMO's own collision reports of the episode that involve the ego (a cross-check; the
        #: env's `collision` is the project's distance check).
        self.sumo_collisions = 0

    # ---- SUMO ------------------------------------------------------------------------------------

    def _args(self, seed: int) -> list[str]:
        o = self.options
        return [
            "-n", str(NET_FILE), "-r", self._routes.path,
            "--step-length", repr(self.dt), "--step-method.ballistic", "true",
            "--seed", str(seed), "--collision.action", "warn", "--collision.check-junctions", "true",
            "--collision.mingap-factor", "0", "--time-to-teleport", "-1", "--route-steps", "0",
            "--lanechange.duration", repr(o["lanechange_duration"]),
            "--no-step-log", "true", "--no-warnings", "true", "--duration-log.disable", "true",
            *o["sumo_args"],
        ]

    def _start(self, seed: int):
        global _OWNER
        if _OWNER is not None and _OWNER is not self:
            raise RuntimeError(
                "libsumo runs one simulation per process and another SafeMerge-SUMO-v0 env holds it: "
                "close that env first, or use gymnasium.make_vec('SafeMerge-SUMO-v0', num_envs=N) (one process per env)"
            )
        if self._routes is None:
            self._routes = _RouteFile(routes_xml(self.options))
        ls = self._sumo or _import_libsumo()
        try:
            if ls.isLoaded():
                ls.load(self._args(seed))
            else:
                ls.start(["sumo", *self._args(seed)])
        except ls.TraCIException as err:
            if self.options["sumo_args"]:
                raise _bad("sumo_args", self.options["sumo_args"], f"options SUMO accepts beside the env's own; SUMO: {err}") from err
            raise
        self._sumo = ls  # only once SUMO runs: a failed start leaves the env as it was
        _OWNER = self

    def _insert_ego(self, s: float, v: float) -> None:
        ls = self._sumo
        ramp_len = ls.lane.getLength(RAMP + "_0")
        # The path coordinate s is 0 at the merge point x = 0, which the ramp's lane reaches at its end
        # plus half the junction (the ramp ends at x = -1.5); SUMO places a vehicle by its front bumper.
        self._ramp_end_s = -(ls.lane.getLength(":merge_2_0") / 2.0)
        front = s + self.vehicle_length / 2.0 - self._ramp_end_s + ramp_len
        ls.vehicle.add(EGO, "ego", typeID="ego", departLane="0", departPos=repr(front), departSpeed=repr(v))
        for _ in range(200):
            ls.simulationStep()
            if EGO in ls.vehicle.getIDList():
                break
        else:
            raise RuntimeError("SUMO did not insert the ego within 20 s (the ramp stays blocked)")
        ls.vehicle.setSpeedMode(EGO, 32)
        self._s0 = s - ls.vehicle.getDistance(EGO)
        tc = ls.constants
        ls.vehicle.subscribeContext(
            EGO, tc.CMD_GET_VEHICLE_VARIABLE, self.options["sensing_range"] + self.vehicle_length,
            [tc.VAR_POSITION, tc.VAR_ANGLE, tc.VAR_SPEED, tc.VAR_LANE_ID, tc.VAR_LENGTH, tc.VAR_WIDTH],
        )
        ls.vehicle.subscribe(EGO, [tc.VAR_POSITION, tc.VAR_ANGLE, tc.VAR_SPEED, tc.VAR_LANE_ID, tc.VAR_LENGTH, tc.VAR_WIDTH, tc.VAR_DISTANCE, tc.VAR_LANEPOSITION])

    def _read(self) -> dict:
        """The state after a SUMO step: the ego's and the sensed others' centres (front bumper
        minus half their length along the heading), headings (SUMO's angle is navigational,
        degrees clockwise from north: heading (sin, cos)), velocity vectors (speed along the
        heading) and bodies' lengths and widths."""
        ls, tc = self._sumo, self._sumo.constants
        me = ls.vehicle.getSubscriptionResults(EGO)
        if not me:  # the ego left the network (past main_down's end)
            return {**self._state, "gone": True}

        def body(r):
            a = math.radians(r[tc.VAR_ANGLE])
            d = np.array([math.sin(a), math.cos(a)])
            x, y = r[tc.VAR_POSITION]
            return np.array([x, y]) - 0.5 * r[tc.VAR_LENGTH] * d, d, d * r[tc.VAR_SPEED], (r[tc.VAR_LENGTH], r[tc.VAR_WIDTH])

        pe, heading, ve, size = body(me)
        ctx = ls.vehicle.getContextSubscriptionResults(EGO) or {}
        ids, pos, dirs, vel, sizes, lanes = [], [], [], [], [], []
        for vid, r in ctx.items():
            if vid == EGO:
                continue
            p, d, v, wh = body(r)
            if np.hypot(*(p - pe)) > self.options["sensing_range"]:
                continue
            if vid not in self._ids:
                self._ids[vid] = len(self._ids)
            ids.append(self._ids[vid])
            pos.append(p)
            dirs.append(d)
            vel.append(v)
            sizes.append(wh)
            lanes.append(r[tc.VAR_LANE_ID])
        order = np.argsort(ids, kind="stable")
        pos = np.array(pos).reshape(-1, 2)[order]
        dist = np.hypot(*(pos - pe).T) if len(pos) else np.zeros(0)
        lane = me[tc.VAR_LANE_ID]
        return {
            "gone": False, "pos": pe, "vel": ve, "dir": heading, "v": me[tc.VAR_SPEED], "size": size, "lane": lane,
            "lane_pos": me[tc.VAR_LANEPOSITION], "s": self._s0 + me[tc.VAR_DISTANCE],
            "ids": np.array(ids, dtype=np.int64)[order], "others_pos": pos,
            "others_dir": np.array(dirs).reshape(-1, 2)[order], "others_vel": np.array(vel).reshape(-1, 2)[order],
            "others_size": np.array(sizes).reshape(-1, 2)[order], "others_lane": [lanes[i] for i in order],
            "distances": dist, "lat": ls.vehicle.getLateralLanePosition(EGO),
        }

    # ---- Gymnasium -------------------------------------------------------------------------------

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        rng = self.np_random
        sumo_seed = int(rng.integers(0, 2**31 - 1))
        s = float(rng.uniform(*self.options["ego_s"]))
        v = float(rng.uniform(*self.options["ego_v"]))
        self._start(sumo_seed)
        ls = self._sumo
        for _ in range(int(round(self.options["warmup"] / self.dt))):
            ls.simulationStep()
        self._ids = {}
        self._insert_ego(s, v)
        self._filter.reset()
        self._prev_u = 0.0
        self._filter_state = (False, True)
        self.sumo_collisions = 0
        if self.render_mode is not None and self._lanes is None:
            from .sumo_render import network

            self._lanes = network(ls)
        self._state = self._read()
        self._needs_reset = False
        return self._observe(), {}

    def _decode(self, action) -> tuple[float, Optional[float]]:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self._action_dim,):
            raise ValueError(f"invalid shape of `action`: {a.shape} (expected ({self._action_dim},))")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"invalid value for `action`: {a.tolist()} (expected finite numbers)")
        f = self.filter_config

        def lin(x, lo, hi):
            return lo + 0.5 * (float(np.clip(x, -1.0, 1.0)) + 1.0) * (hi - lo)

        u = lin(a[0], f["u_min"], f["u_max"])
        alpha = lin(a[1], *self.env_config["alpha_range"]) if self._action_dim == 2 else None
        return u, alpha

    def step(self, action):
        if self._needs_reset:
            raise ResetNeeded("Cannot call env.step() before calling env.reset()")
        u_nom, alpha_nom = self._decode(action)
        st, ls = self._state, self._sumo
        n = len(st["ids"])
        sd = self.options["noise_std"]
        res = self._filter.filter(
            st["pos"], st["vel"], st["dir"], st["others_pos"], st["others_vel"], u_nom,
            others_noise_cov=np.tile(np.eye(2) * sd * sd, (n, 1, 1)) if n else None,
            alpha_nominal=alpha_nom, others_id=st["ids"].tolist(),
        )
        u = float(res.u)
        v_next = max(st["v"] + u * self.dt, 0.0)
        failed = False
        if st["lane"] == ACCEL_LANE:
            # The acceleration lane's end is a wall: the ego stops at it (forced stop), which
            # ends the episode as a failed merge.
            left = ls.lane.getLength(ACCEL_LANE) - st["lane_pos"]
            reach = 0.5 * (st["v"] + v_next) * self.dt
            if reach >= left - 0.05:
                v_next, failed = 0.0, True
        ls.vehicle.setSpeed(EGO, v_next)
        ls.simulationStep()
        collided = ls.simulation.getCollidingVehiclesIDList()
        self.sumo_collisions += int(EGO in collided)
        self._state = st = self._read()
        if st["gone"]:
            raise RuntimeError("the ego left SUMO's network before the episode ended")
        d = st["distances"]
        min_distance = float(d.min()) if len(d) else math.inf
        hits = self._touching()
        collision = bool(hits.any())
        # Of several bodies touched, the nearest centre's classifies the collision.
        kind = self._contact(int(np.argmin(np.where(hits, d, np.inf)))) if collision else 0
        merged = st["lane"] != ACCEL_LANE and not st["lane"].startswith((RAMP, ":")) and abs(st["lat"]) < 0.1
        success = merged and not collision
        terminated = collision or success or failed
        reward = self._reward(u, u_nom, st["v"], collision, success)
        self._prev_u = u
        self._filter_state = (bool(res.active), bool(res.feasible))
        self._needs_reset = terminated
        info = {
            "u_nominal": u_nom, "u_safe": u, "alpha": float(res.alpha), "alpha_min": float(res.alpha_min),
            "filter_active": bool(res.active), "feasible": bool(res.feasible), "alpha_dt_exceeds": bool(res.alpha_dt_exceeds),
            "backup": int(res.backup), "backup_accepted": bool(res.backup_accepted),
            "backup_min_distance": float(res.backup_min_distance), "cost_nominal": float(res.cost_nominal),
            "min_distance": min_distance, "cost": 1.0 if min_distance < self.r_safe else 0.0,
            "collision": collision, "collision_kind": kind, "success": success,
        }
        return self._observe(), reward, terminated, False, info

    def _touching(self) -> np.ndarray:
        """Per sensed vehicle: whether it collides with the ego, i.e. their bodies (SUMO's length
        and width about the centre, along the heading) overlap; with `collision_distance` set,
        whether the centres are closer than it instead."""
        st = self._state
        if self.collision_distance is not None:
            return st["distances"] < self.collision_distance
        size = st["others_size"]
        return overlaps(st["pos"], st["dir"], *st["size"], st["others_pos"], st["others_dir"], size[:, 0], size[:, 1])

    def _contact(self, i: int) -> int:
        """`collision_kind` of a collision with sensed vehicle i (`_core.COLLISION_KINDS`): "ahead"
        when it is on the ego's lane ahead of the ego (the ego's responsibility), "behind" on its
        lane behind it, "side" otherwise (another lane: a merge or side contact)."""
        st = self._state
        if st["others_lane"][i] != st["lane"]:
            return _core.COLLISION_KINDS.index("side")
        ahead = float(np.dot(st["others_pos"][i] - st["pos"], st["dir"])) > 0.0
        return _core.COLLISION_KINDS.index("ahead" if ahead else "behind")

    def _reward(self, u: float, u_nom: float, v: float, collision: bool, success: bool) -> float:
        r = self.env_config["reward"]
        U = self._u_scale
        total = (
            r["w_speed"] * (1.0 - abs(v - r["target_speed"]) / r["target_speed"])
            - r["w_accel"] * (u / U) ** 2
            - r["w_jerk"] * ((u - self._prev_u) / U) ** 2
            - r["w_intervention"] * abs(u - u_nom) / U
        )
        if collision:
            total -= r["collision_penalty"]
        if success:
            total += r["success_bonus"]
        return float(total)

    def _observe(self) -> np.ndarray:
        """SafeMerge-v0's layout (`_core.OBS_EGO_FIELDS`, `OBS_VEHICLE_FIELDS`): the ego's speed,
        path coordinate s (0 at the merge point), previous u and lateral offset d (here: its
        centre's y, the main road's right lane at y = 0), then the k nearest others by centre
        distance (ties by id), relative position and velocity, and a presence flag."""
        st = self._state
        obs = np.zeros(self.observation_space.shape, np.float32)
        pos, vel = _core.POS_SCALE, _core.VEL_SCALE
        obs[:4] = [st["v"] / max(self.filter_config["v_max"], 1.0), st["s"] / pos, self._prev_u / self._u_scale, st["pos"][1] / _core.LAT_SCALE]
        d = st["distances"]
        order = np.lexsort((st["ids"], d))[: self._k]
        for slot, i in enumerate(order):
            dp = st["others_pos"][i] - st["pos"]
            dv = st["others_vel"][i] - st["vel"]
            obs[4 + 5 * slot : 9 + 5 * slot] = [dp[0] / pos, dp[1] / pos, dv[0] / _core.VEL_SCALE, dv[1] / _core.VEL_SCALE, 1.0]
        return np.clip(obs, -1.0, 1.0)

    def render(self):
        """With render_mode "rgb_array": the last state as a top-down picture (HEIGHT x WIDTH x 3
        uint8, `safemerge.sumo_render`), the ego coloured by the last step's filter."""
        if self.render_mode is None:
            gym.logger.warn("SafeMerge-SUMO-v0 was made without render_mode: make it with render_mode='rgb_array' to render")
            return None
        if not self._state:
            raise ResetNeeded("Cannot call env.render() before calling env.reset()")
        from .sumo_render import draw, ego_colour

        return draw(self._lanes, self._state, self.r_safe, ego_colour(*self._filter_state), ACCEL_LANE)

    @property
    def render_key(self) -> list:
        """The key of the picture's colours and marks (`safemerge.render.overlay` draws it)."""
        from .sumo_render import KEY

        return KEY

    @property
    def sumo(self):
        """The `libsumo` module driving this env's simulation (None before the first reset): for
        hand-set episodes, e.g. `env.unwrapped.sumo.vehicle.add(...)` after `reset`."""
        return self._sumo

    def state(self) -> dict:
        """The last state read from SUMO: the ego's centre, velocity, heading and size (length,
        width), its lane, path coordinate s, the sensed others (stable int ids, centres,
        headings, velocities, sizes, lanes, centre distances)."""
        return {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self._state.items()}

    def close(self):
        global _OWNER
        if self._sumo is not None and _OWNER is self:
            self._sumo.close()
            _OWNER = None
        self._sumo = None
        if self._routes is not None:
            self._routes.close()
            self._routes = None
        self._needs_reset = True

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


def _make_one(keywords: dict) -> gym.Env:
    register()  # a spawned worker has not imported safemerge's registration
    return gym.make("SafeMerge-SUMO-v0", **keywords)


def make_vector_env(num_envs: int = 1, max_episode_steps: Optional[int] = None, context: str = "spawn", **keywords: Any):
    """The vector entry point: Gymnasium's `AsyncVectorEnv` of `num_envs` worker processes (libsumo
    runs one simulation per process), each a `SafeMerge-SUMO-v0`; env i of a reset with seed s is
    the single env reset with s + i. `context`: the multiprocessing start method ("spawn": the
    workers do not inherit this process's libsumo)."""
    if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise _bad("num_envs", num_envs, "an int >= 1")
    check_sumo_keywords(keywords)  # fail here, not in N workers
    if max_episode_steps is not None:
        keywords = {**keywords, "max_episode_steps": int(max_episode_steps)}
    fns = [partial(_make_one, keywords) for _ in range(int(num_envs))]
    return gym.vector.AsyncVectorEnv(fns, context=context)


SUMO_ID = "SafeMerge-SUMO-v0"
#: Steps of an episode (TimeLimit): 30 s at dt = 0.1 s, as SafeMerge-v0.
SUMO_STEPS = 300


def register() -> None:
    if SUMO_ID not in gym.registry:
        gym.register(
            id=SUMO_ID,
            entry_point="safemerge.sumo_env:SafeMergeSumoEnv",
            vector_entry_point="safemerge.sumo_env:make_vector_env",
            max_episode_steps=SUMO_STEPS,
        )

