"""The earthworm-like crawler of the paper's section 5: two 3x9 Miura-ori strips side by side,
joined along their inner edges by a bridge, lying on a ground plane.

Frame: the body axis (the strips' 9-node direction) is +y, the head at large y; x across the
body, z up, the ground at z = 0.  Node (i, j) of a strip is its row i + n j (as in a sheet);
the left strip comes first, then the right one, shifted by its width plus the bridge gap.

The bridge: a stiff rung between the facing inner-edge nodes of the two strips at every row
(``bridge_stiffness`` x k_s l0) and a zig-zag of compliant diagonals between neighbouring rows
(``bridge_shear_stiffness`` x k_s l0), so the two halves can move differently (turning)
without the ladder becoming a mechanism.

Anchors: one per bottom row (j even, the nodes resting on the ground) of each strip.  Its
fold measure is the mean over the creases touching the row of |phi - pi| - |phi0 - pi| (> 0:
more folded than at rest).  The anchor grips (its nodes are held where they are, the paper's
ideal kinematic anchor) once the measure exceeds +``anchor_band`` and lets go when it falls
below -``anchor_band``: a hysteresis of two band widths, so noise at the threshold does not
chatter.  The measure is taken against the fold angles of the robot settled on the ground
under gravity.  Elsewhere the ground pushes back (penalty stiffness and damping) and rubs
(elasto-plastic Coulomb friction: static up to mu F_n, sliding beyond).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..physics.errors import ParameterError
from ..physics.geometry import CREASE, FACET, MiuraDesign, Sheet, build_sheet
from ..physics.model import BoundaryCondition, Materials, Model, build_model

__all__ = ['ANCHOR_AXES', 'ANCHORS', 'GRIP_ANCHORS', 'PAPER_ANCHORS', 'CrawlerDesign',
           'Crawler', 'build_crawler', 'crawler_design']

ANCHOR_AXES = ('xyz', 'xy', 'y')      # what a kinematic anchor may hold

# The paper's ideal anchors, the default (docs/CRAWLER.md, "The paper's anchors"): each
# anchor holds its bottom row's centre node fixed in the ground plane while the row is
# folded, ramped in over 50 ms and let go at once.  Holding the whole row, or the vertical
# too, locks the Miura-ori's folding (measured: the wave dies, the robot stands).
PAPER_ANCHORS = {'anchor_damping': 0.0, 'anchor_contact': 'centre', 'anchor_axes': 'xy',
                 'anchor_engage_time': 0.05, 'anchor_band': 0.03}
# The viscous grip of the whole bottom row (the default until 2026-12-21): engaged anchors
# slip 58 % of the stride
GRIP_ANCHORS = {'anchor_damping': 20.0, 'anchor_contact': 'row', 'anchor_axes': 'xyz',
                'anchor_engage_time': 0.1, 'anchor_band': 0.01}
ANCHORS = {'paper': PAPER_ANCHORS, 'grip': GRIP_ANCHORS}


def _check(name: str, value: float, lo: float, hi: float = float('inf'), unit: str = '') -> None:
    if not (isinstance(value, (int, float)) and np.isfinite(value) and lo < value < hi):
        raise ParameterError(f'crawler.{name}', value, f'({lo}, {hi}) {unit}'.strip())


@dataclass(frozen=True)
class CrawlerDesign:
    strip: MiuraDesign = field(default_factory=lambda: MiuraDesign(n=3, m=9))
    bridge_gap: float = 0.008             # m between the strips' inner edges
    bridge_stiffness: float = 10.0        # rung EA / (k_s l0)
    bridge_shear_stiffness: float = 1.0   # zig-zag diagonal EA / (k_s l0)
    ground_stiffness: float = 2000.0      # N/m per node in contact
    ground_damping: float = 2.0           # N s/m per node in contact
    friction: float = 0.0                 # Coulomb coefficient (0: the anchors are the grip)
    friction_stiffness: float = 1000.0    # N/m, tangential spring to the stick point
    friction_damping: float = 1.0         # N s/m, tangential damper of a node in contact
    # the anchors, by default PAPER_ANCHORS (GRIP_ANCHORS: the viscous grip).  anchor_band
    # [rad]: engage above +band, release below -band; anchor_damping [N s/m]: tangential grip
    # per node, 0 kinematic; anchor_engage_time [s]: time constant of the grip (kinematic: the
    # time the hold ramps in over); anchor_axes: what a kinematic anchor holds (ANCHOR_AXES);
    # anchor_contact: the nodes it acts on, its bottom row's centre node or the whole 'row'
    anchor_band: float = PAPER_ANCHORS['anchor_band']
    anchor_damping: float = PAPER_ANCHORS['anchor_damping']
    anchor_stiffness: float = 0.0         # N/m tangential spring to the point where the anchor
                                          # engaged, ramped in with the grip (0: none)
    anchor_engage_time: float = PAPER_ANCHORS['anchor_engage_time']
    anchor_axes: str = PAPER_ANCHORS['anchor_axes']
    anchor_contact: str = PAPER_ANCHORS['anchor_contact']
    mirrored: bool = True                 # right strip the mirror image of the left (and a
                                          # cross-braced bridge); False: a translated copy
                                          # (the default until 2026-12-17)

    def to_dict(self) -> dict:
        """JSON-ready (as stored with readout weights), marked as the crawler's."""
        import json
        from dataclasses import asdict
        return {'robot': 'crawler', **json.loads(json.dumps(asdict(self)))}

    def __post_init__(self) -> None:
        if self.strip.m % 2 == 0 or self.strip.m < 3 or self.strip.n < 2:
            raise ParameterError('crawler.strip', (self.strip.n, self.strip.m),
                                 'n >= 2 and an odd m >= 3 (bottom rows at both ends)')
        _check('bridge_gap', self.bridge_gap, 0.0, unit='m')
        _check('bridge_stiffness', self.bridge_stiffness, 0.0)
        _check('bridge_shear_stiffness', self.bridge_shear_stiffness, 0.0)
        _check('ground_stiffness', self.ground_stiffness, 0.0, unit='N/m')
        if not (np.isfinite(self.ground_damping) and self.ground_damping >= 0):
            raise ParameterError('crawler.ground_damping', self.ground_damping, '>= 0 N s/m')
        if not (np.isfinite(self.friction) and self.friction >= 0):
            raise ParameterError('crawler.friction', self.friction, '>= 0')
        _check('friction_stiffness', self.friction_stiffness, 0.0, unit='N/m')
        if not (np.isfinite(self.friction_damping) and self.friction_damping >= 0):
            raise ParameterError('crawler.friction_damping', self.friction_damping, '>= 0 N s/m')
        _check('anchor_band', self.anchor_band, 0.0, 1.0, 'rad')
        if not (np.isfinite(self.anchor_damping) and self.anchor_damping >= 0):
            raise ParameterError('crawler.anchor_damping', self.anchor_damping, '>= 0 N s/m')
        if not (np.isfinite(self.anchor_stiffness) and self.anchor_stiffness >= 0):
            raise ParameterError('crawler.anchor_stiffness', self.anchor_stiffness, '>= 0 N/m')
        if self.anchor_stiffness > 0 and self.anchor_damping == 0:
            raise ParameterError('crawler.anchor_stiffness', self.anchor_stiffness,
                                 '0 with kinematic anchors (anchor_damping 0)')
        _check('anchor_engage_time', self.anchor_engage_time, 0.0, unit='s')
        if self.anchor_axes not in ANCHOR_AXES:
            raise ParameterError('crawler.anchor_axes', self.anchor_axes, ' | '.join(ANCHOR_AXES))
        if self.anchor_contact not in ('row', 'centre'):
            raise ParameterError('crawler.anchor_contact', self.anchor_contact, 'row | centre')
        if not isinstance(self.mirrored, bool):
            raise ParameterError('crawler.mirrored', self.mirrored, 'true or false')


