"""A pybullet scene of one NavNet layout and its first-person camera.

The scene is visual only: collisions are decided on the grid (``grid.step_pose``), so
no collision shapes are created.

Geometry is instanced from a per-process cache of meshes in local frames: one wall face
per wall height, the floor and ceiling per grid size, and for each furniture kind (in
``NUM_VARIANTS`` variants) one mesh per material. Each scene creates bodies that place
these meshes and colour them. The cache matters: pybullet 3.2 keeps a reference to every
vertex, normal and texture coordinate list passed to ``createVisualShape`` (and about 1 kB
per distinct mesh file it loads), so meshes built afresh per scene would leak about 3 MB per
environment; passing the same cached lists again leaks nothing. So the cache should not grow
with the layouts either: the ceiling mesh is built once per grid size and placed at the wall
height. Wall faces stay one mesh per wall height (their texture repeats along the height, and
a taller face cut off by the ceiling rasterises its seams a pixel differently), which costs
about 1 kB per distinct height: generated layouts have at most 6,001 (``layout.py`` rounds
them to 4 digits). Positions, orientations and colours are not kept by pybullet and are passed
as they are (caching them grew memory by about 10 kB per layout, one entry per random colour).

World frame: one grid cell = 1 m; cell ``(i, j)`` is centred at ``x = j, y = -i``;
``+z`` up; orientation ``l`` looks along yaw ``l * pi / 2`` (0 = east = ``+x``).
"""

from __future__ import annotations

import math
import os
import tempfile
from typing import Optional, Sequence

import numpy as np
import pybullet

from .furniture import MAIN_COLOR_SCALE, Part, furniture_parts
from .grid import HEADINGS, IMAGE_SHAPE, validate_pose
from .layout import Layout
from .textures import grain_tile, texture_tile

__all__ = ["Scene", "RENDERERS", "MAX_SUPERSAMPLE", "NUM_VARIANTS", "egl_available"]

RENDERERS = ("tiny", "egl")
#: Anti-aliasing factor: a frame costs ``supersample**2`` times as much (16: 960 x 1280 pixels rendered).
MAX_SUPERSAMPLE = 16

_FIXED_COLORS = {
    "dark": (0.18, 0.18, 0.2),
    "white": (0.93, 0.93, 0.91),
    "black": (0.08, 0.08, 0.09),
    "metal": (0.72, 0.73, 0.76),
    "glass": (0.62, 0.74, 0.82),
    "screen": (0.1, 0.14, 0.24),
    "sheet": (0.93, 0.91, 0.86),
    "shade": (0.96, 0.9, 0.72),
}
# role -> (colour factor applied to the object's main colour, detail texture)
_ROLE_SCALES = {
    "main": (1.0, None),
    "wood": (1.0, "wood"),
    "wood_light": (1.25, "wood"),
    "wood_dark": (0.68, "wood"),
    "fabric": (1.0, "fabric"),
    "cushion": (1.12, "fabric"),
}


class _Mesh:
    """Triangle soup with normals and texture coordinates for one material (numpy chunks)."""

    def __init__(self) -> None:
        self._verts: list[np.ndarray] = []
        self._normals: list[np.ndarray] = []
        self._uvs: list[np.ndarray] = []
        self._tris: list[np.ndarray] = []
        self._count = 0

    def quad(self, corners: np.ndarray, normal: np.ndarray, uvs: Sequence[Sequence[float]]) -> None:
        """Add a quad; ``corners`` (4, 3) counter-clockwise seen from the side ``normal`` points to."""
        self.triangles(np.asarray(corners, float), np.repeat(np.asarray(normal, float)[None], 4, 0),
                       np.asarray(uvs, float), _QUAD_TRIS)

    def triangles(self, verts: np.ndarray, normals: np.ndarray, uvs: np.ndarray, tris: np.ndarray) -> None:
        self._verts.append(verts)
        self._normals.append(normals)
        self._uvs.append(uvs)
        self._tris.append(np.asarray(tris).reshape(-1, 3) + self._count)
        self._count += len(verts)

    def arrays(self) -> tuple[list, list, list, list]:
        """vertices, normals, uvs, flat indices as Python lists (what pybullet takes)."""
        return (
            np.concatenate(self._verts).tolist(),
            np.concatenate(self._normals).tolist(),
            np.concatenate(self._uvs).tolist(),
            np.concatenate(self._tris).reshape(-1).tolist(),
        )

    @property
    def num_triangles(self) -> int:
        return sum(len(t) for t in self._tris)


