"""The search's starts: its options (SearchOptions), a start (Start: a gaze schedule, hand routes,
its controls), the starts of each stage (build_starts, route_starts, the timing candidates,
random_starts) and a search's result (SearchResult)."""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace

import numpy as np

from ..guesses import HAND_ROUTES, gate_midpoints, hand_paths, initial_guess
from ..model import layout
from ..problem import EyeHandProblem
from ..solvers.result import SolverResult

THROUGH = ("through", "through")


@dataclass(frozen=True)
class SearchOptions:
    """What the search's stages take (the config's `search` section, read once by
    pipeline.settings): the gaze orders x lead times x target delays of stage 1 and the minimum
    dwell between jumps and the saccade's duration of every guess; the hand routes of stage 2;
    the plans, steps and budget of the timing stage 3; the plain still-gaze start; and how many of
    a surrogate search's plans are re-solved."""

    orders: tuple[tuple[str, ...], ...]
    lead_times_s: tuple[float, ...]
    target_delays_s: tuple[float, ...]
    min_dwell_s: float
    saccade_s: float
    routes: tuple[tuple[str, str], ...]
    refine_plans: int
    refine_steps_s: tuple[float, ...]
    refine_max_solves: int
    include_plain: bool
    surrogate_plans: int


@dataclass(frozen=True)
class Start:
    """An initial guess: its gaze schedule ((jump time s, element label), ...), hand routes
    (left hand, right hand), the stage that made it, and its controls U0 (N, 6)."""

    name: str
    schedule: tuple[tuple[float, str], ...]
    routes: tuple[str, str]
    stage: str  # plain | schedule | init | route | timing | warm_start | surrogate
    U0: np.ndarray = field(repr=False)

    @property
    def key(self) -> tuple:
        return (self.schedule, self.routes, self.stage == "init")


@dataclass
class SearchResult:
    """Every start solved (in the order solved), its result, and the index of the best."""

    starts: list[Start]
    results: list[SolverResult]
    best: int
    wall_time_s: float
    surrogate: "SearchResult | None" = None  # the stand-in's own search (run_surrogate_search)

    @property
    def result(self) -> SolverResult:
        return self.results[self.best]

    @property
    def start(self) -> Start:
        return self.starts[self.best]


def given_start(name: str, U0: np.ndarray) -> Start:
    """A start that is not built from a schedule: a warm start, search.init, the plain guess."""
    return Start(name, (), THROUGH, name, np.asarray(U0, dtype=float))


def gate_crossing_times(problem: EyeHandProblem) -> dict[str, float]:
    """When each hand reaches its gate's level on the through-the-gates guess (seconds)."""
    tau = problem.params.tau
    h1, h2 = hand_paths(problem.scene, problem.N)
    mid = gate_midpoints(problem.scene)
    out = {}
    for gate, path in (("left", h1), ("right", h2)):
        k = int(np.argmax(path[:, 1] >= mid[gate][1]))
        out[gate] = k * tau
    return out


def _resolve(token: str, crossing: dict[str, float]) -> str:
    first, second = sorted(crossing, key=crossing.get)
    return {"first_gate": f"{first}_gate", "second_gate": f"{second}_gate"}.get(token, token)


def schedule_points(problem: EyeHandProblem) -> dict[str, np.ndarray]:
    """The point each schedule label sends the gaze to: gate midpoints and the target."""
    points = {f"{g}_gate": p for g, p in gate_midpoints(problem.scene).items()}
    points["target"] = np.asarray(problem.scene.target, dtype=float)
    return points


def schedule_name(schedule, routes=THROUGH) -> str:
    name = "-".join(f"{lab}@{t:.2f}" for t, lab in schedule) or "still"
    return name if routes == THROUGH else f"{name} hands {routes[0]}/{routes[1]}"


def make_start(problem: EyeHandProblem, schedule, routes, stage: str, options: SearchOptions,
               hands_U: np.ndarray | None = None) -> Start:
    """A start from a schedule and routes; hands_U (N, 4) replaces the routes' hand controls
    (a warm start from a solved plan's hands)."""
    sc, N, tau = problem.scene, problem.N, problem.params.tau
    points = schedule_points(problem)
    U0 = initial_guess(sc, N, tau, [(t, points[lab]) for t, lab in schedule], routes,
                       options.saccade_s)
    if hands_U is not None:
        U0[:, :4] = hands_U
    name = "plain" if stage == "plain" else schedule_name(schedule, routes)
    return Start(name, tuple(schedule), tuple(routes), stage, U0)


def _clip_schedule(times, labels, options: SearchOptions, horizon, tau):
    out, t_prev = [], -np.inf
    for t, lab in zip(times, labels):
        t = float(np.clip(max(t, t_prev + options.min_dwell_s), tau, horizon - 2 * tau))
        out.append((round(t, 6), lab))
        t_prev = t
    return tuple(out)


