"""Best leader cooperative search: Algorithm 5.1.

Every vehicle ``m`` in turn is the leader: it takes its best myopic path, and the others
take their best paths constrained by the neighbour on the leader's side, outwards along
the chain. The wave with the best team return wins.

The waves are computed the way the decentralised protocol runs them: one *right sweep*
(vehicle ``v`` extends, in one batch, every wave whose leader is left of it) and one
*left sweep* (every wave whose leader is right of it). A wave dies where a follower has
no feasible constrained path.

Wave value (the shared convention, reproduced by the protocol): ``right_m`` is
accumulated from the leader outwards, ``R_m + R_{m+1} + ... + R_N``, ``left_m`` likewise
``R_{m-1} + ... + R_1`` (``0.0`` for ``m = 1``), and the wave is worth
``left_m + right_m``. Ties go to the smaller leader index.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .candidates import ChainProblem
from .errors import InfeasibleError
from .lattice import FieldWindow, LatticeSpec, check_positions
from .myopic import best_choice, best_constrained_paths, best_myopic_paths_of_team

__all__ = ["LeaderResult", "wave_totals", "best_leader_lattice", "best_leader"]


@dataclass(frozen=True)
class LeaderResult:
    """Result of Algorithm 5.1.

    Attributes
    ----------
    leader : int
        The best leader ``n*`` (0-based).
    value : float
        Its wave's value ``left + right``.
    choices : tuple of int
        Candidate (canonical path) index of each vehicle in the winning wave.
    wave_values : tuple of float
        Value of every wave, ``-inf`` for a wave that died.
    """

    leader: int
    value: float
    choices: tuple[int, ...]
    wave_values: tuple[float, ...]


def wave_totals(returns: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """Wave values from per-wave, per-vehicle returns.

    Parameters
    ----------
    returns : ndarray of float64, shape (N, N)
        ``returns[m, v]``: return of vehicle ``v``'s path in the wave led by ``m``.
    alive : ndarray of bool, shape (N,)

    Returns
    -------
    ndarray of float64, shape (N,)
        ``left_m + right_m``, ``-inf`` where the wave died.
    """
    n = returns.shape[0]
    out = np.full(n, -np.inf)
    for m in range(n):
        if not alive[m]:
            continue
        right = 0.0
        for v in range(m, n):
            right = right + float(returns[m, v])
        left = 0.0
        for v in range(m - 1, -1, -1):
            left = left + float(returns[m, v])
        out[m] = left + right
    return out


def _pick(totals: np.ndarray) -> int:
    m = int(np.argmax(totals))
    if totals[m] == -np.inf:
        raise InfeasibleError("best leader: every leader's wave reached a follower with no feasible path")
    return m


def best_leader_lattice(spec: LatticeSpec, window: FieldWindow, positions: np.ndarray) -> LeaderResult:
    """Algorithm 5.1 on the lattice, with the DPs of Algorithms 4.1 and 4.3.

    Parameters
    ----------
    spec : LatticeSpec
    window : FieldWindow
        ``L`` rows of returns.
    positions : ndarray of int, shape (N,)

    Returns
    -------
    LeaderResult
        ``choices`` are canonical path indices.

    Notes
    -----
    ``N`` unconstrained DPs and ``N - 1`` batched constrained DPs per sweep, each batch
    of at most ``N`` waves: ``O(N^2 L^2 |U|)`` work (Lemma 5.2), ``O(N)`` vectorised
    DP calls.
    """
    pos = check_positions(spec, window, positions)
    n, L = pos.shape[0], spec.lookahead
    paths = np.zeros((n, n, L), dtype=np.int64)
    index = np.full((n, n), -1, dtype=np.int64)
    rets = np.full((n, n), -np.inf)
    alive = np.ones(n, dtype=bool)
    own = best_myopic_paths_of_team(spec, window, pos)  # every leader's 4.1, in one batch
    cols = best_choice(own)
    for m in range(n):
        col = int(cols[m])
        if col < 0:
            alive[m] = False
            continue
        paths[m, m], index[m, m], rets[m, m] = own.paths[m, col], own.index[m, col], own.values[m, col]

    def extend(v: int, nb: int, waves: list[int], side: str) -> None:
        waves = [m for m in waves if alive[m]]
        if not waves:
            return
        bp = best_constrained_paths(spec, window, int(pos[v]), int(pos[nb]), paths[waves, nb], side)  # type: ignore[arg-type]
        cols = best_choice(bp)
        for b, m in enumerate(waves):
            c = int(cols[b])
            if c < 0:
                alive[m] = False
            else:
                paths[m, v], index[m, v], rets[m, v] = bp.paths[b, c], bp.index[b, c], bp.values[b, c]

    for v in range(1, n):  # right sweep: waves led from the left of v
        extend(v, v - 1, list(range(v)), "left")
    for v in range(n - 2, -1, -1):  # left sweep: waves led from the right of v
        extend(v, v + 1, list(range(v + 1, n)), "right")
    totals = wave_totals(rets, alive)
    m = _pick(totals)
    return LeaderResult(m, float(totals[m]), tuple(int(i) for i in index[m]), tuple(float(t) for t in totals))


def best_leader(problem: ChainProblem) -> LeaderResult:
    """Algorithm 5.1 over explicit candidate sets (Example 2, and the enumeration reference).

    The leader takes its best candidate; each follower the best candidate feasible with
    its neighbour's choice. Ties: the smaller candidate index.

    Notes
    -----
    ``O(N^2 K)`` with ``K`` the largest candidate set (Lemma 5.2 with ``|U| = K``, L = 1).
    """
    n = problem.n_vehicles
    rets = np.full((n, n), -np.inf)
    choice = np.full((n, n), -1, dtype=np.int64)
    alive = np.ones(n, dtype=bool)

    def best_among(v: int, idx: np.ndarray) -> int:
        if idx.shape[0] == 0:
            return -1
        r = problem.vehicles[v].returns[idx]
        k = int(np.argmax(r))
        return -1 if r[k] == -np.inf else int(idx[k])

    for m in range(n):
        c = best_among(m, np.arange(problem.vehicles[m].size))
        if c < 0:
            alive[m] = False
            continue
        choice[m, m] = c
        for v in range(m + 1, n):
            c = best_among(v, problem.links[v - 1].successors(int(choice[m, v - 1])))
            if c < 0:
                break
            choice[m, v] = c
        else:
            for v in range(m - 1, -1, -1):
                c = best_among(v, problem.links[v].predecessors(int(choice[m, v + 1])))
                if c < 0:
                    break
                choice[m, v] = c
            else:
                rets[m] = [problem.vehicles[v].returns[choice[m, v]] for v in range(n)]
                continue
        alive[m] = False
    totals = wave_totals(rets, alive)
    m = _pick(totals)
    return LeaderResult(m, float(totals[m]), tuple(int(i) for i in choice[m]), tuple(float(t) for t in totals))
