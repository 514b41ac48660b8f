"""Communication graph of Section 2: adjacency A, leader access A0, Laplacian L and Assumption A.

Agents are numbered 1..N in scenario files (0 is the leader) and 0..N-1 in arrays. ``a_ij = 1`` means
agent i receives agent j's state. Edges are stored sparsely (CSR by receiving agent), never as an
N x N matrix on the hot path.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import GraphError
from .attitude import Array


@dataclass(frozen=True)
class Graph:
    """Augmented digraph: follower edges (dst receives from src) and leader access a0."""

    n: int
    src: np.ndarray  # (E,) sending agent of each follower edge, 0-based
    dst: np.ndarray  # (E,) receiving agent, sorted
    ptr: np.ndarray  # (N+1,) CSR pointer: edges of agent i are ptr[i]:ptr[i+1]
    a0: Array  # (N,) 1 where the agent sees the leader
    offsets: Array = field(repr=False)  # (E, P) c_ij of follower edges
    offsets0: Array = field(repr=False)  # (N, P) c_i0 (zero where a0 = 0)

    @classmethod
    def from_neighbors(
        cls,
        neighbors: Mapping[int, Sequence[int]],
        n: int,
        offsets: Mapping[tuple[int, int], Sequence[float]] | None = None,
        where: str = "graph",
        p: int = 3,
    ) -> Graph:
        """Build from augmented neighbour sets {i: [j, ...]} (1-based, 0 = leader) and optional
        formation offsets {(i, j): c_ij}, each of the agents' width p (x in R^p); raises GraphError naming
        the key path."""
        for i in neighbors:
            if not isinstance(i, int) or not 1 <= i <= n:
                raise GraphError(f"{where}.neighbors.{i}: agent {i} does not exist ({n} followers)")
        edges: list[tuple[int, int]] = []
        a0 = np.zeros(n)
        for i in range(1, n + 1):
            seen = set()
            for j in neighbors.get(i, []):
                if not isinstance(j, int) or not 0 <= j <= n:
                    raise GraphError(
                        f"{where}.neighbors.{i}: agent {j} does not exist ({n} followers; 0 is the leader)"
                    )
                if j == i:
                    raise GraphError(f"{where}.neighbors.{i}: agent {i} lists itself (no self-loops)")
                if j in seen:
                    raise GraphError(f"{where}.neighbors.{i}: agent {j} is listed twice")
                seen.add(j)
                if j == 0:
                    a0[i - 1] = 1.0
                else:
                    edges.append((i - 1, j - 1))
        edges.sort()
        dst = np.array([e[0] for e in edges], dtype=np.int64)
        src = np.array([e[1] for e in edges], dtype=np.int64)
        ptr = np.searchsorted(dst, np.arange(n + 1)).astype(np.int64)
        c = np.zeros((len(edges), p))
        c0 = np.zeros((n, p))
        index = {(int(d) + 1, int(s) + 1): k for k, (d, s) in enumerate(edges)}
        for (i, j), value in (offsets or {}).items():
            key = f"{where}.offsets.{i},{j}"
            vec = np.asarray(value, dtype=float)
            if vec.shape != (p,) or not np.all(np.isfinite(vec)):
                count = "three" if p == 3 else str(p)
                raise GraphError(f"{key}: expected {count} finite numbers, got {value!r}")
            if j == 0 and 1 <= i <= n and a0[i - 1]:
                c0[i - 1] = vec
            elif (i, j) in index:
                c[index[(i, j)]] = vec
            else:
                raise GraphError(f"{key}: agent {i} does not receive from {j}; offsets need an edge")
        graph = cls(n, src, dst, ptr, a0, c, c0)
        graph.check_assumption_a(where)
        graph.check_offsets(where)
        return graph

    # --- matrices (analysis only, never on the hot path) ----------------------------------------
    @property
    def adjacency(self) -> Array:
        """A = [a_ij], N x N."""
        A = np.zeros((self.n, self.n))
        A[self.dst, self.src] = 1.0
        return A

    @property
    def laplacian(self) -> Array:
        """L = Delta - A."""
        A = self.adjacency
        return np.diag(A.sum(axis=1)) - A

    @property
    def L_plus_A0(self) -> Array:
        """L + A0, a nonsingular M-matrix under Assumption A."""
        return self.laplacian + np.diag(self.a0)

    @property
    def sigma_min(self) -> float:
        """sigma_min(L + A0), which bounds the disagreement error by eq. (6)."""
        return float(np.linalg.svd(self.L_plus_A0, compute_uv=False)[-1])

    @property
    def sigma_min_lower_bound(self) -> float:
        """Topology-free lower bound of sigma_min(L + A0) from Section 3 (Hong and Pan 1992)."""
        n = self.n
        return ((n - 1) / n) ** ((n - 1) / 2) / (n**2 + n - 1)

    @property
    def lambda_max(self) -> float:
        """Largest eigenvalue modulus of L + A0 (sets the loop's stiffness)."""
        return float(np.max(np.abs(np.linalg.eigvals(self.L_plus_A0))))

    @property
    def degree(self) -> Array:
        """In-degree of each follower among followers."""
        return np.diff(self.ptr).astype(float)

    # --- Assumption A -----------------------------------------------------------------------------
    def assumption_a_problem(self, weights: Array | None = None, a0: Array | None = None) -> str | None:
        """Why Assumption A fails for these edge weights (None when it holds)."""
        w = np.ones(len(self.src)) if weights is None else np.asarray(weights)
        leader = self.a0 if a0 is None else a0
        live = w > 0
        src, dst = self.src[live], self.dst[live]
        if not np.any(leader > 0):
            return "no follower sees the leader (list 0 among some agent's neighbours)"
        indeg = np.bincount(dst, minlength=self.n)
        outdeg = np.bincount(src, minlength=self.n)
        for i in range(self.n):
            if indeg[i] != outdeg[i]:
                return (
                    f"not balanced: agent {i + 1} receives from {indeg[i]} agents but sends to "
                    f"{outdeg[i]} (every follower needs as many in- as out-neighbours)"
                )
        # info flows src -> dst; from every agent, every other must be reachable along that flow
        out = [[] for _ in range(self.n)]
        for s, d in zip(src, dst, strict=True):
            out[s].append(d)
        for start in range(self.n):
            seen = np.zeros(self.n, dtype=bool)
            seen[start] = True
            queue = deque([start])
            while queue:
                for nxt in out[queue.popleft()]:
                    if not seen[nxt]:
                        seen[nxt] = True
                        queue.append(nxt)
            if not seen.all():
                missing = int(np.flatnonzero(~seen)[0])
                return f"not strongly connected: agent {missing + 1} is not reachable from agent {start + 1}"
        return None

    def check_assumption_a(self, where: str = "graph") -> None:
        """Raise GraphError unless the followers' graph is strongly connected and balanced and at
        least one follower sees the leader (Assumption A)."""
        problem = self.assumption_a_problem()
        if problem:
            raise GraphError(f"{where}: {problem}")

    def check_offsets(self, where: str = "graph", tol: float = 1e-9) -> None:
        """A formation is feasible when c_ij = c_i - c_j and c_i0 = c_i for some c_i (eq. 5)."""
        if not (np.any(self.offsets) or np.any(self.offsets0)):
            return
        rows, rhs = [], []
        for k, (i, j) in enumerate(zip(self.dst, self.src, strict=True)):
            r = np.zeros(self.n)
            r[i], r[j] = 1.0, -1.0
            rows.append(r)
            rhs.append(self.offsets[k])
        for i in np.flatnonzero(self.a0):
            r = np.zeros(self.n)
            r[i] = 1.0
            rows.append(r)
            rhs.append(self.offsets0[i])
        B, c = np.array(rows), np.array(rhs)
        ci = np.linalg.lstsq(B, c, rcond=None)[0]
        residual = np.abs(B @ ci - c).max(axis=1)
        if residual.max() > tol:
            k = int(np.argmax(residual))
            pair = (
                f"{self.dst[k] + 1},{self.src[k] + 1}" if k < len(self.src)
                else f"{np.flatnonzero(self.a0)[k - len(self.src)] + 1},0"
            )
            raise GraphError(
                f"{where}.offsets.{pair}: offsets are inconsistent around a cycle (no c_i with "
                "c_ij = c_i - c_j exists); make the offsets around every cycle sum to zero"
            )

    def formation_offsets(self) -> Array:
        """c_i of eq. (5): each agent's offset with respect to the leader, (N, P)."""
        rhs = self.offsets0.copy()
        np.add.at(rhs, self.dst, self.offsets)
        return np.linalg.solve(self.L_plus_A0, rhs)


def ring(n: int, leader_agents: Sequence[int] = (1,)) -> dict[int, list[int]]:
    """Directed ring 1 <- N, k <- k-1 with the leader seen by ``leader_agents`` (1-based)."""
    return {i: ([0] if i in leader_agents else []) + [n if i == 1 else i - 1] for i in range(1, n + 1)}


def random_balanced_digraph(n: int, n_leader: int, rng: np.random.Generator,
                            extra_cycles: int = 0, tries: int = 2000, restarts: int = 20) -> dict[int, list[int]]:
    """A random graph satisfying Assumption A: the union of 1 + extra_cycles edge-disjoint random
    Hamiltonian cycles (each adds one in- and one out-edge per agent, so the union is balanced and
    strongly connected) and ``n_leader`` distinct agents seeing the leader. Augmented neighbour sets,
    1-based, 0 = leader, as in scenario files."""
    if n < 1 or not 1 <= n_leader <= n:
        raise GraphError(f"random_digraph: n_leader must be between 1 and the number of agents ({n}), got {n_leader}")
    cycles = 1 + extra_cycles if n > 1 else 0
    if not 0 <= extra_cycles <= max(n - 2, 0):
        raise GraphError(f"random_digraph: {n} agents hold at most {max(n - 2, 0)} extra edge-disjoint Hamiltonian "
                         f"cycles, got extra_cycles = {extra_cycles}")
    for _ in range(restarts):  # greedy: redraw a cycle that overlaps the union; if stuck, start again
        edges: set[tuple[int, int]] = set()  # (receiver, sender), 0-based
        for _ in range(cycles):
            for _ in range(tries):
                order = rng.permutation(n)
                cycle = {(int(order[(k + 1) % n]), int(order[k])) for k in range(n)}
                if not cycle & edges:
                    edges |= cycle
                    break
            else:
                break
        else:
            break
    else:
        raise GraphError(f"random_digraph: found no {cycles} edge-disjoint Hamiltonian cycles on {n} agents; "
                         "lower extra_cycles")
    leaders = set(rng.choice(n, size=n_leader, replace=False).tolist())
    return {i + 1: ([0] if i in leaders else []) + sorted(s + 1 for d, s in edges if d == i) for i in range(n)}
