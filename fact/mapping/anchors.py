"""Anchor pairs: edges of a registered scene that the scene itself vouches for, with no ground truth.

Self-supervised adaptation (fact.adapt) treats an anchor's transform as error-free and injects errors
around it, so an anchor must be right to well within the first class bound (3 cm). An edge is an anchor when
every check it can take passes:
- **converges**: GICP re-registration from the edge's transform (fact.mapping.registration.reregister) moves
  the source scan's points by at most ``max_drift_m`` on average (epsilon between the two transforms);
- **well constrained**: neither scan leaves a translation direction unconstrained (fact.mapping.degeneracy),
  since along such an axis the registration converges anywhere;
- **kinematically plausible**: an odometry edge's motion is within the vehicle's limits and, where the scene
  has measured speeds, within their noise (fact.mapping.evidence.kinematic_evidence);
- **closes its cycles of three**: for consecutive odometry edges i->i+1->i+2, scan i+2 registered directly
  to scan i from the chained guess lands within ``max_cycle_m`` of the chain; a cycle that does not close
  refuses both its edges. Edges in no such cycle (loops, the ends) go by the other checks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from fact.errors import FactError
from fact.geometry import epsilon
from fact.io.scene import Edge, Scene
from fact.mapping.degeneracy import scan_constraint
from fact.mapping.evidence import kinematic_evidence
from fact.mapping.registration import crop_range, reregister

MAX_DRIFT_M = 0.015  # half the I0 bound: what a converged re-registration may still move a good edge
MAX_CYCLE_M = 0.03  # the I0 bound, over two edges


@dataclass
class AnchorCheck:
    """One edge's checks; ``reason`` says why it is refused (None: an anchor)."""

    edge: Edge
    drift_m: float | None  # epsilon between the edge's T and its re-registration; None where GICP failed
    weak: bool  # a scan of the pair leaves translation unconstrained
    implausible: bool  # the kinematic check fails
    cycle_m: float | None = None  # worst closure of a cycle of three through it; None where it has none
    failed: str | None = None  # the first check it fails: converges, constrained, kinematic or cycle
    reason: str | None = None  # that, for a person to read

    @property
    def ok(self) -> bool:
        return self.reason is None

    def to_json(self) -> dict:
        return {"target": self.edge.target, "source": self.edge.source, "kind": self.edge.kind,
                "drift_m": self.drift_m, "weak": self.weak, "implausible": self.implausible,
                "cycle_m": self.cycle_m, "failed": self.failed, "reason": self.reason}  # fmt: skip


def _moved(scene: Scene, target: int, source: int, T: np.ndarray) -> float | None:
    """Epsilon over the source's points between T and GICP's re-registration from T (None: GICP failed)."""
    src = crop_range(scene.scans[source].points, scene.sensor)
    tgt = crop_range(scene.scans[target].points, scene.sensor)
    try:
        T_reg = reregister(src, tgt, T).T
    except FactError:
        return None
    return epsilon(src, T, T_reg)


def check_anchors(
    scene: Scene,
    *,
    max_drift_m: float = MAX_DRIFT_M,
    max_cycle_m: float = MAX_CYCLE_M,
    progress: bool = True,
) -> list[AnchorCheck]:
    """Every edge of the scene checked as a possible anchor (the module docstring), in edge order."""
    kin = kinematic_evidence(scene)
    checks = []
    for e, k in zip(tqdm(scene.edges, desc="anchors", unit="edge", disable=not progress), kin):
        weak = scan_constraint(scene, e.target).weak or scan_constraint(scene, e.source).weak
        checks.append(AnchorCheck(e, _moved(scene, e.target, e.source, e.T), weak, k is not None and k.implausible))
    by_pair = {(c.edge.target, c.edge.source): c for c in checks if c.edge.kind == "odometry"}
    for (i, j), a in list(by_pair.items()):
        b = by_pair.get((j, j + (j - i)))
        if b is None or not (a.drift_m is not None and b.drift_m is not None):
            continue
        closure = _moved(scene, i, b.edge.source, a.edge.T @ b.edge.T)
        closure = np.inf if closure is None else closure
        for c in (a, b):
            c.cycle_m = closure if c.cycle_m is None else max(c.cycle_m, closure)
    for c in checks:
        failures = [
            ("converges", c.drift_m is None, "GICP re-registration failed"),
            ("converges", c.drift_m is not None and c.drift_m > max_drift_m,
             f"GICP re-registration moves it {c.drift_m or 0:.3f} m"),
            ("constrained", c.weak, "a scan leaves translation unconstrained"),
            ("kinematic", c.implausible, "its motion is kinematically implausible"),
            ("cycle", c.cycle_m is not None and c.cycle_m > max_cycle_m,
             f"a cycle of three through it does not close ({c.cycle_m or 0:.3f} m)"),
        ]  # fmt: skip
        c.failed, c.reason = next(((name, text) for name, bad, text in failures if bad), (None, None))
    return checks


def spread(checks: list[AnchorCheck], n: int) -> list[AnchorCheck]:
    """At most ``n`` of the anchors among ``checks``, spread evenly along the scene (by source scan)."""
    ok = sorted((c for c in checks if c.ok), key=lambda c: (c.edge.source, c.edge.target))
    if len(ok) <= n:
        return ok
    return [ok[int(k)] for k in np.linspace(0, len(ok) - 1, n).round().astype(int)]