def build_starts(problem: EyeHandProblem, options: SearchOptions, init_U0: np.ndarray | None = None) -> list[Start]:
    """Stage 1: the plain start (still gaze), one start per order x lead time x target delay
    (hands through their gates), and the start read from `search.init` if given.

    A gate is entered `lead` seconds before its hand reaches it on the guess (never earlier than
    `min_dwell` after the previous jump); the target `target_delay` after the hand of the last gate
    visited passed it.
    """
    N, tau = problem.N, problem.params.tau
    crossing = gate_crossing_times(problem)
    starts = []
    if options.include_plain:
        starts.append(make_start(problem, (), THROUGH, "plain", options))
    if init_U0 is not None:
        starts.append(given_start("init", init_U0))
    for order, lead, delay in itertools.product(options.orders, options.lead_times_s,
                                                options.target_delays_s):
        labels = [_resolve(tok, crossing) for tok in order]
        times, last_gate_time = [], 0.0
        for label in labels:
            if label == "target":
                times.append(last_gate_time + delay)
            else:
                last_gate_time = crossing[label.split("_")[0]]
                times.append(last_gate_time - lead)
        schedule = _clip_schedule(times, labels, options, N * tau, tau)
        starts.append(make_start(problem, schedule, THROUGH, "schedule", options))
    return unique_starts(starts)


def route_starts(problem: EyeHandProblem, schedule, options: SearchOptions) -> list[Start]:
    """Stage 2: the schedule with every hand-route pair of `search.routes` but through/through."""
    return [make_start(problem, schedule, tuple(r), "route", options)
            for r in options.routes if tuple(r) != THROUGH]


def unique_starts(starts: list[Start], seen: set | None = None) -> list[Start]:
    """Starts with a schedule and routes not seen before (each is solved once)."""
    seen = set() if seen is None else seen
    out = []
    for s in starts:
        if s.key not in seen:
            seen.add(s.key)
            out.append(s)
    return out


def _timing_candidates(start: Start, delta: float, options: SearchOptions, horizon: float, tau: float):
    """Schedules with one jump moved by +-delta, clipped to the trial (so that a coarse step can
    move the first jump to the trial's start), order kept, jumps at least min_dwell apart."""
    times = [t for t, _ in start.schedule]
    labels = [lab for _, lab in start.schedule]
    gap = options.min_dwell_s
    out = []
    for j, sign in itertools.product(range(len(times)), (1.0, -1.0)):
        new = list(times)
        new[j] = round(float(np.clip(new[j] + sign * delta, tau, horizon - 2 * tau)), 6)
        ok = new[j] != times[j] and all(b - a >= gap - 1e-9 for a, b in zip(new, new[1:]))
        if ok:
            out.append(tuple(zip(new, labels)))
    return out


def random_starts(problem: EyeHandProblem, options: SearchOptions, rng: np.random.Generator, count: int) -> list[Start]:
    """`count` starts drawn at random, for checking the search against a dense random one: a random
    sequence of up to two distinct gates (either order), followed by the target with probability
    0.8; jump times uniform over the trial, sorted, at least min_dwell apart; each hand's route
    uniform over HAND_ROUTES."""
    horizon, tau = problem.N * problem.params.tau, problem.params.tau
    gap = options.min_dwell_s
    starts = []
    while len(starts) < count:
        gates = list(rng.permutation(["left_gate", "right_gate"])[: rng.integers(0, 3)])
        labels = gates + (["target"] if rng.random() < 0.8 else [])
        times = np.sort(rng.uniform(tau, horizon - 0.2, size=len(labels)))
        if np.any(np.diff(times) < gap):
            continue
        routes = tuple(str(r) for r in rng.choice(HAND_ROUTES, size=2))
        schedule = tuple((round(float(t), 4), lab) for t, lab in zip(times, labels))
        stage = "schedule" if labels else "plain"
        start = make_start(problem, schedule, routes, stage, options)
        starts.append(replace(start, name=f"random {schedule_name(schedule, routes)}"))
    return starts


def starts_summary(starts: list[Start], results: list[SolverResult]) -> list[dict]:
    return [
        {"name": s.name, "stage": s.stage, "routes": list(s.routes),
         "schedule": [{"time_s": t, "element": lab} for t, lab in s.schedule],
         "cost": r.cost, "status": r.status, "iterations": r.iterations, "solve_time_s": r.wall_time_s,
         "certificate_min_eig_quu": r.info.get("certificate_min_eig_quu"),
         "certificate_margin": r.info.get("certificate_margin")}
        for s, r in zip(starts, results)
    ]


assert layout.NU == 6
