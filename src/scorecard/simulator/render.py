"""Top-down rgb_array rendering with matplotlib (Agg): walls, robot + heading, goal, geodesic
path, trajectory, people with their recent traces, LiDAR hits; on a map with site facts also the
glass (light blue) and the doors (a red opening: active, people step out; grey: inactive)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.axes import Axes

    from .site import SiteFacts
    from .world import BatchedWorld


def render_world(world: BatchedWorld, i: int = 0, trail: np.ndarray | None = None, size_px: int = 480) -> np.ndarray:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Rectangle

    f = world.fields[i]
    if f is None:
        raise ValueError(f"world {i} has no episode to render: reset it first")
    H, Wd = f.distance.shape
    res = f.resolution
    fig = Figure(figsize=(size_px / 100, size_px / 100), dpi=100)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, Wd * res)
    ax.set_ylim(0, H * res)
    ax.set_aspect("equal")
    ax.axis("off")
    for x0, y0, x1, y1 in world.boxes[i]:
        if x0 < 1e5:
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.2"))
    for cx, cy, r in world.circles[i]:
        if r > 0:
            ax.add_patch(Circle((cx, cy), r, color="0.2"))
    facts = None if world.site is None else world.site.facts[i]
    if facts is not None:
        _draw_site(ax, facts)
    path = f.path(world.start[i, :2])
    ax.plot(path[:, 0], path[:, 1], "--", color="tab:green", lw=1)
    if trail is not None and len(trail) > 1:
        ax.plot(trail[:, 0], trail[:, 1], color="tab:blue", lw=1.5)
    ax.add_patch(Circle(tuple(world.goal[i]), world.cfg.success_radius, color="tab:green", alpha=0.5))
    cr = world.crowd
    for j in np.nonzero(cr.active[i])[0]:
        h = world.hist[i, :, j]
        ax.plot(h[:, 0], h[:, 1], color="tab:orange", lw=1, alpha=0.6)
        ax.add_patch(Circle(tuple(cr.pos[i, j]), cr.radius[i, j], color="tab:orange", alpha=0.8))
    p, th = world.pos[i], world.theta[i]
    ang = th + np.arange(world.cfg.lidar_beams) * 2 * np.pi / world.cfg.lidar_beams
    hits = world.last_scan[i] < world.cfg.lidar_max_range
    ax.scatter(
        p[0] + world.last_scan[i] * np.cos(ang),
        p[1] + world.last_scan[i] * np.sin(ang),
        s=3,
        c=np.where(hits, "red", "none"),
    )
    ax.add_patch(Circle(tuple(p), world.cfg.robot_radius, color="tab:blue"))
    ax.plot([p[0], p[0] + 0.5 * np.cos(th)], [p[1], p[1] + 0.5 * np.sin(th)], color="white", lw=2)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def _draw_site(ax: Axes, facts: SiteFacts) -> None:
    """Glass panes and doors, for the human viewer (the robot cannot tell the doors apart)."""
    from matplotlib.patches import Rectangle

    for x0, y0, x1, y1 in facts.glass:
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="tab:cyan", alpha=0.9))
    for door, normal, active in zip(facts.doors, facts.normals, facts.active):
        tangent = np.array([-normal[1], normal[0]]) * 0.5
        ends = np.stack([door - tangent, door + tangent]) - normal * 0.3
        ax.plot(ends[:, 0], ends[:, 1], color="tab:red" if active else "0.6", lw=3, solid_capstyle="butt")


def write_animation(frames: list[np.ndarray], path: str | Path, fps: int = 6) -> Path:
    """GIF via Pillow (a matplotlib dependency); MP4 needs ffmpeg on PATH (matplotlib writer)."""
    path = Path(path)
    if path.suffix.lower() == ".gif":
        from PIL import Image

        imgs = [Image.fromarray(f) for f in frames]
        imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0)
        return path
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.animation as anim
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(frames[0].shape[1] / 100, frames[0].shape[0] / 100), dpi=100)
    im = plt.imshow(frames[0])
    plt.axis("off")

    def draw(k: int) -> list[Artist]:
        im.set_data(frames[k])
        return [im]

    a = anim.FuncAnimation(fig, draw, frames=len(frames))
    a.save(str(path), writer=anim.FFMpegWriter(fps=fps))
    plt.close(fig)
    return path
