"""The shortcut skeleton shared by the shortcut optimisers, and SAShortcut on the sensitivity cost (Algorithm 4.6).

Shared by :class:`SAShortcut` (this module), :class:`~flightsamp.optimize.shortcut_gains.SAShortcutGains` and
:class:`~flightsamp.optimize.extended_shortcut.SAExtendedShortcut`: locating a time on a chain of segments
(:func:`locate`, :func:`state_at`), drawing the random pair t₁ < t₂ (:func:`draw_pair`, per piece
:func:`draw_times`), the zero-jerk head of a shortcut (:func:`cut_head`); the loop, the acceptance of a cheaper robust
candidate and the stop conditions are :class:`~flightsamp.optimize.base.LocalOptimizer`'s.

SAShortcut improves a robust plan for the sensitivity cost (eq. 4.2) of the whole trajectory
(:class:`SensitivityProblem`). Each iteration draws two times t₁ < t₂ uniformly on the current best trajectory
(SampleOnTraj, line 4) and builds a candidate through q(t₁) and q(t₂), continuous up to the jerk:

* head, the part before q(t₁): either the current trajectory up to t₁ (the segment holding t₁ truncated there with a
  zero-jerk cut, the shortcut then starting from that cut's end state), or one kinospline from the start to q(t₁)
  (Algorithm 4.6 line 7, Steer(q_init, q₁));
* the shortcut, a kinospline to q(t₂) (line 5);
* tail, the part after q(t₂): either a kinospline q(t₂) → the end of the segment holding t₂ followed by the remaining
  segments unchanged, or one kinospline q(t₂) → goal (line 8, Steer(q₂, q_goal)).

Each of head and tail is re-steered with probability ``resteer`` (default 0.5) and kept otherwise. Algorithm 4.6 as
written re-steers both (``resteer=1``); keeping them (``resteer=0``) is the classic shortcut of [GO07], which only
replaces the piece between the two states and must meet the current trajectory's velocity and acceleration at both
states; re-steering the ends lets a candidate leave a detour of the input path (docs/plans.md compares the two).

The new pieces are checked plainly first (CollisionFree, line 6); then the whole candidate is tracked by the closed
loop from the root conditions (lines 10–12) and, if its cost is lower, robustly checked (line 14) before it replaces
the best. Robustness is therefore preserved: the output is robust whenever the input is.

Stop (:class:`~flightsamp.optimize.base.OptimizeStop`): iterations, time, or no relative improvement of at least
``convergence`` (1 %, §4.2.3) over ``patience`` consecutive iterations.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flightsamp.optimize.base import Candidate, Evaluation, LocalOptimizer
from flightsamp.planning.base import PhaseTimer, PlanStats, concatenate


# ------------------------------------------------------------------------------------------- skeleton
def locate(segments, t: float):
    """(index, local time) of time ``t`` along a chain of segments."""
    acc = 0.0
    for i, s in enumerate(segments):
        if t < acc + s.duration or i == len(segments) - 1:
            return i, min(max(t - acc, 0.0), s.duration)
        acc += s.duration
    raise ValueError("empty chain")


def draw_pair(rng: np.random.Generator, duration_s: float, min_gap_s: float):
    """(t₁, t₂): two sorted uniform times in [0, ``duration_s``] s (two draws of ``rng``); None when t₂ − t₁ is below
    ``min_gap_s``."""
    t1, t2 = np.sort(rng.uniform(0.0, duration_s, 2))
    if t2 - t1 < min_gap_s:
        return None
    return t1, t2


def piece_durations(cand: Candidate) -> np.ndarray:
    """Duration of every piece of ``cand``, s."""
    return np.array([sum(s.duration for s in cand.segments[a:b]) for a, b in cand.piece_bounds()])


def draw_times(rng: np.random.Generator, cand: Candidate, min_gap_s: float):
    """(piece, t₁, t₂): a piece drawn with probability ∝ its duration, two sorted uniform times in it (piece time, s)."""
    d = piece_durations(cand)
    k = int(rng.choice(len(d), p=d / d.sum()))
    pair = draw_pair(rng, d[k], min_gap_s)
    if pair is None:
        return None
    return k, float(pair[0]), float(pair[1])


def cut_head(problem, seg, t_local: float):
    """(head, q₁): ``seg`` of ``problem`` cut at ``t_local`` s (:meth:`~flightsamp.planning.base.Problem.cut_segment`,
    zero-jerk for kinosplines) and that cut's end state, from which a shortcut continuous up to the jerk starts;
    (None, state at ``t_local``) when ``t_local`` is the segment's start."""
    head = problem.cut_segment(seg, t_local) if t_local > 1e-9 else None
    q1 = problem.state_at(seg, t_local) if head is None else np.ascontiguousarray(head.end_state)
    return head, q1


