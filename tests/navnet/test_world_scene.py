"""pybullet scene: images, reproducibility, every furniture kind visible, client lifetime."""

import math
import os

import numpy as np
import pybullet
import pytest

from examples.navnet.world.furniture import MATERIAL_ROLES, furniture_parts
from examples.navnet.world.grid import IMAGE_SHAPE
from examples.navnet.world.layout import FURNITURE, PATTERNS, Layout, PlacedObject, TextureParams, generate_layout
from examples.navnet.world.scene import Scene, egl_available
from examples.navnet.world.textures import grain_tile, texture_tile


@pytest.fixture(scope="module")
def scene():
    with Scene(generate_layout(0)) as sc:
        yield sc


def free_pose(layout, l=0):
    i, j = np.argwhere(~layout.walls)[0]
    return (int(i), int(j), l)


def test_image_shape_and_dtype(scene):
    image = scene.render(free_pose(scene.layout))
    assert image.shape == IMAGE_SHAPE == (60, 80, 3) and image.dtype == np.uint8
    assert image.std() > 5  # not a blank frame


def test_images_reproduce_across_scenes(scene):
    lay = generate_layout(0)
    poses = [tuple(int(v) for v in c) + (l,) for c in np.argwhere(~lay.walls)[::40] for l in (0, 2)]
    with Scene(generate_layout(0)) as other:
        for pose in poses:
            np.testing.assert_array_equal(scene.render(pose), other.render(pose))


def test_images_change_with_pose(scene):
    lay = scene.layout
    free = [tuple(int(v) for v in c) for c in np.argwhere(~lay.walls)[::20]]
    images = {c + (l,): scene.render(c + (l,)).tobytes() for c in free for l in range(4)}
    # Turning in place always changes the view (four different directions) ...
    for c in free:
        assert len({images[c + (l,)] for l in range(4)}) >= 3
    # ... and almost all poses look different (cells facing a wall up close may look alike).
    assert len(set(images.values())) >= 0.9 * len(images)


def test_textures_differ_between_layouts():
    pose = None
    images = []
    for seed in (1, 2):
        lay = generate_layout(seed)
        with Scene(lay) as sc:
            pose = free_pose(lay)
            images.append(sc.render(pose))
    assert np.abs(images[0].astype(int) - images[1].astype(int)).mean() > 5


def room_with(kind):
    walls = np.ones((5, 5), bool)
    walls[1:4, 1:4] = False
    objects = () if kind is None else (PlacedObject(kind, (2, 3), math.pi, (0.8, 0.3, 0.2)),)
    return Layout(0, walls, objects, goal=(1, 1), wall_texture=TextureParams("plain", (0.8, 0.8, 0.8)))


def test_every_furniture_kind_is_visible():
    with Scene(room_with(None)) as sc:
        empty = sc.render((2, 1, 0)).astype(int)
    for kind in FURNITURE:
        with Scene(room_with(kind)) as sc:
            image = sc.render((2, 1, 0)).astype(int)
            behind = sc.render((2, 1, 2)).astype(int)  # looking away from it
        changed = (np.abs(image - empty).sum(-1) > 30).mean()
        assert changed > 0.02, f"{kind} covers only {changed:.3f} of the view"
        assert (np.abs(behind - image).sum(-1) > 30).mean() > 0.02




def test_furniture_parts():
    for kind in FURNITURE:
        parts = furniture_parts(kind, seed=3)
        assert len(parts) >= 3, kind
        for p in parts:
            assert p.shape in ("box", "cylinder", "sphere")
            assert all(abs(c) <= 0.5 for c in p.center[:2]), (kind, p)
            mat = p.material[0] if isinstance(p.material, tuple) and isinstance(p.material[0], str) else p.material
            assert isinstance(mat, tuple) or mat in MATERIAL_ROLES
        assert furniture_parts(kind, seed=3) == parts
    with pytest.raises(ValueError, match="FURNITURE"):
        furniture_parts("spaceship")


def test_texture_tiles():
    for pattern in PATTERNS:
        tile = texture_tile(TextureParams(pattern, (0.9, 0.2, 0.2), (0.1, 0.1, 0.6), 2, 5))
        assert tile.shape == (64, 64, 3) and tile.dtype == np.uint8
        if pattern != "plain":
            assert tile.std() > 10, pattern
        np.testing.assert_array_equal(tile, texture_tile(TextureParams(pattern, (0.9, 0.2, 0.2), (0.1, 0.1, 0.6), 2, 5)))
    assert grain_tile("wood", 1).std() > 3
    with pytest.raises(ValueError, match="wood"):
        grain_tile("marble", 1)


def test_robot_inside_passable_furniture_renders():
    lay = room_with("wardrobe")
    with Scene(lay) as sc:
        image = sc.render((2, 3, 0))
    assert image.shape == IMAGE_SHAPE


