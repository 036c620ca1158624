"""Pictures of a run: the arena with its field, coverage discs and robots coloured by LED.

`draw_arena` draws one snapshot on a matplotlib Axes (later figures reuse it for snapshot
strips); `save_final_png` writes a run's final.png. Headless (Agg backend).

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PatchCollection  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402

from hal.palette import LED_RGB  # noqa: E402
from simhost.field import Field  # noqa: E402
from simhost.world import BoxObstacle, CircleObstacle, Obstacle  # noqa: E402


def _rgb(index: int) -> tuple[float, float, float]:
    c = LED_RGB[int(index)]
    return ((c >> 16) & 255) / 255.0, ((c >> 8) & 255) / 255.0, (c & 255) / 255.0


def draw_arena(
    ax,
    field: Field,
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    led: np.ndarray,
    coverage_radius_mm: float,
    robot_radius_mm: float,
    obstacles: tuple[Obstacle, ...] = (),
    title: str = "",
) -> None:
    """One snapshot: field (grey), coverage discs, robots in their LED colour with a nose line."""
    w, h = field.width_mm, field.height_mm
    ax.imshow(field.grid, cmap="Greys_r", vmin=0.0, vmax=1.0, extent=(0, w, h, 0), interpolation="bilinear", alpha=0.55)
    colours = [_rgb(c) for c in led]
    discs = [Circle((px, py), coverage_radius_mm) for px, py in zip(x, y)]
    ax.add_collection(PatchCollection(discs, facecolors=colours, edgecolors=colours, alpha=0.18, linewidths=1.0))
    ax.add_collection(PatchCollection([Circle((px, py), coverage_radius_mm) for px, py in zip(x, y)],
                                      facecolors="none", edgecolors=colours, linewidths=0.8))
    bodies = [Circle((px, py), robot_radius_mm) for px, py in zip(x, y)]
    ax.add_collection(PatchCollection(bodies, facecolors=colours, edgecolors="black", linewidths=0.6))
    nx = x + robot_radius_mm * np.cos(heading)
    ny = y + robot_radius_mm * np.sin(heading)
    for k in range(len(x)):
        ax.plot([x[k], nx[k]], [y[k], ny[k]], color="black", linewidth=0.8)
    for ob in obstacles:
        if isinstance(ob, CircleObstacle):
            ax.add_patch(Circle((ob.x_mm, ob.y_mm), ob.radius_mm, facecolor="#555555", edgecolor="black"))
        elif isinstance(ob, BoxObstacle):
            ax.add_patch(Polygon(ob.corners(), closed=True, facecolor="#555555", edgecolor="black"))
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)  # y down, as the arena's frame
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], color="black", linewidth=2.0)
    if title:
        ax.set_title(title, fontsize=10)


def save_final_png(path: Path, field: Field, result, title: str) -> Path:
    """Write the last recorded frame of `result` (a simhost.sim.RunResult) as a PNG."""
    sc = result.scenario
    fig, ax = plt.subplots(figsize=(6.4, 6.4), dpi=110)
    draw_arena(ax, field, result.x[-1], result.y[-1], result.heading[-1], result.led[-1],
               sc.coverage_radius_mm, sc.robot_radius_mm, sc.obstacles, title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def save_gif(path: Path, field: Field, result, title: str, max_frames: int = 120, fps: int = 10) -> Path:
    """An animated GIF of a run's recorded frames (at most `max_frames`, evenly spaced)."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    sc = result.scenario
    frames = np.unique(np.linspace(0, len(result.tick) - 1, min(max_frames, len(result.tick))).round().astype(int))
    fig, ax = plt.subplots(figsize=(5.0, 5.0), dpi=80)

    def draw(i: int):
        ax.clear()
        draw_arena(ax, field, result.x[i], result.y[i], result.heading[i], result.led[i],
                   sc.coverage_radius_mm, sc.robot_radius_mm, sc.obstacles, f"{title}, t = {result.tick[i]}")
        return []

    anim = FuncAnimation(fig, draw, frames=list(frames), blit=False)
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path
