"""What a solver reports while it runs: callbacks, the iteration table, the per-iteration log.

A solver calls, on every callback it is given (crocoddyl's `setCallbacks`):

* `start(entry)` once, with the initial guess: {"iter": 0, "cost", "lambda", "time", "infeasible"};
* `iteration(entry)` after every line search, and once more when the regularisation limit ends the
  solve, with the JSON-friendly log entry (keys below);
* `detail(text)` for what only a close look needs (every line-search trial, every failed
  factorisation);
* `finish(result)` with the SolverResult.

A log entry: iter, cost (after the step), lambda (the one the step was computed with), grad (the
normalised feed-forward size), expected (of the last trial), expected_full (of the full step),
actual, ratio, n_backward, n_forward, n_nonfinite, accepted, alpha (None if rejected), time (s
since the start), and "event" ("line_search_failed", "regularization_limit") where one happened.
`replay(log, cost_history, callbacks)` feeds a saved log to the same callbacks, so a finished
solve's table looks like the live one.
"""
from __future__ import annotations

from typing import Callable, Iterable


class Callback:
    """No-op base: a callback overrides what it needs."""

    def start(self, entry: dict) -> None:
        pass

    def iteration(self, entry: dict) -> None:
        pass

    def detail(self, text: str) -> None:
        pass

    def finish(self, result) -> None:
        pass


class IterationLog(Callback):
    """Records every iteration's entry (what a SolverResult keeps as info["log"])."""

    def __init__(self):
        self.entries: list[dict] = []

    def iteration(self, entry: dict) -> None:
        self.entries.append(entry)


class IterationTable(Callback):
    """The iteration table, one row per iteration, through `echo` (e.g. print).

    header_every: repeat the header every so many rows (0: once); details: also echo every
    line-search trial and failed factorisation; summary: after the solve, echo its status, the
    certificate and the timings.
    """

    COLS = (" iter", "        cost", "    expected", "      actual", "    alpha", "    lambda",
            "      grad", "  time[s]")
    TIMINGS = ("build", "derivatives", "lagrangian_hessians", "backward_pass", "forward_pass", "certificate",
               "setup", "total")

    def __init__(self, echo: Callable[[str], None], header_every: int = 25, details: bool = False,
                 summary: bool = True):
        self.echo = echo
        self.header_every = header_every
        self.details = details
        self.summary = summary
        self.lines = 0

    def row(self, it, cost, expected, actual, alpha, lam, grad, t, note=""):
        every = self.header_every
        if self.lines == 0 or (every and self.lines % every == 0):
            self.echo("".join(self.COLS))
        self.lines += 1

        def e(v, w=12, fmt="{:.5e}"):
            return ("-" if v is None else fmt.format(v)).rjust(w)

        self.echo(f"{it:5d}{e(cost)}{e(expected)}{e(actual)}{e(alpha, 9, '{:.2e}')}"
                  f"{e(lam, 10, '{:.2e}')}{e(grad, 10, '{:.2e}')}{t:9.3f}{note}")

    def start(self, entry: dict) -> None:
        self.row(0, entry["cost"], None, None, None, entry.get("lambda"), None, entry.get("time") or 0.0,
                 "  (infeasible start)" if entry.get("infeasible") else "")

    def iteration(self, entry: dict) -> None:
        t = entry.get("time") or 0.0
        event = entry.get("event")
        if event == "regularization_limit":
            self.row(entry["iter"], entry.get("cost"), None, None, None, entry.get("lambda"), None, t,
                     "  regularization limit")
        elif entry.get("accepted"):
            self.row(entry["iter"], entry.get("cost"), entry.get("expected"), entry.get("actual"),
                     entry.get("alpha"), entry.get("lambda"), entry.get("grad"), t)
        else:
            self.row(entry["iter"], entry.get("cost"), entry.get("expected_full"), None, None, entry.get("lambda"),
                     entry.get("grad"), t, "  no acceptable step")

    def detail(self, text: str) -> None:
        if self.details:
            self.echo(text)

    def finish(self, result) -> None:
        if not self.summary:
            return
        info = result.info
        self.echo(f"DDP ({info['method']}, regularization {info['regularization']}, {info['backend']}): "
                  f"{result.status} after {result.iterations} iterations, cost {result.cost:.10e} ({info['message']})")
        margin = info.get("certificate_margin")
        self.echo(f"  min eig Quu (unregularised) {info['certificate_min_eig_quu']:.4e}, certificate margin "
                  f"{'-' if margin is None else format(margin, '.4e')}, lambda {info['lambda_final']:.3e}")
        timings = info["timings"]
        self.echo("  timings [s]: " + ", ".join(f"{name} {timings[name]:.4f}" for name in self.TIMINGS))
        self.echo("  (lagrangian_hessians: the per-stage h calls, included in backward_pass and certificate)")


def replay(log: Iterable[dict], cost_history: list[float], callbacks: Iterable[Callback],
           accepted_only: bool = True) -> None:
    """Feed a finished solve's log (info["log"]) to `callbacks` as the solver fed them live: the
    start (cost_history[0]), then each entry (only the accepted steps with accepted_only)."""
    callbacks = tuple(callbacks)
    if cost_history:
        for cb in callbacks:
            cb.start({"iter": 0, "cost": cost_history[0], "lambda": None, "time": 0.0})
    for entry in log:
        if accepted_only and not entry.get("accepted"):
            continue
        for cb in callbacks:
            cb.iteration(entry)
