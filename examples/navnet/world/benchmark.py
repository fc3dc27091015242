"""Time the NavNet world on one core: layouts, scene construction, camera frames.

Usage::

    python -m examples.navnet.world.benchmark [--envs 10] [--frames 200] [--renderer tiny|egl]
        [--supersample 1] [--stats 200]

Prints one JSON object. Wall-clock and process (CPU) times are both reported: on a
shared machine the CPU time per frame is the steadier number.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from examples.common.cli import int_in, run_cli, seed_value

from .grid import bfs_distances
from .layout import generate_layout
from .scene import MAX_SUPERSAMPLE, RENDERERS, Scene
from .tasks import collision_grid, sample_start

PROG = "python -m examples.navnet.world.benchmark"
#: Layouts built (or drawn for the statistics) and frames rendered per scene: bounds of a timing run.
MAX_LAYOUTS = 100_000
MAX_FRAMES = 100_000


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
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n")[0])
    parser.add_argument("--envs", type=int_in(1, MAX_LAYOUTS), default=10,
                        help="layouts / scenes to build (default 10)")
    parser.add_argument("--frames", type=int_in(1, MAX_FRAMES), default=200,
                        help="frames rendered per scene (default 200)")
    parser.add_argument("--renderer", default="tiny", choices=RENDERERS)
    parser.add_argument("--supersample", type=int_in(1, MAX_SUPERSAMPLE), default=1)
    parser.add_argument("--seed", type=seed_value, default=0, help="first layout seed")
    parser.add_argument("--stats", type=int_in(0, MAX_LAYOUTS), default=0, metavar="N",
                        help="also report layout statistics over N layouts (start-goal path lengths)")
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)

    seeds = range(args.seed, args.seed + args.envs)
    w0, c0 = time.perf_counter(), time.process_time()
    layouts = [generate_layout(s) for s in seeds]
    layout_wall, layout_cpu = time.perf_counter() - w0, time.process_time() - c0

    build_wall = build_cpu = frame_wall = frame_cpu = 0.0
    triangles = []
    for layout in layouts:
        rng = np.random.default_rng(layout.seed)
        poses = [sample_start(layout, "A", rng) for _ in range(args.frames)]
        w0, c0 = time.perf_counter(), time.process_time()
        scene = Scene(layout, renderer=args.renderer, supersample=args.supersample)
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
    frames = args.frames * args.envs
    result = {
        "renderer": args.renderer,
        "supersample": args.supersample,
        "envs": args.envs,
        "frames": frames,
        "layout_seconds": {"wall": layout_wall / args.envs, "cpu": layout_cpu / args.envs},
        "scene_build_seconds": {"wall": build_wall / args.envs, "cpu": build_cpu / args.envs},
        "frames_per_second": {"wall": frames / frame_wall, "cpu": frames / max(frame_cpu, 1e-9)},
        "mean_triangles": float(np.mean(triangles)),
    }
    if args.stats > 0:
        result["layout_statistics"] = layout_statistics([generate_layout(s) for s in range(args.seed, args.seed + args.stats)])
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, PROG))
