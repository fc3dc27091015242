"""Picture sheets of the NavNet world: floor maps and camera views per task, furniture, layouts.

Writes PNG files (matplotlib) like the paper's Fig. 6::

    python -m examples.navnet.pictures --out docs/_static/navnet --seeds 0 1 2

Files:
    ``views_task{A,B,C}.png``: per seed, the robot's floor map for the task (goal red,
    the viewpoints as numbered blue arrows; furniture the map does not show drawn orange)
    next to the camera images at those viewpoints.
    ``furniture.png``: the 23 furniture kinds as the camera sees them.
    ``layouts.png``: top views of random layouts (walls, furniture, goal).
    ``env_render_task{T}.png``: ``NavNetEnv.render()`` frames of a short episode.

The options are the fields of :class:`PicturesConfig` (checked when it is made, in Python as
on the command line); :func:`run` writes the sheets of one.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from examples.common.cli import int_in, run_cli, seed_value
from examples.common.config_cli import ConfigError, check_fields, check_sequence, option, parse_config
from examples.common.config_cli import build_parser as parser_of
from examples.navnet.world.draw import topdown_image
from examples.navnet.world.grid import HEADINGS
from examples.navnet.world.layout import FURNITURE, Layout, PlacedObject, TextureParams, generate_layout
from examples.navnet.world.scene import MAX_SUPERSAMPLE, Scene
from examples.navnet.world.tasks import TASKS, sample_start

PROG = "python -m examples.navnet.pictures"
#: Camera views per layout in a sheet (each is a column of the figure).
MAX_VIEWS = 16
_COUNTS = (("views", int_in(1, MAX_VIEWS)), ("supersample", int_in(1, MAX_SUPERSAMPLE)))


@dataclass(frozen=True)
class PicturesConfig:
    """Write PNG sheets of NavNet floor maps and camera views per task (like the paper's Fig. 6)."""

    out: Path = option(Path("docs/_static/navnet"), "output directory (created if missing)", type=Path)
    seeds: tuple[int, ...] = option((0, 1, 2), "layout seeds of the view sheets", type=seed_value, nargs="+")
    tasks: tuple[str, ...] = option(tuple(TASKS), "tasks to draw", nargs="+", choices=TASKS)
    views: int = option(4, "camera views per layout", type=_COUNTS[0][1])
    layout_seeds: tuple[int, ...] = option(tuple(range(100, 112)), "seeds of the layouts sheet", type=seed_value,
                                           nargs="+")
    supersample: int = option(1, "render at this factor and average down (1 = the images the robot gets)",
                              type=_COUNTS[1][1])
    no_furniture: bool = option(False, "skip the furniture sheet")

    def __post_init__(self) -> None:
        check_fields(self, required=("out",), paths=("out",), numbers=_COUNTS, switches=("no_furniture",))
        for name in ("seeds", "layout_seeds"):
            object.__setattr__(self, name, check_sequence(getattr(self, name), name, parse=seed_value,
                                                          min_count=1 if name == "seeds" else 0))
        object.__setattr__(self, "tasks", check_sequence(self.tasks, "tasks", choices=TASKS))


def _matplotlib():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str) -> None:
    """Save a figure as a palette PNG (256 colours: about a third of the RGB size)."""
    import io

    from PIL import Image

    buffer = io.BytesIO()
    fig.savefig(buffer, dpi=110, format="png")
    buffer.seek(0)
    with Image.open(buffer) as image:
        image.convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)