def shortcut_piece(aprob, cand: Candidate, k: int, t1: float, t2: float, q1=None, q2=None):
    """The segments of piece ``k`` with a shortcut from local time t₁ to t₂ (states q₁, q₂ if given: the extended
    shortcut's samples off the trajectory); None when steering or the plain check fails."""
    p = aprob.problem
    a, b = cand.piece_bounds()[k]
    segs = cand.segments[a:b]
    last_piece = k == len(cand.pieces) - 1
    i, l1 = locate(segs, t1)
    j, l2 = locate(segs, t2)
    # the head ends with a zero-jerk cut and the shortcut starts from its end state, so the path is continuous up to
    # the jerk; a given q₁ (extended shortcut) is joined to the head's end state by its own link (``_join``)
    head, q_cut = cut_head(p, segs[i], l1)
    if q1 is None:
        q1 = q_cut
    q2 = p.state_at(segs[j], l2) if q2 is None else q2
    if segs[j].duration - l2 < 1e-6:
        return None
    terminal = last_piece and j == len(segs) - 1
    end = p.goal if terminal else segs[j].end_state
    short = p.steer(q1, q2, truncate=False)
    rest = None if short is None else p.steer(q2, end, truncate=False, terminal=terminal)
    if rest is None:
        return None
    if not (aprob.collision_free(short) and aprob.collision_free(rest)):
        return None
    out = list(segs[:i])
    if head is not None:
        out.append(head)
    out += [short, rest]
    out += list(segs[j + 1 :])
    return out


# ------------------------------------------------------------------------------------------- SAShortcut
class _Whole:
    """Stand-in segment for the cost of a whole trajectory (only dt is read)."""

    def __init__(self, dt):
        self.desired = type("D", (), {"dt_s": dt})()


@dataclass(eq=False)
class SensitivityProblem:
    """The problem :class:`SAShortcut` optimises: a planning problem and a path cost of the whole trajectory.

    What :class:`~flightsamp.optimize.base.LocalOptimizer` needs of an
    :class:`~flightsamp.optimize.base.AccuracyProblem` for a trajectory-only optimiser (``evaluate``, ``is_robust``,
    ``collision_free``, ``problem``), for a one-piece :class:`Candidate` from the start to the goal.

    Attributes
    ----------
    problem : Problem         closed loop, steering, checker, start, goal, dt (shared, not owned).
    cost : Cost               path cost (default :class:`~flightsamp.planning.costs.SensitivityCost`, eq. 4.2); one
                              with ``needs_tubes`` False is the total duration, s.
    timer : PhaseTimer        accumulates the "tubes" and "cost" phases of :meth:`evaluate`.
    """

    problem: object
    cost: object = None
    timer: PhaseTimer = field(default_factory=PhaseTimer)

    def __post_init__(self):
        if self.cost is None:
            from flightsamp.planning.costs import SensitivityCost

            self.cost = SensitivityCost()

    def candidate(self, segments) -> Candidate:
        """The one-piece candidate of a chain of segments, with the closed loop's gains."""
        segs = tuple(segments)
        return Candidate(segs, (len(segs),), self.problem.closed_loop.gains)

    def evaluate(self, candidates) -> list[Evaluation]:
        """Tubes (from the root conditions) and cost of every candidate, one closed-loop solve each."""
        p = self.problem
        out = []
        for c in candidates:
            with self.timer("tubes"):
                res = p.tubes(concatenate(c.segments), p.root_conditions, store_sensitivity=self.cost.needs_tubes)
            with self.timer("cost"):
                if self.cost.needs_tubes:
                    cost = self.cost.edge(_Whole(p.dt_s), res)
                else:
                    cost = float(sum(s.duration for s in c.segments))
            out.append(Evaluation(c, res, np.empty((0, 0)), cost))
        return out

    def is_robust(self, ev: Evaluation) -> bool:
        """IsRobust on the whole trajectory (the problem's robust check of its tubes)."""
        with self.timer("collision"):
            return bool(self.problem.robust_check(ev.tubes).feasible)

    def collision_free(self, segment) -> bool:
        """CollisionFree: plain check of a segment's desired trajectory (no tubes)."""
        with self.timer("collision"):
            return bool(self.problem.plain_check(segment.desired).feasible)