_QUAD_TRIS = np.array([[0, 1, 2], [0, 2, 3]])


def _rotation(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _box_template() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Unit box: corner signs (24, 3), normals (24, 3), (u, v) axes per corner (24, 2, 3), triangles (12, 3)."""
    signs, normals, axes, tris = [], [], [], []
    for k in range(3):
        for s in (1.0, -1.0):
            n = np.zeros(3)
            n[k] = s
            u = np.zeros(3)
            u[(k + 1) % 3] = 1.0
            v = np.cross(n, u)  # u x v = n: counter-clockwise seen from outside
            base = len(signs)
            for cu, cv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                signs.append(n + cu * u + cv * v)
                normals.append(n)
                axes.append((np.abs(u), np.abs(v)))
            tris += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    return np.array(signs), np.array(normals), np.array(axes), np.array(tris)


_BOX_SIGNS, _BOX_NORMALS, _BOX_AXES, _BOX_TRIS = _box_template()
# corner position along the face's (u, v) axes in {0, 1}: u grows from corner 0 to 1, v from 1 to 2
_BOX_UV01 = np.tile(np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float), (6, 1))


def _add_part(mesh: _Mesh, part: Part, origin: np.ndarray, rot: np.ndarray, uv_scale: float = 0.35) -> None:
    """Append a primitive (in the object's frame) to a world-frame mesh."""
    center = np.asarray(part.center, dtype=float)
    if part.shape == "box":
        half = np.asarray(part.size, dtype=float)
        local = center + _BOX_SIGNS * half
        extent = 2 * (_BOX_AXES @ half) / uv_scale  # (24, 2) face size along u, v in texture repeats
        mesh.triangles(local @ rot.T + origin, _BOX_NORMALS @ rot.T, _BOX_UV01 * extent, _BOX_TRIS)
        return
    if part.shape == "cylinder":
        radius, half_len = float(part.size[0]), float(part.size[1])
        segments = 14 if radius > 0.06 else 8
        ang = np.linspace(0, 2 * np.pi, segments + 1)[:-1]
        ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (S, 2)
        # local frame of the cylinder: axis a, ring axes (p, q) with p x q = a
        axis = {"x": 0, "y": 1, "z": 2}[part.axis]
        a = np.eye(3)[axis]
        p, q = np.eye(3)[(axis + 1) % 3], np.eye(3)[(axis + 2) % 3]
        radial = ring[:, :1] * p + ring[:, 1:] * q  # (S, 3)
        bottom = center - a * half_len + radius * radial
        top = center + a * half_len + radius * radial
        verts = np.concatenate([bottom, top]) @ rot.T + origin
        normals = np.concatenate([radial, radial]) @ rot.T
        u = np.concatenate([ang, ang]) * radius / uv_scale
        v = np.concatenate([np.zeros(segments), np.full(segments, 2 * half_len / uv_scale)])
        idx = np.arange(segments)
        nxt = (idx + 1) % segments
        tris = np.concatenate([np.stack([idx, nxt, nxt + segments], 1), np.stack([idx, nxt + segments, idx + segments], 1)])
        mesh.triangles(verts, normals, np.stack([u, v], 1), tris)
        for sign, ring_pts in ((1.0, top), (-1.0, bottom)):
            cap_c = center + sign * a * half_len
            cverts = np.concatenate([cap_c[None], ring_pts]) @ rot.T + origin
            cn = np.repeat((rot @ (sign * a))[None], segments + 1, 0)
            cuv = np.concatenate([[[0.5, 0.5]], 0.5 + 0.5 * ring])
            fan = np.stack([np.zeros(segments, int), idx + 1, nxt + 1], 1)
            if sign < 0:
                fan = fan[:, [0, 2, 1]]
            mesh.triangles(cverts, cn, cuv, fan)
        return
    if part.shape == "sphere":
        radius = float(part.size[0])
        lat, lon = 6, 10
        th = np.linspace(0, np.pi, lat + 1)
        ph = np.linspace(0, 2 * np.pi, lon + 1)
        tt, pp = np.meshgrid(th, ph, indexing="ij")
        dirs = np.stack([np.sin(tt) * np.cos(pp), np.sin(tt) * np.sin(pp), np.cos(tt)], -1).reshape(-1, 3)
        verts = (center + radius * dirs) @ rot.T + origin
        uv = np.stack([pp.reshape(-1) / np.pi, tt.reshape(-1) / np.pi], 1)
        tris = []
        for r in range(lat):
            for c in range(lon):
                k0, k1 = r * (lon + 1) + c, (r + 1) * (lon + 1) + c
                tris += [[k0, k1, k1 + 1], [k0, k1 + 1, k0 + 1]]
        mesh.triangles(verts, dirs @ rot.T, uv, np.array(tris))
        return
    raise ValueError(f"part shape must be 'box', 'cylinder' or 'sphere', got {part.shape!r}")


def _resolve(material, main: tuple[float, float, float]) -> tuple[tuple[float, float, float], Optional[str]]:
    """Material -> (RGB, detail texture name or None)."""
    factor = 1.0
    if isinstance(material, tuple) and len(material) == 2 and isinstance(material[0], str):
        material, factor = material
    if isinstance(material, str):
        if material in _FIXED_COLORS:
            rgb, tex = np.array(_FIXED_COLORS[material]), ("fabric" if material == "sheet" else None)
        elif material in _ROLE_SCALES:
            scale, tex = _ROLE_SCALES[material]
            rgb = np.asarray(main) * scale
        else:
            raise ValueError(f"unknown material role {material!r}")
    else:
        rgb, tex = np.asarray(material, dtype=float), None
    rgb = np.clip(rgb * factor, 0.0, 1.0)
    return tuple(round(float(c), 3) for c in rgb), tex


def _write_obj(path: str, vertices: list, normals: list, uvs: list, indices: list) -> None:
    """Write a triangle mesh as a Wavefront OBJ file (1-based, shared v/vt/vn indices)."""
    lines = [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in vertices]
    lines += [f"vt {u:.5f} {v:.5f}" for u, v in uvs]
    lines += [f"vn {x:.5f} {y:.5f} {z:.5f}" for x, y, z in normals]
    for t in range(0, len(indices), 3):
        a, b, c = (indices[t + q] + 1 for q in range(3))
        lines.append(f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def _egl_plugin_path() -> Optional[str]:
    import importlib.util

    spec = importlib.util.find_spec("eglRenderer")
    return None if spec is None else spec.origin


def egl_available() -> bool:
    """Whether pybullet's EGL renderer plugin can be loaded here (needs an EGL driver; a GPU for speed)."""
    try:
        path = _egl_plugin_path()
        if path is None:
            return False
        cid = pybullet.connect(pybullet.DIRECT)
        try:
            return pybullet.loadPlugin(path, "_eglRendererPlugin", physicsClientId=cid) >= 0
        finally:
            pybullet.disconnect(physicsClientId=cid)
    except Exception:  # noqa: BLE001 - any failure means "not available"
        return False


#: Random per-object variation (books, leaves, vases) comes in this many fixed variants.
NUM_VARIANTS = 4

_MESH_CACHE: dict[tuple, tuple[list, list, list, list, int]] = {}
_OBJ_DIR: Optional[str] = None


def _floats(values) -> tuple:
    """A position, quaternion or colour as a tuple of floats rounded to 5 digits."""
    return tuple(round(float(v), 5) for v in values)


def _cached_mesh(key: tuple, build) -> tuple[list, list, list, list, int]:
    """``(vertices, normals, uvs, indices, triangles)`` lists for ``key``, built once per process."""
    if key not in _MESH_CACHE:
        mesh = _Mesh()
        build(mesh)
        vertices, normals, uvs, indices = mesh.arrays()
        _MESH_CACHE[key] = (vertices, normals, uvs, indices, mesh.num_triangles)
    return _MESH_CACHE[key]


def _obj_file(key: tuple, data) -> str:
    """The cached mesh as an OBJ file in a per-process directory (for the EGL plugin)."""
    global _OBJ_DIR
    if _OBJ_DIR is None:
        import atexit
        import shutil

        _OBJ_DIR = tempfile.mkdtemp(prefix="navnet_obj_")
        atexit.register(shutil.rmtree, _OBJ_DIR, True)
    name = "_".join(str(k) for k in key).replace("/", "-").replace(" ", "")
    path = os.path.join(_OBJ_DIR, f"{abs(hash(name))}.obj")
    if not os.path.exists(path):
        vertices, normals, uvs, indices, _ = data
        _write_obj(path, vertices, normals, uvs, indices)
    return path


def _wall_face(height: float):
    def build(mesh: _Mesh) -> None:
        # facing +x, centred on y = 0: u = +y, v = +z, u x v = +x
        corners = np.array([[0, -0.5, 0], [0, 0.5, 0], [0, 0.5, height], [0, -0.5, height]], dtype=float)
        mesh.quad(corners, np.array([1.0, 0, 0]), [(0, 0), (1, 0), (1, height), (0, height)])

    return build


def _floor(m: int, n: int, z: float, up: bool):
    def build(mesh: _Mesh) -> None:
        x0, x1, y0, y1 = -0.5, n - 0.5, -(m - 0.5), 0.5
        quad = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], dtype=float)
        uv = [(0, 0), (n, 0), (n, m), (0, m)]
        if up:
            mesh.quad(quad, np.array([0, 0, 1.0]), uv)
        else:
            mesh.quad(quad[::-1], np.array([0, 0, -1.0]), uv[::-1])

    return build


def _furniture_material(kind: str, variant: int, material):
    def build(mesh: _Mesh) -> None:
        for part in furniture_parts(kind, seed=variant):
            if part.material == material:
                _add_part(mesh, part, np.zeros(3), np.eye(3))

    return build


class Scene:
    """The 3-D scene of a layout in its own pybullet DIRECT client.

    Args:
        layout: the environment to build.
        hfov: horizontal field of view in degrees.
        eye_height: camera height in metres (walls are ``layout.wall_height`` tall).
        pitch: camera pitch in degrees (negative looks down).
        image_shape: ``(H, W, 3)`` of rendered images.
        supersample: render at ``supersample`` times the resolution and average down
            (anti-aliasing at ``supersample**2`` times the cost).
        renderer: ``"tiny"`` (pybullet's CPU TinyRenderer, everywhere; the default) or
            ``"egl"`` (OpenGL through pybullet's EGL plugin; fast only with a GPU driver).
            EGL images are close to, not pixel-equal with, TinyRenderer images (texture
            filtering, rasterisation), so keep one renderer per dataset.

    Use as a context manager (or call ``close()``) to free the pybullet client.

    Example:
        >>> from examples.navnet.world.layout import generate_layout
        >>> with Scene(generate_layout(0)) as scene:
        ...     image = scene.render((1, 1, 0))
        >>> image.shape, image.dtype.name
        ((60, 80, 3), 'uint8')
    """

    def __init__(
        self,
        layout: Layout,
        *,
        hfov: float = 70.0,
        eye_height: float = 0.95,
        pitch: float = -15.0,
        image_shape: tuple[int, int, int] = IMAGE_SHAPE,
        supersample: int = 1,
        renderer: str = "tiny",
    ) -> None:
        if not isinstance(layout, Layout):
            raise TypeError(f"layout must be a Layout, got {type(layout).__name__}")
        if renderer not in RENDERERS:
            raise ValueError(f"renderer must be one of {RENDERERS}, got {renderer!r}")
        if not 10.0 <= float(hfov) <= 150.0:
            raise ValueError(f"hfov must be in [10, 150] degrees, got {hfov}")
        if len(image_shape) != 3 or image_shape[2] != 3 or min(image_shape[:2]) < 1:
            raise ValueError(f"image_shape must be (H, W, 3), got {image_shape!r}")
        if isinstance(supersample, bool) or not isinstance(supersample, int) or not 1 <= supersample <= MAX_SUPERSAMPLE:
            raise ValueError(f"supersample must be an int in [1, {MAX_SUPERSAMPLE}], got {supersample!r}")
        if not 0.0 < float(eye_height) < float(layout.wall_height):
            raise ValueError(f"eye_height must be in (0, wall_height={layout.wall_height}), got {eye_height}")
        self.layout = layout
        self.image_shape = tuple(int(v) for v in image_shape)
        self.supersample = supersample
        self.eye_height = float(eye_height)
        self.renderer = renderer
        self._pitch = math.radians(float(pitch))
        height, width = self.image_shape[:2]
        vfov = math.degrees(2 * math.atan(math.tan(math.radians(hfov) / 2) * height / width))
        self.hfov, self.vfov = float(hfov), vfov
        self._projection = pybullet.computeProjectionMatrixFOV(vfov, width / height, 0.03, 40.0)
        self._client = pybullet.connect(pybullet.DIRECT)
        try:
            self._renderer_flag = pybullet.ER_TINY_RENDERER
            if renderer == "egl":
                self._load_egl()
            self._build()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------ building
    def _load_egl(self) -> None:
        path = _egl_plugin_path()
        plugin = -1
        if path is not None:
            plugin = pybullet.loadPlugin(path, "_eglRendererPlugin", physicsClientId=self._client)
        if plugin < 0:
            raise RuntimeError("renderer='egl' needs pybullet's eglRenderer plugin and an EGL driver (GPU); use 'tiny'")
        self._renderer_flag = pybullet.ER_BULLET_HARDWARE_OPENGL

    def _shape(self, key: tuple, build) -> int:
        """Visual shape of a cached mesh in this client (created once per scene)."""
        if key not in self._shapes:
            data = _cached_mesh(key, build)
            vertices, normals, uvs, indices, _ = data
            if self.renderer == "egl":  # the EGL plugin converts only meshes loaded from files
                shape = pybullet.createVisualShape(
                    pybullet.GEOM_MESH, fileName=_obj_file(key, data), physicsClientId=self._client
                )
            else:
                shape = pybullet.createVisualShape(
                    pybullet.GEOM_MESH, vertices=vertices, indices=indices, uvs=uvs, normals=normals,
                    physicsClientId=self._client,
                )
            self._shapes[key] = shape
            self._triangles[key] = data[4]
        return self._shapes[key]

    def _place(self, key: tuple, build, positions: list, yaw: float, rgb, texture: Optional[int]) -> None:
        shape = self._shape(key, build)
        orientation = _floats(pybullet.getQuaternionFromEuler((0.0, 0.0, yaw)))
        positions = [_floats(p) for p in positions]
        if len(positions) == 1:
            bodies = [pybullet.createMultiBody(baseVisualShapeIndex=shape, basePosition=positions[0],
                                               baseOrientation=orientation, physicsClientId=self._client)]
        else:
            bodies = list(pybullet.createMultiBody(baseVisualShapeIndex=shape, basePosition=positions[0],
                                                   baseOrientation=orientation, batchPositions=positions,
                                                   physicsClientId=self._client))
        color = _floats((*rgb, 1.0))
        for body in bodies:
            if texture is None:
                pybullet.changeVisualShape(body, -1, rgbaColor=color, physicsClientId=self._client)
            else:
                pybullet.changeVisualShape(body, -1, rgbaColor=color, textureUniqueId=texture,
                                           physicsClientId=self._client)
        self.body_ids += bodies
        self.num_triangles += self._triangles[key] * len(bodies)

    def _build(self) -> None:
        layout = self.layout
        cid = self._client
        self._shapes: dict[tuple, int] = {}
        self._triangles: dict[tuple, int] = {}
        self.body_ids: list[int] = []
        self.num_triangles = 0
        m, n = layout.shape
        walls, h = layout.walls, float(layout.wall_height)

        with tempfile.TemporaryDirectory(prefix="navnet_tex_") as tmp:
            from PIL import Image

            tiles = {
                "wall": texture_tile(layout.wall_texture),
                "floor": texture_tile(layout.floor_texture),
                "wood": grain_tile("wood", layout.floor_texture.seed + 1),
                "fabric": grain_tile("fabric", layout.wall_texture.seed + 2),
            }
            textures = {}
            for name, tile in tiles.items():
                path = os.path.join(tmp, f"{name}.png")
                Image.fromarray(tile).save(path)
                textures[name] = pybullet.loadTexture(path, physicsClientId=cid)

        # wall faces between a wall cell and a free neighbour, grouped by facing direction
        faces: dict[int, list] = {}
        for i, j in np.argwhere(walls):
            for di, dj in HEADINGS:
                ni, nj = i + di, j + dj
                if 0 <= ni < m and 0 <= nj < n and not walls[ni, nj]:
                    faces.setdefault((di, dj), []).append((j + 0.5 * dj, -i - 0.5 * di, 0.0))
        white = (1.0, 1.0, 1.0)
        for (di, dj), positions in faces.items():
            yaw = math.atan2(-di, dj)
            self._place(("wall", h), _wall_face(h), positions, yaw, white, textures["wall"])
        self._place(("floor", m, n), _floor(m, n, 0.0, True), [(0.0, 0.0, 0.0)], 0.0, white, textures["floor"])
        ceil_rgb = tuple(round(0.85 + 0.1 * c, 3) for c in layout.wall_texture.color_a)
        self._place(("ceiling", m, n), _floor(m, n, 0.0, False), [(0.0, 0.0, h)], 0.0, ceil_rgb, None)

        for k, obj in enumerate(layout.objects):
            main = tuple(float(c) * MAIN_COLOR_SCALE.get(obj.kind, 1.0) for c in obj.color)
            variant = (layout.seed + 7 * k) % NUM_VARIANTS
            position = [(float(obj.cell[1]), float(-obj.cell[0]), 0.0)]
            materials = []
            for part in furniture_parts(obj.kind, seed=variant):
                if part.material not in materials:
                    materials.append(part.material)
            for material in materials:
                rgb, tex = _resolve(material, main)
                key = ("part", obj.kind, variant, material)
                build = _furniture_material(obj.kind, variant, material)
                self._place(key, build, position, obj.yaw, rgb, None if tex is None else textures[tex])

    # ------------------------------------------------------------ rendering
    def view_matrix(self, pose: Sequence[int]) -> tuple:
        """pybullet view matrix of the camera at a pose (cell centre, looking along ``l``)."""
        i, j, l = validate_pose(pose, self.layout.shape)
        yaw = l * math.pi / 2
        eye = [float(j), float(-i), self.eye_height]
        d = [math.cos(yaw) * math.cos(self._pitch), math.sin(yaw) * math.cos(self._pitch), math.sin(self._pitch)]
        target = [eye[0] + d[0], eye[1] + d[1], eye[2] + d[2]]
        return pybullet.computeViewMatrix(eye, target, [0.0, 0.0, 1.0], physicsClientId=self._client)

    def render(self, pose: Sequence[int]) -> np.ndarray:
        """First-person camera image at a pose.

        Args:
            pose: ``(i, j, l)`` inside the grid.

        Returns:
            ``(H, W, 3)`` uint8 RGB, ``(60, 80, 3)`` by default.

        Raises:
            ValueError: on a bad pose. RuntimeError: after ``close()``.
        """
        if self._client is None:
            raise RuntimeError("the scene is closed")
        height, width = self.image_shape[:2]
        s = self.supersample
        _, _, rgba, _, _ = pybullet.getCameraImage(
            width * s,
            height * s,
            self.view_matrix(pose),
            self._projection,
            lightDirection=[0.45, 0.3, 1.0],
            lightColor=[1.0, 1.0, 1.0],
            lightAmbientCoeff=0.6,
            lightDiffuseCoeff=0.5,
            lightSpecularCoeff=0.05,
            shadow=0,
            renderer=self._renderer_flag,
            flags=pybullet.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self._client,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(height * s, width * s, 4)[..., :3]
        if s > 1:
            rgb = rgb.reshape(height, s, width, s, 3).mean(axis=(1, 3)).round().astype(np.uint8)
        return np.ascontiguousarray(rgb)

    # ------------------------------------------------------------ lifetime
    @property
    def client_id(self) -> Optional[int]:
        """The pybullet client id, None once closed."""
        return self._client

    def close(self) -> None:
        """Disconnect the pybullet client (idempotent)."""
        client, self._client = getattr(self, "_client", None), None
        if client is not None:
            try:
                pybullet.disconnect(physicsClientId=client)
            except pybullet.error:  # already gone
                pass

    def __enter__(self) -> "Scene":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()
