"""Time the NavNet world on one core: layouts, scene construction, camera frames.

Usage::

    python -m examples.navnet.world.benchmark [--envs 10] [--frames 200] [--renderer tiny|egl]
        [--supersample 1] [--stats 200]

Prints one JSON object. Wall-clock and process (CPU) times are both reported: on a
shared machine the CPU time per frame is the steadier number. The options are the fields of
:class:`BenchmarkConfig` (checked when it is made, in Python as on the command line);
:func:`run` times one.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass

import numpy as np

from examples.common.cli import int_in, run_cli, seed_value
from examples.common.config_cli import build_parser as parser_of
from examples.common.config_cli import check_fields, option, parse_config

from .grid import bfs_distances
from .layout import generate_layout
from .scene import MAX_SUPERSAMPLE, RENDERERS, Scene
from .tasks import collision_grid, sample_start

PROG = "python -m examples.navnet.world.benchmark"
#: Layouts built (or drawn for the statistics) and frames rendered per scene: bounds of a timing run.
MAX_LAYOUTS = 100_000
MAX_FRAMES = 100_000
_COUNTS = (("envs", int_in(1, MAX_LAYOUTS)), ("frames", int_in(1, MAX_FRAMES)),
           ("supersample", int_in(1, MAX_SUPERSAMPLE)), ("seed", seed_value), ("stats", int_in(0, MAX_LAYOUTS)))


@dataclass(frozen=True)
class BenchmarkConfig:
    """Time the NavNet world on one core: layouts, scene construction, camera frames."""

    envs: int = option(10, "layouts / scenes to build", type=_COUNTS[0][1])
    frames: int = option(200, "frames rendered per scene", type=_COUNTS[1][1])
    renderer: str = option("tiny", "the scene renderer", choices=RENDERERS)
    supersample: int = option(1, "render at this factor and average down", type=_COUNTS[2][1])
    seed: int = option(0, "first layout seed", type=_COUNTS[3][1])
    stats: int = option(0, "also report layout statistics over N layouts (start-goal path lengths)",
                        type=_COUNTS[4][1], metavar="N")

    def __post_init__(self) -> None:
        check_fields(self, numbers=_COUNTS, choices=(("renderer", RENDERERS),))


def layout_statistics(layouts) -> dict:
    """Free cells, furniture count, and start-to-goal path length against uniformly random goals."""
    to_goal, to_uniform = [], []
    for layout in layouts:
        occupied = collision_grid(layout, "B")
        rng = np.random.default_rng(layout.seed)
        start = sample_start(layout, "B", rng)
        to_goal.append(bfs_distances(occupied, layout.goal)[start[:2]])
        free = np.argwhere(~occupied)
        other = tuple(int(v) for v in free[rng.integers(len(free))])
        to_uniform.append(bfs_distances(occupied, other)[start[:2]])
    return {
        "free_cells": float(np.mean([(~lay.walls).sum() for lay in layouts])),
        "objects": float(np.mean([len(lay.objects) for lay in layouts])),
        "start_to_goal_cells": float(np.mean(to_goal)),
        "start_to_uniform_cell_cells": float(np.mean(to_uniform)),
    }


def build_parser() -> argparse.ArgumentParser:
    """The command line: one option per field of :class:`BenchmarkConfig`."""
    return parser_of(BenchmarkConfig, prog=PROG, description=BenchmarkConfig.__doc__)


def run(config: BenchmarkConfig) -> dict:
    """The timings of ``config`` (and its layout statistics, with ``stats``), as printed."""
    seeds = range(config.seed, config.seed + config.envs)
    w0, c0 = time.perf_counter(), time.process_time()
    layouts = [generate_layout(s) for s in seeds]
    layout_wall, layout_cpu = time.perf_counter() - w0, time.process_time() - c0

    build_wall = build_cpu = frame_wall = frame_cpu = 0.0
    triangles = []
    for layout in layouts:
        rng = np.random.default_rng(layout.seed)
        poses = [sample_start(layout, "A", rng) for _ in range(config.frames)]
        w0, c0 = time.perf_counter(), time.process_time()
        scene = Scene(layout, renderer=config.renderer, supersample=config.supersample)
        build_wall += time.perf_counter() - w0
        build_cpu += time.process_time() - c0
        triangles.append(scene.num_triangles)
        scene.render(poses[0])  # warm-up (first frame sets up buffers)
        w0, c0 = time.perf_counter(), time.process_time()
        for pose in poses:
            scene.render(pose)
        frame_wall += time.perf_counter() - w0
        frame_cpu += time.process_time() - c0
        scene.close()
    frames = config.frames * config.envs
    result = {
        "renderer": config.renderer,
        "supersample": config.supersample,
        "envs": config.envs,
        "frames": frames,
        "layout_seconds": {"wall": layout_wall / config.envs, "cpu": layout_cpu / config.envs},
        "scene_build_seconds": {"wall": build_wall / config.envs, "cpu": build_cpu / config.envs},
        "frames_per_second": {"wall": frames / frame_wall, "cpu": frames / max(frame_cpu, 1e-9)},
        "mean_triangles": float(np.mean(triangles)),
    }
    if config.stats > 0:
        result["layout_statistics"] = layout_statistics(
            [generate_layout(s) for s in range(config.seed, config.seed + config.stats)])
    return result


def main(argv=None) -> int:
    result = run(parse_config(build_parser(), BenchmarkConfig, argv))
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, PROG))
