"""Limited-memory BFGS over several independent problems at once, in plain numpy.

A face's relocation (`mesher.relocate`) is a minimisation over a few hundred
coordinates: numpy's cost per call, not the arithmetic, sets its time (G1: 125 energy
calls per face at 0.3 ms each, mostly call overhead). Here the problems' coordinates
are laid end to end in one vector and every problem takes its own L-BFGS steps (its
own directions, history, line search and stopping) through the same numpy calls. Each
problem's sums are taken over its own segment alone (`np.add.reduceat`, whose sum of a
segment is the same bits wherever the segment lies), so its result depends on its own
coordinates and energy alone, never on the problems beside it, and is the same bits
whether it is minimised alone or with others. (Scipy's Fortran L-BFGS-B spent most of its time in threaded BLAS calls on
such short vectors: 1.6 s against 0.24 s on one W1 face.)"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

MEMORY = 8
"""Corrections each problem keeps."""
ARMIJO = 1e-4
STALL_DROP = 1e-9
"""A step that lowers a problem's value by less than this share of it has stalled."""

Energy = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
"""energy(x, problems) -> (each listed problem's value, the gradient over x): x holds the
listed problems' coordinates end to end, in the order of `problems` (any subset of the
problems, in increasing order)."""


@dataclass
class Stopping:
    iterations: int
    plateau_iterations: int
    plateau_drop: float
    """A problem stops once its last `plateau_iterations` steps lowered its value by less
    than this share of it."""


def minimise(energy: Energy, starts: list[np.ndarray], first_moves: np.ndarray, stop: Stopping) -> list[np.ndarray]:
    """The minimum found for each problem from its start `starts[i]` (a flat vector),
    its first step moving no coordinate more than `first_moves[i]`. A problem stops when
    three steps running no longer lower its value by a relative STALL_DROP, on a
    plateau (`stop`), after `stop.iterations` steps, or when its line search cannot
    lower its value any more (it keeps the last point that did)."""
    sizes = np.array([len(s) for s in starts], dtype=np.int64)
    if np.any(sizes == 0):
        raise ValueError("every problem needs at least one coordinate")
    first_moves = np.asarray(first_moves, dtype=float)
    result: list[np.ndarray | None] = [None] * len(starts)
    run = _Run(sizes, np.concatenate(starts), first_moves)
    run.value, run.grad = energy(run.x, np.arange(len(starts)))
    values = [run.value.copy()]

    def finish(done: np.ndarray) -> None:
        for k in np.flatnonzero(done):
            result[k] = run.x[run.start[k] : run.start[k] + run.size[k]].copy()
        run.active &= ~done

    for _ in range(stop.iterations):
        if not run.active.any():
            break
        direction = -run.two_loop(run.grad)
        direction[~run.active[run.owner]] = 0.0
        slope = run.segment_sum(run.grad * direction)
        reset = run.active & (slope >= 0.0)
        if reset.any():
            run.count[reset] = 0
            turned = reset[run.owner]
            direction[turned] = -run.grad[turned]
            slope[reset] = -run.segment_sum(run.grad * run.grad)[reset]
        finish(run.active & (slope == 0.0))
        largest = run.segment_max(np.abs(direction))
        step = np.where(run.count > 0, 1.0, run.first_moves / np.maximum(largest, 1e-300))
        new_x, new_value, new_grad = run.x.copy(), run.value.copy(), run.grad.copy()
        searching, accepted = run.active.copy(), np.zeros_like(run.active)
        while searching.any():
            trial = run.x + step[run.owner] * direction
            # only the problems still searching are worked out (never the finished ones;
            # a backtracking step is usually one or two problems'): each one's figures do
            # not depend on the others
            coords = searching[run.owner]
            some_value, some_grad = energy(trial[coords], np.flatnonzero(searching))
            trial_value = np.full(len(searching), np.nan)
            trial_value[searching] = some_value
            trial_grad = np.zeros(len(trial))
            trial_grad[coords] = some_grad
            with np.errstate(invalid="ignore"):
                ok = searching & np.isfinite(trial_value) & (trial_value <= run.value + ARMIJO * step * slope)
            took = ok[run.owner]
            new_x[took], new_grad[took], new_value[ok] = trial[took], trial_grad[took], trial_value[ok]
            accepted |= ok
            searching &= ~ok
            step = np.where(searching, 0.5 * step, step)
            gave_up = searching & (step * largest < 1e-9 * run.first_moves)
            finish(gave_up)
            searching &= ~gave_up
        s, y = new_x - run.x, new_grad - run.grad
        sy, yy, ss = run.segment_sum(s * y), run.segment_sum(y * y), run.segment_sum(s * s)
        run.remember(accepted & (sy > 1e-12 * np.sqrt(ss * yy)), s, y, sy, yy)
        stalled_now = run.value - new_value <= STALL_DROP * np.maximum(np.abs(run.value), 1.0)
        run.stalled = np.where(accepted, np.where(stalled_now, run.stalled + 1, 0), run.stalled)
        run.x, run.value, run.grad = new_x, new_value, new_grad
        values.append(run.value.copy())
        done = accepted & (run.stalled >= 3)
        if len(values) > stop.plateau_iterations:
            done |= accepted & (values[-1 - stop.plateau_iterations] - run.value
                                <= stop.plateau_drop * np.abs(run.value))
        finish(done)
    finish(run.active.copy())
    return result  # type: ignore[return-value]