def crawler_design(anchors: str = 'paper', friction: float = 0.0, **fields) -> 'CrawlerDesign':
    """The crawler with the named anchors (ANCHORS) and ground friction mu, plus ``fields``."""
    if anchors not in ANCHORS:
        raise ParameterError('anchors', anchors, ' | '.join(ANCHORS))
    return CrawlerDesign(friction=friction, **ANCHORS[anchors], **fields)


@dataclass
class Crawler:
    design: CrawlerDesign
    model: Model
    strip_nodes: int                      # nodes per strip (left: 0 .., right: strip_nodes ..)
    strip_creases: int                    # creases per strip (left first, then right)
    bridge_bars: np.ndarray               # bar ids of the bridge
    anchor_nodes: np.ndarray              # (n_anchors, n) node ids of each anchor row
    anchor_creases: np.ndarray            # (n_anchors, k) crease ids, -1 padded
    anchor_names: tuple[str, ...]         # 'L_row0', ... head last
    anchor_side: np.ndarray               # (n_anchors,) 0 left, 1 right
    anchor_row: np.ndarray                # (n_anchors,) j of the row

    @property
    def n_anchors(self) -> int:
        return len(self.anchor_nodes)

    def crease_side(self) -> np.ndarray:
        """0 for creases of the left strip, 1 for the right one."""
        return (np.arange(self.model.n_creases) >= self.strip_creases).astype(np.int64)

    def crease_y(self) -> np.ndarray:
        """y of each crease's midpoint in the rest shape (position along the body)."""
        x = self.model.sheet.nodes
        b = self.model.sheet.bars[self.model.hinge_bar[:self.model.n_creases]]
        return 0.5 * (x[b[:, 0], 1] + x[b[:, 1], 1])

    @cached_property
    def end_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """Node ids of the head row (largest rest y) and of the tail row (smallest)."""
        y = self.model.sheet.nodes[:, 1]
        return np.flatnonzero(y >= y.max() - 1e-9), np.flatnonzero(y <= y.min() + 1e-9)

    def body_length(self) -> float:
        y = self.model.sheet.nodes[:, 1]
        return float(y.max() - y.min())