def test_client_lifetime():
    sc = Scene(room_with("chair"))
    cid = sc.client_id
    assert pybullet.getConnectionInfo(physicsClientId=cid)["isConnected"] == 1
    with sc:
        pass
    assert sc.client_id is None
    assert pybullet.getConnectionInfo(physicsClientId=cid)["isConnected"] == 0
    with pytest.raises(RuntimeError, match="closed"):
        sc.render((2, 1, 0))
    sc.close()  # idempotent


def test_two_scenes_have_own_clients():
    with Scene(room_with("chair")) as a, Scene(room_with("bed")) as b:
        assert a.client_id != b.client_id
        assert not np.array_equal(a.render((2, 1, 0)), b.render((2, 1, 0)))


def test_supersample_and_image_shape():
    with Scene(room_with("sofa"), supersample=2, image_shape=(30, 40, 3)) as sc:
        image = sc.render((2, 1, 0))
    assert image.shape == (30, 40, 3) and image.dtype == np.uint8


@pytest.mark.parametrize(
    "kwargs, match",
    [({"renderer": "opengl"}, "renderer"), ({"hfov": 5}, "hfov"), ({"supersample": 0}, "supersample"),
     ({"image_shape": (60, 80)}, "image_shape"), ({"eye_height": 3.0}, "eye_height")],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Scene(room_with(None), **kwargs)


def test_bad_pose(scene):
    with pytest.raises(ValueError, match="outside"):
        scene.render((19, 0, 0))
    with pytest.raises(ValueError, match="orientation"):
        scene.render((1, 1, 7))
    with pytest.raises(TypeError, match="Layout"):
        Scene("not a layout")


@pytest.mark.skipif(
    os.environ.get("NAVNET_TEST_EGL") != "1", reason="EGL rendering is opt-in: set NAVNET_TEST_EGL=1 (needs an EGL driver)"
)
def test_egl_renderer():
    if not egl_available():
        pytest.skip("pybullet's EGL plugin cannot be loaded here")
    lay = room_with("chair")
    with Scene(lay, renderer="egl") as sc, Scene(lay) as tiny:
        image, reference = sc.render((2, 1, 0)), tiny.render((2, 1, 0))
    assert image.shape == IMAGE_SHAPE and image.dtype == np.uint8 and image.std() > 5
    # Same scene, another rasteriser: close on average, not pixel-equal.
    assert np.abs(image.astype(int) - reference.astype(int)).mean() < 40


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs /proc to read the resident memory")
def test_building_scenes_does_not_leak_memory():
    # pybullet keeps references to the lists passed to createVisualShape; the scene reuses cached
    # lists, so rebuilding does not grow memory (fresh lists per scene cost ~3 MB each).
    import gc

    def rss_mib():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

    layout = generate_layout(1)
    for _ in range(20):  # the allocator's pools settle during the first scenes
        Scene(layout).close()
    gc.collect()
    before = rss_mib()
    for _ in range(10):
        with Scene(layout) as sc:
            sc.render(free_pose(layout))
    gc.collect()
    assert rss_mib() - before < 8


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs /proc to read the resident memory")
def test_scene_memory_is_flat_over_1000_layouts():
    # Every cycle builds a new layout (random furniture colours, wall texture and yaw): caching
    # their colours or the ceiling per wall height grew memory by about 10 kB per layout.
    import gc
    import sys

    def rss_kib():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1024

    rng = np.random.default_rng(0)
    walls = np.zeros((6, 6), bool)
    walls[0] = walls[-1] = walls[:, 0] = walls[:, -1] = True

    def layout(seed):
        color = lambda: tuple(float(c) for c in rng.random(3))  # noqa: E731
        objects = (PlacedObject("chair", (2, 2), float(rng.random() * 6), color()),
                   PlacedObject("plant", (3, 4), float(rng.random() * 6), color()))
        return Layout(seed=seed, walls=walls, objects=objects, goal=(4, 1), wall_height=(1.5, 1.8)[seed % 2],
                      wall_texture=TextureParams("plain", color(), color(), 2, seed))

    for seed in range(40):  # fills the mesh cache: both heights, every variant of both kinds
        Scene(layout(seed)).close()
    gc.collect()
    blocks, rss = sys.getallocatedblocks(), rss_kib()
    for seed in range(40, 1040):
        Scene(layout(seed)).close()
    gc.collect()
    block_growth, rss_growth = sys.getallocatedblocks() - blocks, rss_kib() - rss
    # Before: about 25 blocks (interned colour tuples and their floats) per layout.
    assert block_growth < 2000, f"{block_growth} more Python memory blocks after 1,000 scenes"
    assert rss_growth < 2048, f"resident memory grew by {rss_growth:.0f} kB over 1,000 scenes"