class _Run:
    """The problems being minimised, their coordinates end to end, and each one's
    state: its correction history (the newest `count[k]` of the MEMORY rows of S, Y, ...,
    the newest last), line-search start, stall count."""

    def __init__(self, size: np.ndarray, x: np.ndarray, first_moves: np.ndarray):
        self.size, self.x = size, x
        self.start = np.concatenate([[0], np.cumsum(size)[:-1]]).astype(np.int64)
        self.owner = np.repeat(np.arange(len(size)), size)
        self.first_moves = first_moves
        self.active = np.ones(len(size), dtype=bool)
        self.count = np.zeros(len(size), dtype=np.int64)
        self.stalled = np.zeros(len(size), dtype=np.int64)
        # row j of each: the corrections j-th from the oldest, one array per row so that
        # a correction added by every problem moves no data
        self.s = [np.zeros(len(x)) for _ in range(MEMORY)]
        self.y = [np.zeros(len(x)) for _ in range(MEMORY)]
        self.rho = [np.zeros(len(size)) for _ in range(MEMORY)]
        self.sy = [np.zeros(len(size)) for _ in range(MEMORY)]
        self.yy = [np.ones(len(size)) for _ in range(MEMORY)]
        self.value = np.zeros(len(size))
        self.grad = np.zeros(len(x))

    def segment_sum(self, v: np.ndarray) -> np.ndarray:
        return np.add.reduceat(v, self.start)

    def segment_max(self, v: np.ndarray) -> np.ndarray:
        return np.maximum.reduceat(v, self.start)

    def two_loop(self, grad: np.ndarray) -> np.ndarray:
        """Each problem's inverse Hessian estimate applied to its part of `grad`."""
        q = grad.copy()
        alphas = [np.zeros(len(self.size)) for _ in range(MEMORY)]
        oldest = MEMORY - int(self.count.max())
        everyone = int(self.count.min())
        for j in range(MEMORY - 1, oldest - 1, -1):
            alphas[j] = self.rho[j] * self.segment_sum(self.s[j] * q)
            if j < MEMORY - everyone:
                alphas[j] = np.where(j >= MEMORY - self.count, alphas[j], 0.0)
            q -= np.repeat(alphas[j], self.size) * self.y[j]
        has = self.count > 0
        q *= np.repeat(np.where(has, self.sy[-1] / np.where(has, self.yy[-1], 1.0), 1.0), self.size)
        for j in range(oldest, MEMORY):
            beta = self.rho[j] * self.segment_sum(self.y[j] * q)
            if j < MEMORY - everyone:
                beta = np.where(j >= MEMORY - self.count, beta, 0.0)
            q += np.repeat(alphas[j] - beta, self.size) * self.s[j]
        return q

    def remember(self, which: np.ndarray, s: np.ndarray, y: np.ndarray, sy: np.ndarray, yy: np.ndarray) -> None:
        """Add the correction (s, y) of the problems `which` as their newest."""
        if not which.any():
            return
        rho, yy = 1.0 / np.where(which, sy, 1.0), np.where(which, yy, 1.0)
        if np.all(which | ~self.active):  # the others have finished: their rows no longer count
            for rows, new in ((self.s, s), (self.y, y), (self.rho, rho), (self.sy, sy), (self.yy, yy)):
                rows.pop(0)
                rows.append(new.copy())
        else:
            coords = which[self.owner]
            for rows, new, mask in ((self.s, s, coords), (self.y, y, coords), (self.rho, rho, which),
                                    (self.sy, sy, which), (self.yy, yy, which)):
                shifted = [np.where(mask, rows[j + 1], rows[j]) for j in range(MEMORY - 1)]
                rows[:] = shifted + [np.where(mask, new, rows[-1])]
        self.count = np.where(which, np.minimum(self.count + 1, MEMORY), self.count)
