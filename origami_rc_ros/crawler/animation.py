"""A top-view animation of a recorded crawler run (GIF), drawn from the bag alone: the sheet's
facets from the simulator's sheet markers (shaded by height, so the peristaltic wave shows
as it travels along the body), the engaged anchors, and the body centroid's track."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..bag.errors import BagError
from ..bag.export import ANCHORS, BODY_POSE, EXPORTED, check_topic_types, stamp_seconds
from ..bag.reader import BagReader

__all__ = ['animate_crawl_bag', 'MARKERS']

MARKERS = '/origami/sheet_markers'
ANIMATED = {MARKERS: 'visualization_msgs/msg/MarkerArray', ANCHORS: EXPORTED[ANCHORS],
            BODY_POSE: EXPORTED[BODY_POSE]}


def crawl_frames(path: str | Path, frame_period: float = 0.2, anchors: str = 'paper'):
    """(t, node positions (n, 3)) every ``frame_period`` s from the bag's sheet markers, the
    anchor commands (t, anchored) and the body track (t, x, y).  The markers list each facet
    triangle's corners in the order of the crawler's ``sheet.triangles``, which gives back the
    node positions; a bag of another sheet is refused.  ``anchors`` (robot.ANCHORS, the
    simulator's ``anchors`` parameter) says which nodes an engaged anchor holds."""
    from .robot import build_crawler, crawler_design
    crawler = build_crawler(crawler_design(anchors))
    tri = crawler.model.sheet.triangles
    frames: list[tuple[float, np.ndarray]] = []
    commands: list[tuple[float, np.ndarray]] = []
    track: list[tuple[float, float, float]] = []
    with BagReader(path) as reader:
        check_topic_types(reader, ANIMATED)
        held = {t.topic for t in reader.topics()}
        if MARKERS not in held:
            raise BagError(f'{reader.path}: no {MARKERS} (record with the simulator\'s '
                           'marker_period > 0)')
        if ANCHORS not in held:
            raise BagError(f'{reader.path}: no {ANCHORS}: not a recorded crawler run')
        next_t = -np.inf
        for topic, _, msg in reader.messages([MARKERS, ANCHORS, BODY_POSE]):
            if topic == MARKERS:
                t = stamp_seconds(msg.markers[0].header.stamp)
                if t + 1e-9 < next_t:
                    continue
                pts = np.array([(p.x, p.y, p.z) for p in msg.markers[0].points])
                if pts.shape != (3 * len(tri), 3):
                    raise BagError(f'{reader.path}: the sheet markers hold {len(pts)} points, '
                                   f'the crawler has {len(tri)} facets x 3: not the crawler')
                x = np.full((crawler.model.n_nodes, 3), np.nan)
                x[tri.ravel()] = pts
                frames.append((t, x))
                next_t = t + frame_period
            elif topic == ANCHORS:
                commands.append((stamp_seconds(msg.header.stamp),
                                np.array(msg.anchored, dtype=bool)))
            elif topic == BODY_POSE:
                track.append((stamp_seconds(msg.header.stamp), msg.pose.position.x,
                              msg.pose.position.y))
    if not frames:
        raise BagError(f'{path}: the bag holds no sheet markers')
    return crawler, frames, commands, np.array(track).reshape(-1, 3)


def animate_crawl_bag(path: str | Path, out: str | Path, frame_period: float = 0.2,
                      fps: float = 10.0, anchors: str = 'paper') -> Path:
    """The GIF ``out``: one frame every ``frame_period`` s of sim time; ``anchors`` as in
    :func:`crawl_frames`."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    crawler, frames, commands, track = crawl_frames(path, frame_period, anchors)
    tri = crawler.model.sheet.triangles
    allx = np.concatenate([x for _, x in frames])
    lo, hi = np.nanmin(allx, axis=0), np.nanmax(allx, axis=0)
    pad = 0.01
    fig, ax = plt.subplots(figsize=(4.5, 6.0), dpi=80)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect('equal')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m] (forward)')
    facets = PolyCollection([], cmap='viridis', edgecolor='k', linewidths=0.2)
    facets.set_clim(lo[2], hi[2])
    ax.add_collection(facets)
    fig.colorbar(facets, ax=ax, label='height z [m]', shrink=0.6)
    (path_line,) = ax.plot([], [], 'r-', lw=1.0, label='centroid')
    (engaged,) = ax.plot([], [], 'o', color='crimson', ms=4, label='engaged anchors')
    ax.legend(loc='lower right', fontsize=7)
    title = ax.set_title('')
    anchor_t = np.array([a[0] for a in commands])

    def draw(i: int):
        t, x = frames[i]
        facets.set_verts(x[tri][:, :, :2])
        facets.set_array(x[tri][:, :, 2].mean(axis=1))
        on = track[:, 0] <= t + 1e-9
        path_line.set_data(track[on, 1], track[on, 2])
        j = int(np.searchsorted(anchor_t, t + 1e-9)) - 1
        nodes = (np.concatenate([np.atleast_1d(crawler.anchor_nodes[g])
                                 for g in np.flatnonzero(commands[j][1])])
                 if j >= 0 and commands[j][1].any() else np.zeros(0, dtype=int))
        engaged.set_data(x[nodes, 0], x[nodes, 1])
        title.set_text(f't = {t:5.1f} s')
        return facets, path_line, engaged, title

    # the axes, colour bar and legend are drawn once; each frame redraws only its artists
    # onto that background (blitting: a full redraw per frame took most of `make demo`'s
    # minute of animation)
    from PIL import Image
    for artist in (facets, path_line, engaged, title):
        artist.set_animated(True)
    draw(0)
    fig.canvas.draw()
    background = fig.canvas.copy_from_bbox(fig.bbox)
    images = []
    for i in range(len(frames)):
        fig.canvas.restore_region(background)
        for artist in draw(i):
            fig.draw_artist(artist)
        images.append(Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()))
    plt.close(fig)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(out, save_all=True, append_images=images[1:], loop=0,
                   duration=int(round(1000 / fps)))
    return out
