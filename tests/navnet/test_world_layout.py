"""Random NavNet layouts: reproducibility, connectivity, furniture, goals, textures, validation."""

import hashlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from examples.navnet.world.grid import all_pairs_distances, is_connected
from examples.navnet.world.layout import FURNITURE, PATTERNS, Layout, PlacedObject, TextureParams, generate_layout


def fingerprint(layout: Layout) -> str:
    h = hashlib.sha256()
    h.update(layout.walls.tobytes())
    h.update(repr((layout.objects, layout.goal, layout.wall_texture, layout.floor_texture, layout.wall_height)).encode())
    return h.hexdigest()[:16]


def test_same_seed_same_layout_on_any_machine():
    # Literals recorded with: python -c "from tests.navnet.test_world_layout import *; print(fingerprint(generate_layout(0)))"
    # (numpy's PCG64 stream is platform independent, so these hold on every machine).
    assert fingerprint(generate_layout(0)) == "e76206658a2ba904"
    assert fingerprint(generate_layout(1)) == "e804f3ce8be650a4"
    assert fingerprint(generate_layout(12345)) == "68f959e1e1ce7399"


def test_pure_function_of_the_seed():
    a = generate_layout(42)
    np.random.seed(0)  # the global numpy state must not matter
    np.random.random(100)
    b = generate_layout(42)
    assert a == b and a is not b
    assert generate_layout(43) != a
    with pytest.raises(ValueError):
        a.walls[0, 0] = False  # read-only


@settings(max_examples=25)
@given(seed=st.integers(0, 2**31 - 1))
def test_layout_invariants(seed):
    lay = generate_layout(seed)
    walls = lay.walls
    assert walls.shape == (19, 19) and walls.dtype == bool
    assert walls[0].all() and walls[-1].all() and walls[:, 0].all() and walls[:, -1].all()
    assert is_connected(walls)
    occupied = walls | lay.object_mask
    assert is_connected(occupied), "furniture must never cut the free space in two"
    cells = [o.cell for o in lay.objects]
    assert len(set(cells)) == len(cells) >= 10
    assert all(not walls[c] for c in cells) and lay.goal not in cells and not walls[lay.goal]
    assert all(o.kind in FURNITURE for o in lay.objects)
    assert all(abs(o.yaw / (np.pi / 2) - round(o.yaw / (np.pi / 2))) < 1e-9 for o in lay.objects)
    # The goal is among the farthest quarter of cells (by total shortest-path distance).
    free_cells, dist = all_pairs_distances(occupied)
    total = dist.sum(axis=1)
    k = int(np.flatnonzero((free_cells == lay.goal).all(axis=1))[0])
    assert total[k] >= np.quantile(total, 0.75)
    assert 150 <= (~walls).sum() <= 300
    assert lay.wall_texture.pattern in PATTERNS and lay.floor_texture.pattern in PATTERNS


def test_layouts_vary():
    lays = [generate_layout(s) for s in range(40)]
    kinds = {o.kind for lay in lays for o in lay.objects}
    assert kinds == set(FURNITURE) and len(FURNITURE) == 23
    assert len({lay.wall_texture.pattern for lay in lays}) >= 4
    assert len({lay.floor_texture.pattern for lay in lays}) >= 4
    assert len({lay.wall_texture.color_a for lay in lays}) == 40
    assert len({int(lay.walls.sum()) for lay in lays}) >= 10
    assert len({lay.goal for lay in lays}) >= 20
    # Room division leaves several rooms: many wall cells inside the border.
    assert all(lay.walls[1:-1, 1:-1].sum() >= 15 for lay in lays)


def test_goals_are_farther_than_uniform_cells():
    far, uniform = [], []
    for seed in range(30):
        lay = generate_layout(seed)
        cells, dist = all_pairs_distances(lay.walls | lay.object_mask)
        k = int(np.flatnonzero((cells == lay.goal).all(axis=1))[0])
        far.append(dist[k].mean())
        uniform.append(dist.mean())
    assert np.mean(far) > 1.1 * np.mean(uniform)


def room(m=5, n=5):
    walls = np.ones((m, n), bool)
    walls[1:-1, 1:-1] = False
    return walls


def test_layout_validation():
    with pytest.raises(ValueError, match="walls must be a 2-D"):
        Layout(0, np.zeros(5, bool))
    with pytest.raises(ValueError, match="object cell"):
        Layout(0, room(), (PlacedObject("chair", (0, 0)),), goal=(1, 1))
    with pytest.raises(ValueError, match="distinct"):
        Layout(0, room(), (PlacedObject("chair", (2, 2)), PlacedObject("bed", (2, 2))), goal=(1, 1))
    with pytest.raises(ValueError, match="goal"):
        Layout(0, room(), (PlacedObject("chair", (2, 2)),), goal=(2, 2))
    with pytest.raises(ValueError, match="goal"):
        Layout(0, room(), goal=(0, 0))
    with pytest.raises(ValueError, match="FURNITURE"):
        PlacedObject("spaceship", (1, 1))
    with pytest.raises(ValueError, match="pattern"):
        TextureParams("zebra")
    with pytest.raises(TypeError, match="PlacedObject"):
        Layout(0, room(), ("chair",), goal=(1, 1))


@pytest.mark.parametrize("seed", [-1, 1.5, "3", True])
def test_bad_seed(seed):
    with pytest.raises(ValueError, match="seed"):
        generate_layout(seed)


def test_other_sizes():
    lay = generate_layout(3, size=11)
    assert lay.shape == (11, 11) and is_connected(lay.walls | lay.object_mask)
    with pytest.raises(ValueError, match="size"):
        generate_layout(3, size=10)


def test_pickle_round_trip():
    import pickle

    lay = generate_layout(8)
    back = pickle.loads(pickle.dumps(lay))
    assert back == lay and not back.walls.flags.writeable
