"""Pictures of a run: the arena with its field, coverage discs and robots coloured by LED.

`draw_arena` draws one snapshot on a matplotlib Axes and returns the field's image (for a colour
bar); `led_handles` gives the legend entries of a controller's LED colours (what each colour
means, from the firmware's docstrings and the paper's Figs. 4, 7 and 8); `save_final_png` writes
a run's final.png (field colour bar, LED legend); `save_gif` an animation of a run.

The field is drawn as the robots read it: a field sampled `nearest` (quadrants) with crisp cell
edges, a `bilinear` one (cone, image) interpolated. Figures are built with matplotlib's object
API (`matplotlib.figure.Figure`, rendered by Agg when saved): nothing here selects a backend or
touches pyplot's global state, so importing this module changes nothing for a caller's own plots.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import PatchCollection
from matplotlib.figure import Figure
from matplotlib.image import AxesImage
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Polygon

from hal.palette import LED_BLUE, LED_COUNT, LED_CYAN, LED_FAULT, LED_GREEN, LED_PURPLE, LED_RED, LED_YELLOW
from simhost.field import Field
from simhost.world import BoxObstacle, CircleObstacle, Obstacle

#: Name of each hal.palette index, for legends (kept off the board: hal.palette is firmware).
LED_NAMES = ("off", "red", "green", "blue", "yellow", "purple", "cyan", "fault")
#: Display colour of each hal.palette index, 0xRRGGBB.
LED_RGB = (0x404040, 0xE41A1C, 0x4DAF4A, 0x377EB8, 0xFFD92F, 0x984EA3, 0x17BECF, 0x000000)
assert len(LED_NAMES) == len(LED_RGB) == LED_COUNT

#: What each LED colour means, per controller (the firmware modules' docstrings; paper Figs. 4, 7, 8).
_LRSF = {LED_RED: "heading for Q1", LED_GREEN: "heading for Q2", LED_PURPLE: "heading for Q3",
         LED_BLUE: "heading for Q4", LED_YELLOW: "stopped", LED_CYAN: "backing off"}
LED_MEANINGS: dict[str, dict[int, str]] = {
    "hrsf-hardcoded": {LED_RED: "orbiting", LED_GREEN: "backing off", LED_YELLOW: "stopped"},
    "hrsf-rl": {LED_RED: "keep speed", LED_PURPLE: "speed up", LED_YELLOW: "stopped"},
    "hrsf-pace": {LED_RED: "Eq. 3 pace", LED_PURPLE: "full speed", LED_YELLOW: "holding", LED_GREEN: "backing off"},
    "lrsf-hardcoded": _LRSF,
    "lrsf-rl": _LRSF,
    "lrsf-gather-rl": {LED_RED: "heading for Q1", LED_YELLOW: "waiting", LED_CYAN: "backing off"},
}
FIELD_LABEL = "field value (floor reading / 1023)"
#: Field drawing: light enough that the LED colours on top stay readable.
_FIELD_ALPHA = 0.55


def _rgb(index: int) -> tuple[float, float, float]:
    c = LED_RGB[int(index)]
    return ((c >> 16) & 255) / 255.0, ((c >> 8) & 255) / 255.0, (c & 255) / 255.0


def led_handles(controller: str, shown: np.ndarray | None = None) -> list[Line2D]:
    """Legend entries for `controller`'s LED colours, plus any other colour in `shown` (a fault, say)."""
    meanings = dict(LED_MEANINGS.get(controller, {}))
    extra = sorted({int(c) for c in np.unique(shown)} - set(meanings)) if shown is not None else []
    for c in extra:
        meanings[c] = "firmware fault" if c == LED_FAULT else LED_NAMES[c]
    return [Line2D([], [], linestyle="none", marker="o", markersize=8, markerfacecolor=_rgb(c),
                   markeredgecolor="black", markeredgewidth=0.6, label=f"{LED_NAMES[c]}: {text}")
            for c, text in meanings.items()]


def draw_arena(
    ax: Axes,
    field: Field,
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    led: np.ndarray,
    coverage_radius_mm: float,
    robot_radius_mm: float,
    obstacles: tuple[Obstacle, ...] = (),
    title: str = "",
    field_kind: str = "",
) -> AxesImage:
    """One snapshot: field (grey), coverage discs, robots in their LED colour with a nose line.

    `field_kind` "quadrants" also names the quadrants Q1..Q4. Returns the field's image."""
    w, h = field.width_mm, field.height_mm
    interpolation = "nearest" if field.sampling == "nearest" else "bilinear"
    im = ax.imshow(field.grid, cmap="Greys_r", vmin=0.0, vmax=1.0, extent=(0, w, h, 0), interpolation=interpolation,
                   alpha=_FIELD_ALPHA)
    if field_kind == "quadrants":  # Q1 upper-left, Q2 upper-right, Q3 lower-right, Q4 lower-left (y down)
        for q, (fx, fy, ha, va) in enumerate(((0.02, 0.02, "left", "top"), (0.98, 0.02, "right", "top"),
                                              (0.98, 0.98, "right", "bottom"), (0.02, 0.98, "left", "bottom")), 1):
            ax.text(fx * w, fy * h, f"Q{q}", ha=ha, va=va, fontsize=9, color="#222222", alpha=0.8)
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
    return im


def field_colorbar(fig: Figure, im: AxesImage, ax) -> None:
    """The field's colour bar beside `ax` (one Axes or a list of them)."""
    cb = fig.colorbar(im, ax=ax, shrink=0.8, pad=0.02)
    cb.set_label(FIELD_LABEL, fontsize=9)
    cb.ax.tick_params(labelsize=8)


def save_final_png(path: Path, field: Field, result, title: str) -> Path:
    """Write the last recorded frame of `result` (a simhost.sim.RunResult) as a PNG."""
    sc = result.scenario
    fig = Figure(figsize=(7.4, 7.2), dpi=110, layout="constrained")
    ax = fig.add_subplot()
    im = draw_arena(ax, field, result.x[-1], result.y[-1], result.heading[-1], result.led[-1],
                    sc.coverage_radius_mm, sc.robot_radius_mm, sc.obstacles, title, sc.field_kind)
    field_colorbar(fig, im, ax)
    handles = led_handles(sc.controller, result.led[-1])
    fig.legend(handles=handles, loc="outside lower center", ncol=min(3, len(handles)), fontsize=8,
               title=f"LED ({sc.controller})", title_fontsize=8, frameon=False)
    fig.savefig(path)
    return path


def save_gif(path: Path, field: Field, result, title: str, max_frames: int = 120, fps: int = 10) -> Path:
    """An animated GIF of a run's recorded frames (at most `max_frames`, evenly spaced)."""
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    sc = result.scenario
    frames = np.unique(np.linspace(0, len(result.tick) - 1, min(max_frames, len(result.tick))).round().astype(int))
    fig = Figure(figsize=(5.0, 5.0), dpi=80)
    FigureCanvasAgg(fig)  # the animation writer draws through the figure's canvas
    ax = fig.add_subplot()

    def draw(i: int):
        ax.clear()
        draw_arena(ax, field, result.x[i], result.y[i], result.heading[i], result.led[i],
                   sc.coverage_radius_mm, sc.robot_radius_mm, sc.obstacles, f"{title}, t = {result.tick[i]}",
                   sc.field_kind)
        return []

    anim = FuncAnimation(fig, draw, frames=list(frames), blit=False)
    anim.save(path, writer=PillowWriter(fps=fps))
    return path