def interesting_poses(layout: Layout, task: str, count: int, rng: np.random.Generator) -> list[tuple[int, int, int]]:
    """Viewpoints that mostly face furniture 2-3 cells ahead (else random start poses)."""
    poses: list[tuple[int, int, int]] = []
    for _ in range(400):
        if len(poses) == count:
            break
        pose = sample_start(layout, task, rng)
        if layout.object_mask[pose[:2]]:
            continue
        i, j, l = pose
        di, dj = HEADINGS[l]
        ahead = []
        for d in (1, 2, 3):
            ci, cj = i + d * di, j + d * dj
            if layout.walls[ci, cj]:
                break
            ahead.append(layout.object_mask[ci, cj])
        want_object = len(poses) < count - 1  # the last view may be anything
        # furniture 2-3 cells ahead with the cell in front clear: the whole piece is in view
        framed = len(ahead) >= 2 and not ahead[0] and any(ahead[1:])
        if (framed or not want_object) and all(abs(i - p[0]) + abs(j - p[1]) > 2 for p in poses):
            poses.append(pose)
    while len(poses) < count:
        poses.append(sample_start(layout, task, rng))
    return poses


def _arrow(ax, pose, label, color="#2860dc"):
    i, j, l = pose
    di, dj = HEADINGS[l]
    ax.annotate(
        "", xy=(j + 0.5 * dj, i + 0.5 * di), xytext=(j - 0.35 * dj, i - 0.35 * di),
        arrowprops=dict(arrowstyle="-|>", color=color, lw=1.6, mutation_scale=9),
    )
    ax.text(j - 0.55 * dj - 0.45 * abs(di), i - 0.55 * di - 0.45 * abs(dj), str(label), color=color,
            fontsize=7, ha="center", va="center", fontweight="bold")


def views_sheet(task: str, seeds: Sequence[int], views: int, out: str, supersample: int = 1) -> str:
    """Floor map + camera views, one row per seed, for one task; returns the file path."""
    plt = _matplotlib()
    fig, axes = plt.subplots(len(seeds), views + 1, figsize=(1.5 + 1.9 * views, 1.65 * len(seeds)),
                             gridspec_kw={"width_ratios": [1.15] + [1.33] * views}, squeeze=False)
    for row, seed in enumerate(seeds):
        layout = generate_layout(seed)
        rng = np.random.default_rng([seed, TASKS.index(task)])
        poses = interesting_poses(layout, task, views, rng)
        ax = axes[row, 0]
        ax.imshow(topdown_image(layout, task, cell_px=9), extent=(-0.5, 18.5, 18.5, -0.5), interpolation="nearest")
        for k, pose in enumerate(poses, 1):
            _arrow(ax, pose, k)
        ax.set_title(f"seed {seed}: map, task {task}", fontsize=7, pad=2)
        with Scene(layout, supersample=supersample) as scene:
            for k, pose in enumerate(poses, 1):
                axc = axes[row, k]
                axc.imshow(scene.render(pose), interpolation="nearest")
                axc.set_title(f"view {k}  (i, j, l) = {pose}", fontsize=7, pad=2)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(
        f"Task {task}: " + {
            "A": "furniture is visual only (passable, orange: not on the map)",
            "B": "furniture collides and is on the map (grey)",
            "C": "furniture collides, the map shows walls only (orange: not on the map)",
        }[task],
        fontsize=8,
    )
    fig.tight_layout(pad=0.4, rect=(0, 0, 1, 0.96))
    path = os.path.join(out, f"views_task{task}.png")
    _save(fig, path)
    plt.close(fig)
    return path


