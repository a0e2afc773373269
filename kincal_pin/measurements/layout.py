"""The residual row layout: which rows of a problem belong to which marker and kind.

Built once per problem from its measurements (``RowLayout.of``). The measurement rows are
stacked marker by marker, and for each marker kind by kind (a pose marker: its position
rows, then its orientation rows); each block holds ``per_pose`` rows per pose, pose-major
(rows ``start + i * per_pose + j`` of pose i). Every reader of the rows — the weights, the
sigma estimates (``fit.estimate_sigmas``), planning, the metrics (``Problem.errors``) and
the diagnostics — asks the layout; nobody else decodes rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RowBlock:
    """One marker's rows of one residual kind.

    Attributes:
        marker: the marker index k.
        kind: the residual kind's registry name (``measurements.kinds.KINDS``).
        start, stop: its rows in the residual vector.
        per_pose: rows per pose.
        unit: unit of the unweighted rows ("m", "rad"; "1" for whitened rows).
        sigma: the noise group weighting them: "position" or "orientation" (a field of
            ``problem.Sigmas``), or "whitened" (already in noise units by both sigmas).
    """

    marker: int
    kind: str
    start: int
    stop: int
    per_pose: int
    unit: str
    sigma: str

    @property
    def rows(self) -> slice:
        return slice(self.start, self.stop)


class RowLayout:
    """The measurement rows of one problem (see the module docstring)."""

    def __init__(self, blocks, n_poses: int):
        self.blocks: tuple[RowBlock, ...] = tuple(blocks)
        self.n_poses = int(n_poses)
        self.n_rows = self.blocks[-1].stop if self.blocks else 0
        self.rows_per_pose = sum(b.per_pose for b in self.blocks)

    @classmethod
    def of(cls, meas, residual: str = "pose", n_actuated: int | None = None) -> RowLayout:
        """The layout of ``meas`` for the residual kind of the problem: "pose" (each marker's
        own kinds, ``kinds.marker_kinds``) or "ik" (one block of actuator rows)."""
        from .kinds import KINDS, marker_kinds
        n, blocks, start = len(meas), [], 0
        if residual == "ik":
            assert n_actuated is not None, "an ik layout needs n_actuated"
            kind = KINDS["ik"]
            k = meas.markers[0].index
            return cls([RowBlock(k, "ik", 0, n * n_actuated, n_actuated, kind.unit, kind.sigma)], n)
        for m in meas.markers:
            for name in marker_kinds(m):
                kind = KINDS[name]
                stop = start + n * kind.rows_per_pose
                blocks.append(RowBlock(m.index, name, start, stop, kind.rows_per_pose,
                                       kind.unit, kind.sigma))
                start = stop
        return cls(blocks, n)

    def __iter__(self):
        return iter(self.blocks)

    def __repr__(self) -> str:
        return ("RowLayout(" + ", ".join(f"{b.kind}{b.marker}[{b.start}:{b.stop}]"
                                         for b in self.blocks) + ")")

    def of_marker(self, k: int) -> list[RowBlock]:
        return [b for b in self.blocks if b.marker == k]

    def groups(self) -> set[str]:
        """The noise groups present ("position", "orientation", "whitened")."""
        return {b.sigma for b in self.blocks}

    def sigma_of(self, block: RowBlock, sigmas) -> float:
        """The weight's sigma of a block [its unit] (1 for whitened rows)."""
        return 1.0 if block.sigma == "whitened" else float(getattr(sigmas, block.sigma))

    def weights(self, sigmas) -> np.ndarray:
        """(n_rows,) 1 / sigma of each row."""
        w = np.empty(self.n_rows)
        for b in self.blocks:
            w[b.rows] = 1.0 / self.sigma_of(b, sigmas)
        return w

    def unweighted(self, r: np.ndarray, sigmas) -> dict:
        """{(marker, kind): (N, per_pose) rows in their unit} from weighted residuals ``r``
        (weighted by ``sigmas``)."""
        return {(b.marker, b.kind): r[b.rows].reshape(self.n_poses, b.per_pose)
                * self.sigma_of(b, sigmas) for b in self.blocks}

    def by_group(self, r: np.ndarray, sigmas) -> dict:
        """{noise group: every row of that group in its unit, concatenated} (whitened rows:
        as they are)."""
        out: dict = {}
        for b in self.blocks:
            out.setdefault(b.sigma, []).append(r[b.rows] * self.sigma_of(b, sigmas))
        return {g: np.concatenate(v) for g, v in out.items()}

    def rows_in_group(self, group: str) -> int:
        return sum(b.stop - b.start for b in self.blocks if b.sigma == group)

    def pose_rows(self) -> np.ndarray:
        """(N, rows_per_pose) row indices of each pose, blocks in layout order: ``J[idx]``
        is (N, rows_per_pose, n), each pose's rows together (planning)."""
        n = self.n_poses
        parts = [b.start + np.arange(n)[:, None] * b.per_pose + np.arange(b.per_pose)[None]
                 for b in self.blocks]
        return np.concatenate(parts, axis=1) if parts else np.zeros((n, 0), int)

    def pose_row_blocks(self) -> list[tuple[RowBlock, slice]]:
        """Each block and its columns among a pose's rows (``pose_rows``' second axis)."""
        out, c = [], 0
        for b in self.blocks:
            out.append((b, slice(c, c + b.per_pose)))
            c += b.per_pose
        return out