def build_crawler(design: CrawlerDesign | None = None, materials: Materials | None = None,
                  actuated=()) -> Crawler:
    design = design or CrawlerDesign()
    strip = build_sheet(design.strip)
    n, m = design.strip.n, design.strip.m
    nn, nc = strip.n_nodes, strip.n_creases
    left_inner = [design.strip.node_id(n - 1, j) for j in range(m)]
    if design.mirrored:
        # the right strip is the left one reflected across the body's mid-plane: node (i, j)
        # of the right strip is the mirror image of node (i, j) of the left, so its inner edge
        # is column n - 1 too and a crease id + nc is the mirror of the crease id
        mid = strip.nodes[:, 0].max() + 0.5 * design.bridge_gap
        right = strip.nodes * np.array([-1.0, 1.0, 1.0]) + np.array([2.0 * mid, 0.0, 0.0])
        right_inner = [nn + design.strip.node_id(n - 1, j) for j in range(m)]
        # reflection flips the fold angle's sense (phi -> 2 pi - phi); swapping the wing
        # nodes r and v restores it, so mirrored creases have equal fold and rest angles
        right_hinges = strip.hinges[:, [0, 1, 3, 2]]
        right_triangles = strip.triangles[:, [0, 2, 1]]      # counter-clockwise again
    else:
        shift = strip.nodes[:, 0].max() - strip.nodes[:, 0].min() + design.bridge_gap
        right = strip.nodes + np.array([shift, 0.0, 0.0])
        right_inner = [nn + design.strip.node_id(0, j) for j in range(m)]
        right_hinges = strip.hinges
        right_triangles = strip.triangles
    nodes = np.vstack([strip.nodes, right])
    rungs = [(a, b) for a, b in zip(left_inner, right_inner)]
    if design.mirrored:
        # both diagonals of every bay (each half the shear stiffness): a single zig-zag is
        # not mirror-symmetric
        braces = [pair for j in range(m - 1) for pair in
                  ((left_inner[j], right_inner[j + 1]), (right_inner[j], left_inner[j + 1]))]
    else:
        braces = [(left_inner[j], right_inner[j + 1]) if j % 2 == 0
                  else (right_inner[j], left_inner[j + 1])
                  for j in range(m - 1)]
    bars = np.vstack([strip.bars, strip.bars + nn, np.array(rungs + braces)])
    n_strip_bars = len(strip.bars)
    bridge = np.arange(2 * n_strip_bars, len(bars))
    is_crease = np.concatenate([strip.bar_is_crease, strip.bar_is_crease,
                                np.zeros(len(bridge), dtype=bool)])
    crease = strip.hinge_kind == CREASE
    # creases first (crease id = hinge index): left creases, right creases, then the facets
    hinges = np.vstack([strip.hinges[crease], right_hinges[crease] + nn,
                        strip.hinges[~crease], right_hinges[~crease] + nn])
    hinge_bar = np.concatenate([strip.hinge_bar[crease], strip.hinge_bar[crease] + n_strip_bars,
                                strip.hinge_bar[~crease], strip.hinge_bar[~crease] + n_strip_bars])
    kinds = np.concatenate([np.full(2 * nc, CREASE), np.full(2 * (len(strip.hinges) - nc), FACET)])
    rest = np.concatenate([strip.rest_angles[crease], strip.rest_angles[crease],
                           strip.rest_angles[~crease], strip.rest_angles[~crease]])
    labels = tuple(f'L{lab}' for lab in strip.crease_labels) + \
        tuple(f'R{lab}' for lab in strip.crease_labels)
    sheet = Sheet(design=design.strip, nodes=nodes,
                  triangles=np.vstack([strip.triangles, right_triangles + nn]), bars=bars,
                  bar_is_crease=is_crease, hinges=hinges, hinge_kind=kinds, hinge_bar=hinge_bar,
                  crease_labels=labels, rest_angles=rest, meta=dict(strip.meta, crawler=True))
    model = build_model(sheet, materials, BoundaryCondition('free'), actuated=actuated)
    model.bar_ea[bridge[:len(rungs)]] *= design.bridge_stiffness
    model.bar_ea[bridge[len(rungs):]] *= design.bridge_shear_stiffness * (
        0.5 if design.mirrored else 1.0)
    # anchors: bottom rows j = 0, 2, ..., m - 1 of each strip
    crease_bars = bars[hinge_bar[:2 * nc]]
    a_nodes, a_creases, names, side, row = [], [], [], [], []
    for s, off in ((0, 0), (1, nn)):
        for j in range(0, m, 2):
            row_ids = [off + design.strip.node_id(i, j) for i in range(n)]
            ids = row_ids if design.anchor_contact == 'row' else [row_ids[n // 2]]
            touching = np.flatnonzero(np.isin(crease_bars[:, 0], row_ids)
                                      | np.isin(crease_bars[:, 1], row_ids))
            touching = touching[(touching >= s * nc) & (touching < (s + 1) * nc)]
            a_nodes.append(ids)
            a_creases.append(touching)
            names.append(f"{'LR'[s]}_row{j}")
            side.append(s)
            row.append(j)
    width = max(len(c) for c in a_creases)
    creases = np.full((len(a_creases), width), -1, dtype=np.int64)
    for k, c in enumerate(a_creases):
        creases[k, :len(c)] = c
    return Crawler(design=design, model=model, strip_nodes=nn, strip_creases=nc,
                   bridge_bars=bridge, anchor_nodes=np.array(a_nodes, dtype=np.int64),
                   anchor_creases=creases, anchor_names=tuple(names),
                   anchor_side=np.array(side, dtype=np.int64), anchor_row=np.array(row))