def furniture_sheet(out: str, supersample: int = 1) -> str:
    """Each furniture kind in a small plain room, seen from two cells away."""
    plt = _matplotlib()
    from examples.navnet.world.layout import _object_color

    walls = np.ones((5, 5), bool)
    walls[1:4, 1:4] = False
    cols = 6
    rows = math.ceil(len(FURNITURE) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(1.45 * cols, 1.35 * rows), squeeze=False)
    rng = np.random.default_rng(2)
    for ax in axes.ravel():
        ax.axis("off")
    for k, kind in enumerate(FURNITURE):
        obj = PlacedObject(kind, (2, 3), math.pi, _object_color(kind, rng))
        layout = Layout(0, walls, (obj,), goal=(1, 1), wall_height=1.7,
                        wall_texture=TextureParams("plain", (0.86, 0.84, 0.78), (0.8, 0.8, 0.8), 1, 0))
        with Scene(layout, supersample=supersample) as scene:
            image = scene.render((2, 1, 0))
        ax = axes.ravel()[k]
        ax.imshow(image, interpolation="nearest")
        ax.set_title(kind.replace("_", " "), fontsize=7, pad=2)
    fig.suptitle(f"The {len(FURNITURE)} furniture kinds (camera views, 60 x 80)", fontsize=8)
    fig.tight_layout(pad=0.3, rect=(0, 0, 1, 0.95))
    path = os.path.join(out, "furniture.png")
    _save(fig, path)
    plt.close(fig)
    return path


def layouts_sheet(seeds: Sequence[int], out: str) -> str:
    """Top views of layouts: walls black, furniture grey, goal red."""
    plt = _matplotlib()
    cols = min(6, len(seeds))
    rows = math.ceil(len(seeds) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(1.5 * cols, 1.75 * rows), squeeze=False, layout="constrained")
    for ax in axes.ravel():
        ax.axis("off")
    for ax, seed in zip(axes.ravel(), seeds):
        layout = generate_layout(seed)
        ax.imshow(topdown_image(layout, None, cell_px=9), interpolation="nearest")
        ax.set_title(f"seed {seed}: {len(layout.objects)} objects", fontsize=7, pad=2)
    fig.suptitle("Random 19 x 19 layouts", fontsize=8)
    path = os.path.join(out, "layouts.png")
    _save(fig, path)
    plt.close(fig)
    return path


def env_frames_sheet(out: str, seed: int = 0, task: str = "B") -> str:
    """``NavNetEnv.render()`` frames of a short episode (camera view + top view with the robot)."""
    from PIL import Image

    from examples.navnet.world.env import NavNetEnv

    env = NavNetEnv(task, render_mode="rgb_array")
    env.reset(seed=seed)
    frames = [env.render()]
    for action in (1, 0, 0):  # turn left, forward, forward
        env.step(action)
        frames.append(env.render())
    env.close()
    gap = np.full((frames[0].shape[0], 10, 3), 255, np.uint8)
    rows = [np.concatenate([frames[0], gap, frames[1]], 1), np.concatenate([frames[2], gap, frames[3]], 1)]
    sheet = np.concatenate([rows[0], np.full((10, rows[0].shape[1], 3), 255, np.uint8), rows[1]], 0)
    path = os.path.join(out, f"env_render_task{task}.png")
    Image.fromarray(sheet).quantize(256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)
    return path


def build_parser() -> argparse.ArgumentParser:
    """The command line: one option per field of :class:`PicturesConfig`."""
    return parser_of(PicturesConfig, prog=PROG, description=PicturesConfig.__doc__)


def run(config: PicturesConfig) -> list[str]:
    """Write the sheets of ``config`` into ``config.out`` (created if missing); their paths.

    Raises:
        ConfigError: ``--out`` cannot be created or is not writable.
    """
    out = str(config.out)
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create --out {out!r}: {exc}") from None
    if not os.access(out, os.W_OK):
        raise ConfigError(f"--out {out!r} is not writable")
    written = [views_sheet(task, config.seeds, config.views, out, config.supersample) for task in config.tasks]
    if not config.no_furniture:
        written.append(furniture_sheet(out, config.supersample))
    if config.layout_seeds:
        written.append(layouts_sheet(config.layout_seeds, out))
    written.append(env_frames_sheet(out, seed=config.seeds[0], task=config.tasks[0]))
    return written


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    config = parse_config(parser, PicturesConfig, argv)
    try:
        written = run(config)
    except ConfigError as err:
        parser.error(str(err))
    for path in written:
        print(f"wrote {path} ({os.path.getsize(path) / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, PROG))