class SAShortcut(LocalOptimizer):
    """Robust sensitivity-aware shortcut of a robust plan (Algorithm 4.6) on a :class:`SensitivityProblem`.

    Parameters
    ----------
    min_gap_s : shortest t₂ − t₁ tried, s.
    resteer : probability that the head (tail) of a candidate is one kinospline from the start to q(t₁) (from q(t₂) to
        the goal) instead of the current trajectory (module docstring); 0 is the classic shortcut, 1 Algorithm 4.6.
    callback : called as ``callback(evaluation)`` on every accepted candidate.

    :meth:`minimize` also takes ``stats``, a :class:`~flightsamp.planning.base.PlanStats` the run's counts are added to
    (tube calls, checks, solutions, cost history, phase times, ``extra["shortcut_iterations"]``); the result holds it
    as ``stats``. Only the trajectory is optimised (the gains stay the closed loop's).
    """

    name = "sashortcut"

    def __init__(self, min_gap_s: float = 0.1, resteer: float = 0.5, callback=None):
        super().__init__(optimize_trajectory=True, optimize_gains=False, callback=callback)
        if not 0.0 <= resteer <= 1.0:
            raise ValueError(f"resteer must be a probability in [0, 1], got {resteer}")
        self.min_gap_s = float(min_gap_s)
        self.resteer = float(resteer)

    def minimize(self, problem: SensitivityProblem, start: Candidate, rng: np.random.Generator, stop=None,
                 stats: PlanStats | None = None):
        """Optimise from the robust one-piece candidate ``start`` (:meth:`SensitivityProblem.candidate`)."""
        own = stats is None
        self.stats = PlanStats() if own else stats
        problem.timer = PhaseTimer()
        res = super().minimize(problem, start, rng, stop)
        for k, v in problem.timer.times.items():
            self.stats.phase_times_s[k] = self.stats.phase_times_s.get(k, 0.0) + v
        self.stats.extra["shortcut_iterations"] = res.nit
        if own:
            self.stats.iterations = res.nit
        res.stats = self.stats
        return res

    def evaluate(self, candidates) -> list[Evaluation]:
        evs = super().evaluate(candidates)
        self.stats.tube_calls += len(evs)
        return evs

    def robust_check(self, ev: Evaluation) -> bool:
        self.stats.checks += 1
        return super().robust_check(ev)

    def accept(self, ev: Evaluation) -> None:
        self.stats.solutions += 1
        self.stats.cost_history.append((self.stats.iterations + self.it, self.elapsed(), ev.cost))
        super().accept(ev)

    def _iterate(self) -> None:
        best = list(self.best.candidate.segments)
        total = sum(s.duration for s in best)
        with self.problem.timer("sampling"):
            pair = draw_pair(self.rng, total, self.min_gap_s)
        if pair is None:
            return
        head_steer = tail_steer = False
        if self.resteer > 0.0:
            with self.problem.timer("sampling"):
                head_steer, tail_steer = (self.rng.random(2) < self.resteer).tolist()
        cand = self._candidate(best, pair[0], pair[1], head_steer, tail_steer)
        if cand is not None:
            self.offer(self.evaluate([self.problem.candidate(cand)]))

    def _candidate(self, segs, t1, t2, head_steer: bool = False, tail_steer: bool = False):
        """The candidate path through q(t₁) and q(t₂); None when a piece cannot be steered or is not collision-free.

        head: the path up to t₁ (``head_steer`` False: the segment holding t₁ cut there with a zero-jerk cut, the
        shortcut starting from that cut's end state) or one kinospline start → q(t₁) (True: Algorithm 4.6 line 7).
        tail: a kinospline q(t₂) → the end of the segment holding t₂ then the remaining segments (False), or one
        kinospline q(t₂) → goal (True: line 8). Every piece starts and ends at zero jerk or continues a zero-jerk cut,
        so the candidate is continuous up to the jerk."""
        ap = self.problem
        p, timer = ap.problem, ap.timer
        i, l1 = locate(segs, t1)
        j, l2 = locate(segs, t2)
        last = j == len(segs) - 1
        if segs[j].duration - l2 < 1e-6:
            return None
        head = []
        if head_steer and (i > 0 or l1 > 1e-9):
            q1 = p.state_at(segs[i], l1)
            with timer("steer"):
                first = p.steer(p.start, q1, truncate=False)
            if first is None:
                return None
            head = [first]
        else:
            with timer("steer"):
                cut, q1 = cut_head(p, segs[i], l1)
            head = list(segs[:i]) + ([cut] if cut is not None else [])
        q2 = p.state_at(segs[j], l2)
        tail_steer = tail_steer and not last
        end = p.goal if (last or tail_steer) else segs[j].end_state
        with timer("steer"):
            short = p.steer(q1, q2, truncate=False)
            rest = None if short is None else p.steer(q2, end, truncate=False, terminal=last or tail_steer)
        if rest is None or rest.terminal != (last or tail_steer):
            return None
        tail = [] if tail_steer else list(segs[j + 1 :])
        if not ap.cost.needs_tubes:
            old = float(sum(s.duration for s in segs))
            new = float(sum(s.duration for s in head)) + short.duration + rest.duration + float(sum(s.duration for s in tail))
            if not new < old - 1e-9:
                return None
        new_pieces = ([head[0]] if head_steer and head else []) + [short, rest]
        ok = all(ap.collision_free(s) for s in new_pieces)
        self.stats.checks += len(new_pieces)
        if not ok:
            return None
        return head + [short, rest] + tail
