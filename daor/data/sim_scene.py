"""The simulator's scene: meshes, objects, the gripper, clutter, lights, and the renderer.

Everything random about a track is decided beforehand and stored in a `TrackScene`; a
`Renderer` turns an (`ObjectSpec`, `TrackScene`) pair into pixels with pybullet's CPU
tiny renderer, which gives the same pixels for the same inputs on any machine and process.

Units: every mesh is centred and scaled to a bounding-sphere radius of 1. The camera looks
along +y at the object; the wrist axis is tilted from vertical towards the arm's side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

PALETTE: dict[str, tuple[float, float, float]] = {
    "red": (0.85, 0.18, 0.16),
    "green": (0.22, 0.68, 0.28),
    "blue": (0.20, 0.36, 0.88),
    "yellow": (0.92, 0.80, 0.18),
}
"""The shared body colours: colour alone never names an object."""

MARK_COLOURS: dict[str, tuple[float, float, float]] = {**PALETTE, "white": (0.95, 0.95, 0.92)}
"""The colours a mark can take: the palette's other colours, then white."""

# Meshes from pybullet_data (zlib licence): name -> (path, base rotation as XYZ Euler degrees
# that stands the mesh upright with its front towards +x in the object frame).
NAMED_MESHES: dict[str, tuple[str, tuple[float, float, float]]] = {
    "duck": ("duck.obj", (90.0, 0.0, 0.0)),
    "teddy": ("teddy2_VHACD_CHs.obj", (90.0, 0.0, 90.0)),
    "mug": ("objects/mug.obj", (90.0, 0.0, 0.0)),
    "bunny": ("bunny.obj", (90.0, 0.0, 0.0)),
    "torus": ("torus/torus_textured.obj", (0.0, 0.0, 0.0)),
    "lego": ("lego/lego.obj", (0.0, 0.0, 0.0)),
    "box": ("toys/concave_box.obj", (0.0, 0.0, 0.0)),
    "cylinder": ("toys/cylinder.obj", (0.0, 0.0, 0.0)),
    "prism": ("toys/prism.obj", (0.0, 0.0, 0.0)),
    "sorter": ("toys/shape_sorter.obj", (0.0, 0.0, 0.0)),
}
NUM_BLOBS = 1000  # random_urdfs/000..999: procedurally generated blobs

_SIDE = math.radians(90.0)
MARK_SPOTS: dict[str, tuple[float, float, float]] = {
    "front": (1.0, 0.0, 0.0),
    "left": (math.cos(_SIDE), math.sin(_SIDE), 0.0),
    "right": (math.cos(_SIDE), -math.sin(_SIDE), 0.0),
}
"""Where a family member's mark sits: a direction in the object frame (the front is +x).

The spots are 90 degrees apart around the wrist axis, so the camera sees each over a
different part of the 180-degree sweep: a single view shows at most one or two of them, and
only a sequence of views shows them all (docs/simulator.md)."""

MARK_RADIUS = 0.4
TV_TILES = (6, 4)  # columns, rows of the screen behind the object
TV_CENTRE = (0.0, 5.5, 0.4)
TV_SIZE = (6.4, 4.6)  # width, height in world units

GRIPPER_RGBA = (0.30, 0.30, 0.33, 1.0)
OCCLUDER_RADIUS = 0.45  # world units; nearer the camera it covers more of the object
OCCLUDER_DEPTH = (-2.3, -1.3)  # y range of the occluder, between the camera and the object
OCCLUDER_SPREAD = 0.55  # its centre's x and z offset from the line of sight, at most
OCCLUDER_HIDDEN = (0.0, 0.0, -100.0)  # where it waits while a frame has none
REBUILD_RESET = 500  # scenes after which `Renderer.rebuild` starts from an empty world


@dataclass(frozen=True)
class Mark:
    """A small flat disc on the object's surface, the only difference inside a family."""

    colour: str
    spot: str


@dataclass(frozen=True)
class ObjectSpec:
    """One class: a mesh, a palette colour, and maybe a mark."""

    name: str
    mesh: str
    colour: str
    mark: Mark | None = None


@dataclass(frozen=True)
class Clutter:
    """One background item: shape ('box' | 'sphere' | 'cylinder'), size, colour, motion."""

    shape: str
    size: tuple[float, float, float]
    rgb: tuple[float, float, float]
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]  # world units per frame: the background drifts


@dataclass(frozen=True)
class TrackScene:
    """Every random choice of one track, decided before rendering."""

    arm: str
    grasp: tuple[float, float, float, float]  # quaternion: the object's pose in the gripper
    start_angle: float  # joint angle of the first frame, radians
    sweep: float  # radians covered by the track
    frames: int
    camera_offset: tuple[float, float, float]
    light_direction: tuple[float, float, float]
    light_rgb: tuple[float, float, float]
    light_coeffs: tuple[float, float, float]  # ambient, diffuse, specular
    wall_rgb: tuple[float, float, float]
    clutter: tuple[Clutter, ...] = field(default_factory=tuple)
    tv_seed: int | None = None  # a screen playing "video" behind the object (None: no screen)
    tv_shot_frames: float = 6.0  # mean frames between cuts of the video
    wobble_deg: float = 0.0  # the object shifts in the grasp by up to this much each frame
    wobble_seed: int = 0
    occlusion: float = 0.0  # chance that a frame has something in front of the object
    occlusion_frames: float = 1.0  # mean frames an occluder (or its absence) lasts

    def angles(self) -> np.ndarray:
        """The joint angle of every frame (float32, strictly increasing)."""
        return (self.start_angle + np.linspace(0.0, self.sweep, self.frames)).astype(np.float32)

    def wobble(self) -> list[tuple[float, ...]]:
        """Per frame, the small turn (quaternion) by which the held object has shifted in the
        grasp: a soft toy in a two-finger grip is never quite still. Fixed by `wobble_seed`."""
        rng = np.random.default_rng(self.wobble_seed)
        angles = rng.uniform(-self.wobble_deg, self.wobble_deg, (self.frames, 3))
        return [grasp_quaternion(*(float(x) for x in a)) for a in angles]

    def occluders(self) -> np.ndarray:
        """(frames, 5): per frame, whether something passes in front of the object (0 or 1),
        its centre (x, y, z) and its grey level.

        Drawn afresh for every frame, so a frame's occlusion says nothing of its neighbours':
        it stands for the per-frame nuisances of a real recording (a hand, motion blur, a
        reflection) that make one view unreliable where the next is not. Its generator is
        seeded from `wobble_seed`, so adding it moved no other random choice.
        """
        rng = np.random.default_rng([self.wobble_seed, 1])
        present = rng.random(self.frames) < self.occlusion
        x, z = rng.uniform(-OCCLUDER_SPREAD, OCCLUDER_SPREAD, (2, self.frames))
        y = rng.uniform(*OCCLUDER_DEPTH, self.frames)
        shade = rng.uniform(0.25, 0.75, self.frames)
        drawn = np.stack([present, x, y, z, shade], axis=1).astype(np.float64)
        if self.occlusion_frames <= 1.0:
            return drawn
        # a fresh draw starts with chance 1 / occlusion_frames; until then the last one holds
        fresh = rng.random(self.frames) < 1.0 / self.occlusion_frames
        fresh[0] = True
        return drawn[np.maximum.accumulate(np.where(fresh, np.arange(self.frames), 0))]

    def tv_colours(self) -> np.ndarray:
        """(frames, tiles, 3) colours of the screen's tiles: a "video" of random shots.

        Each shot gives every tile a random colour; within a shot the colours drift a
        little from frame to frame, and a cut (on average every `tv_shot_frames` frames)
        starts a new shot, as GERMS's TV did behind the robot. Deterministic in `tv_seed`.
        """
        tiles = TV_TILES[0] * TV_TILES[1]
        rng = np.random.default_rng(self.tv_seed)
        cut = rng.random(self.frames) < 1.0 / max(self.tv_shot_frames, 1.0)
        cut[0] = True
        shot = np.cumsum(cut) - 1
        shots = int(shot[-1]) + 1
        colour = rng.uniform(0.05, 0.95, (shots, tiles, 3))
        grey = rng.uniform(0.2, 0.7, (shots, tiles, 1))
        base = (0.5 * colour + 0.5 * grey)[shot]  # a screen's colours are muted
        drift = np.cumsum(rng.normal(0.0, 0.03, (self.frames, tiles, 3)), axis=0)
        return np.clip(base + drift - drift[np.flatnonzero(cut)[shot]], 0.0, 1.0)


@dataclass(frozen=True)
class Camera:
    """Fixed camera and gripper geometry shared by all tracks."""

    image_size: int = 64
    distance: float = 4.6
    fov_deg: float = 42.0
    target_z: float = 0.35
    arm_tilt_deg: float = 25.0  # wrist axis from vertical, towards the arm's side
    mark_facing_deg: float = 90.0  # relative angle at which an unrotated grasp faces the front
    shadows: bool = False


# ---------------------------------------------------------------- meshes


def mesh_names() -> list[str]:
    """All mesh names: the named meshes first, then the blobs."""
    return list(NAMED_MESHES) + [f"blob{i:03d}" for i in range(NUM_BLOBS)]


def _mesh_file(name: str) -> tuple[Path, tuple[float, float, float]]:
    import pybullet_data

    root = Path(pybullet_data.getDataPath())
    if name in NAMED_MESHES:
        rel, euler = NAMED_MESHES[name]
        return root / rel, euler
    if name.startswith("blob") and name[4:].isdigit() and int(name[4:]) < NUM_BLOBS:
        i = int(name[4:])
        return root / "random_urdfs" / f"{i:03d}" / f"{i:03d}.obj", (0.0, 0.0, 0.0)
    raise ValueError(f"unknown mesh {name!r}")


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and triangles (M, 3) of a Wavefront .obj; polygons are fanned."""
    vertices, triangles = [], []
    for line in path.read_text(errors="replace").splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            vertices.append([float(x) for x in parts[1:4]])
        elif parts[0] == "f":
            idx = [int(tok.split("/")[0]) for tok in parts[1:]]
            idx = [i - 1 if i > 0 else len(vertices) + i for i in idx]
            triangles.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
    return np.asarray(vertices, dtype=np.float64), np.asarray(triangles, dtype=np.int64)


def _euler_matrix(euler_deg: tuple[float, float, float]) -> np.ndarray:
    """Rotation matrix of XYZ Euler angles (applied x first), degrees."""
    ax, ay, az = np.radians(euler_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(ax), -math.sin(ax)], [0, math.sin(ax), math.cos(ax)]])
    ry = np.array([[math.cos(ay), 0, math.sin(ay)], [0, 1, 0], [-math.sin(ay), 0, math.cos(ay)]])
    rz = np.array([[math.cos(az), -math.sin(az), 0], [math.sin(az), math.cos(az), 0], [0, 0, 1]])
    return rz @ ry @ rx


MAX_TRIANGLES = 1200  # more detail is invisible at 64x64 and slows the renderer


def decimate(vertices: np.ndarray, triangles: np.ndarray,
             max_triangles: int = MAX_TRIANGLES) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: merge vertices on ever coarser grids until few enough triangles."""
    cell = 1.0 / 128
    while len(triangles) > max_triangles:
        keys = np.floor(vertices / cell).astype(np.int64)
        _, cluster, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        cluster = cluster.ravel()
        merged = np.zeros((len(counts), 3))
        np.add.at(merged, cluster, vertices)
        tri = cluster[triangles]
        tri = tri[(tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])]
        vertices, triangles = merged / counts[:, None], np.unique(tri, axis=0)
        cell *= 1.25
    return vertices, triangles


@lru_cache(maxsize=256)
def load_mesh(name: str) -> tuple[np.ndarray, np.ndarray]:
    """Unit mesh of `name`: flat-shaded triangle soup (3M, 3) and its normals (3M, 3).

    Centred on its bounding box, upright, scaled to bounding-sphere radius 1. Each triangle
    gets its own three vertices so its face normal shades it flatly (no textures: the body
    colour comes from the shared palette).
    """
    path, euler = _mesh_file(name)
    vertices, triangles = read_obj(path)
    vertices = vertices @ _euler_matrix(euler).T
    vertices -= (vertices.min(axis=0) + vertices.max(axis=0)) / 2
    vertices /= np.linalg.norm(vertices, axis=1).max()
    vertices, triangles = decimate(vertices, triangles)
    soup = vertices[triangles]  # (M, 3, 3)
    normals = np.cross(soup[:, 1] - soup[:, 0], soup[:, 2] - soup[:, 0])
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    keep = length[:, 0] > 1e-12
    normals = normals[keep] / length[keep]
    soup = soup[keep]
    return soup.reshape(-1, 3), np.repeat(normals, 3, axis=0)


def mark_pose(mesh: str, spot: str) -> tuple[np.ndarray, np.ndarray]:
    """Where a mark of `spot` sits on `mesh`: the surface point and the outward direction."""
    soup, _ = load_mesh(mesh)
    direction = np.asarray(MARK_SPOTS[spot], dtype=np.float64)
    direction /= np.linalg.norm(direction)
    point = soup[np.argmax(soup @ direction)]
    return point, direction


# ---------------------------------------------------------------- poses


def _quat_from_axis_angle(axis: tuple[float, float, float], angle: float) -> tuple[float, ...]:
    x, y, z = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    s = math.sin(angle / 2)
    return (x * s, y * s, z * s, math.cos(angle / 2))


def _quat_between(a: np.ndarray, b: np.ndarray) -> tuple[float, ...]:
    """The shortest rotation taking unit vector `a` to unit vector `b`."""
    axis = np.cross(a, b)
    if np.linalg.norm(axis) < 1e-9:
        return (0.0, 0.0, 0.0, 1.0) if a @ b > 0 else (1.0, 0.0, 0.0, 0.0)
    return _quat_from_axis_angle(tuple(axis), math.acos(float(np.clip(a @ b, -1, 1))))


def _quat_multiply(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, ...]:
    """Hamilton product a*b of (x, y, z, w) quaternions: rotate by b, then by a."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def grasp_quaternion(yaw_deg: float, tilt_x_deg: float, tilt_y_deg: float) -> tuple[float, ...]:
    """The object's orientation in the gripper: tilted about x then y, then turned by yaw."""
    tilt = _quat_multiply(_quat_from_axis_angle((0, 1, 0), math.radians(tilt_y_deg)),
                          _quat_from_axis_angle((1, 0, 0), math.radians(tilt_x_deg)))
    quat = _quat_multiply(_quat_from_axis_angle((0, 0, 1), math.radians(yaw_deg)), tilt)
    return tuple(float(q) for q in quat)


def arm_side(arm: str) -> float:
    """+1 for the left arm, -1 for the right: the right arm mirrors the left."""
    return 1.0 if arm == "left" else -1.0


# ---------------------------------------------------------------- rendering


class Renderer:
    """One pybullet DIRECT client that renders whole tracks."""

    def __init__(self, camera: Camera) -> None:
        import pybullet as p

        self.p = p
        self.camera = camera
        self.client = p.connect(p.DIRECT)
        self._kept: dict | None = None  # what `rebuild` keeps between scenes

    def close(self) -> None:
        if self.client >= 0:
            self.p.disconnect(physicsClientId=self.client)
            self.client = -1

    def _body(self, shape: int, position, orientation=(0, 0, 0, 1)) -> int:
        return self.p.createMultiBody(
            baseMass=0, baseVisualShapeIndex=shape, basePosition=list(position),
            baseOrientation=list(orientation), physicsClientId=self.client,
        )

    def _visual(self, rgb, **kwargs) -> int:
        return self.p.createVisualShape(
            rgbaColor=[*rgb, 1.0][:4], specularColor=[0.3, 0.3, 0.3],
            physicsClientId=self.client, **kwargs,
        )

    def _object_shapes(self, obj: ObjectSpec) -> list[tuple[int, tuple, tuple]]:
        """Visual shapes of the object and its mark, each with its pose in the object frame."""
        p = self.p
        soup, normals = load_mesh(obj.mesh)
        shape = self._visual(
            PALETTE[obj.colour], shapeType=p.GEOM_MESH, vertices=soup.tolist(),
            indices=list(range(len(soup))), normals=normals.tolist(),
        )
        parts = [(shape, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))]
        if obj.mark is not None:
            point, direction = mark_pose(obj.mesh, obj.mark.spot)
            disc = self._visual(MARK_COLOURS[obj.mark.colour], shapeType=p.GEOM_CYLINDER,
                                radius=MARK_RADIUS, length=0.04)
            centre = tuple(point + 0.02 * direction)
            turn = _quat_between(np.array([0.0, 0.0, 1.0]), direction)
            parts.append((disc, centre, turn))
        return parts

    def _build_object(self, obj: ObjectSpec,
                      shapes: list[tuple[int, tuple, tuple]] | None = None
                      ) -> list[tuple[int, tuple, tuple]]:
        """Bodies of the object and its mark (from `shapes` if given), with their poses."""
        shapes = self._object_shapes(obj) if shapes is None else shapes
        return [(self._body(shape, pos), pos, quat) for shape, pos, quat in shapes]

    def _build_gripper(self) -> list[tuple[int, tuple, tuple]]:
        """Two fingers pinching the object from above, a palm and the wrist, in the wrist frame."""
        p = self.p
        finger = self._visual(GRIPPER_RGBA[:3], shapeType=p.GEOM_BOX, halfExtents=[0.08, 0.2, 0.4])
        palm = self._visual(GRIPPER_RGBA[:3], shapeType=p.GEOM_BOX, halfExtents=[0.7, 0.24, 0.12])
        wrist = self._visual((0.45, 0.45, 0.5), shapeType=p.GEOM_CYLINDER, radius=0.26,
                             length=1.6)
        layout = [(finger, (0.55, 0.0, 0.95)), (finger, (-0.55, 0.0, 0.95)),
                  (palm, (0.0, 0.0, 1.45)), (wrist, (0.0, 0.0, 2.35))]
        return [(self._body(s, pos), pos, (0.0, 0.0, 0.0, 1.0)) for s, pos in layout]

    def _build_background(self, scene: TrackScene) -> list[tuple[int, Clutter]]:
        self._build_wall(scene)
        return self._build_clutter(scene)

    def _build_wall(self, scene: TrackScene) -> int:
        """The back wall, in the scene's tint."""
        wall = self._visual(scene.wall_rgb, shapeType=self.p.GEOM_BOX, halfExtents=[12, 0.1, 12])
        return self._body(wall, (0.0, 8.0, 0.0))

    def _build_clutter(self, scene: TrackScene) -> list[tuple[int, Clutter]]:
        p = self.p
        bodies = []
        for item in scene.clutter:
            if item.shape == "box":
                shape = self._visual(item.rgb, shapeType=p.GEOM_BOX, halfExtents=list(item.size))
            elif item.shape == "sphere":
                shape = self._visual(item.rgb, shapeType=p.GEOM_SPHERE, radius=item.size[0])
            else:
                shape = self._visual(item.rgb, shapeType=p.GEOM_CYLINDER, radius=item.size[0],
                                     length=2 * item.size[2])
            bodies.append((self._body(shape, item.position), item))
        return bodies

    def _build_tv(self, scene: TrackScene) -> list[int]:
        """The screen's tiles, left to right and top to bottom (none without a screen)."""
        if scene.tv_seed is None:
            return []
        p = self.p
        cols, rows = TV_TILES
        w, h = TV_SIZE[0] / cols, TV_SIZE[1] / rows
        tile = self._visual((0.5, 0.5, 0.5), shapeType=p.GEOM_BOX,
                            halfExtents=[w / 2, 0.05, h / 2])
        cx, cy, cz = TV_CENTRE
        return [
            self._body(tile, (cx + (i - (cols - 1) / 2) * w, cy, cz + ((rows - 1) / 2 - j) * h))
            for j in range(rows) for i in range(cols)
        ]

    def _build_occluder(self) -> int:
        """The foreground occluder, a sphere that `frame` moves into view or out of it."""
        shape = self._visual((0.5, 0.5, 0.5), shapeType=self.p.GEOM_SPHERE,
                             radius=OCCLUDER_RADIUS)
        return self._body(shape, OCCLUDER_HIDDEN)

    def _place_occluder(self, index: int) -> None:
        present, x, y, z, shade = self._occluders[index]
        p, client = self.p, self.client
        if not present:
            p.resetBasePositionAndOrientation(self._occluder, OCCLUDER_HIDDEN, (0, 0, 0, 1),
                                              physicsClientId=client)
            return
        ox, _, oz = self._scene.camera_offset
        centre = (ox + x, y, self.camera.target_z + oz + z)
        p.resetBasePositionAndOrientation(self._occluder, centre, (0, 0, 0, 1),
                                          physicsClientId=client)
        p.changeVisualShape(self._occluder, -1, rgbaColor=[shade, shade, shade, 1.0],
                            physicsClientId=client)

    def _wrist(self, scene: TrackScene, angle: float) -> tuple[float, ...]:
        """The wrist orientation (quaternion) at joint `angle` (radians)."""
        p, side = self.p, arm_side(scene.arm)
        tilt = math.radians(self.camera.arm_tilt_deg)
        base = _quat_from_axis_angle((0.0, 1.0, 0.0), -side * tilt)  # z towards the arm's side
        # phase: the grasp's front (+x) faces the camera (-y) at mark_facing_deg after the start
        phase = -math.pi / 2 - side * math.radians(self.camera.mark_facing_deg)
        turn = _quat_from_axis_angle((0, 0, 1), phase + side * (angle - scene.start_angle))
        return p.multiplyTransforms((0, 0, 0), base, (0, 0, 0), turn)[1]

    def _view(self, scene: TrackScene) -> tuple[list[float], list[float]]:
        p, cam = self.p, self.camera
        ox, oy, oz = scene.camera_offset
        target = [ox, 0.0, cam.target_z + oz]
        eye = [ox, -cam.distance * (1.0 + oy), cam.target_z + oz + 0.4]
        view = p.computeViewMatrix(eye, target, [0, 0, 1], physicsClientId=self.client)
        proj = p.computeProjectionMatrixFOV(cam.fov_deg, 1.0, 0.1, 30.0,
                                            physicsClientId=self.client)
        return view, proj

    def build(self, obj: ObjectSpec, scene: TrackScene) -> None:
        """Put `obj`, the gripper and `scene` into the renderer, replacing what was there.

        Then `frame` renders the held object at any joint angle: a recorded track is the
        frames at its angles, a live episode the frames at the angles a policy turns to.
        """
        p = self.p
        p.resetSimulation(physicsClientId=self.client)
        self._kept = None
        self._scene = scene
        self._held = self._build_object(obj)
        self._gripper = self._build_gripper()
        self._clutter = self._build_background(scene)
        self._tv = self._build_tv(scene)
        self._occluder = self._build_occluder()
        self._prepare(scene)

    def rebuild(self, obj: ObjectSpec, scene: TrackScene) -> None:
        """As `build`, faster for many short episodes (the live environment): the gripper, the
        wall and the screen are kept, and each object's shapes are made once and reused; only
        the object's bodies and the clutter are made anew. The images are those of `build`
        (tested pixel for pixel)."""
        p, client = self.p, self.client
        tv = scene.tv_seed is not None
        # clutter shapes are never freed short of a reset: start afresh now and then
        if self._kept is None or self._kept["tv"] != tv or self._kept["scenes"] >= REBUILD_RESET:
            p.resetSimulation(physicsClientId=client)
            self._gripper = self._build_gripper()
            self._kept = {"tv": tv, "wall": self._build_wall(scene), "shapes": {},
                          "bodies": [], "scenes": 0}
            self._tv = self._build_tv(scene)
            self._occluder = self._build_occluder()
        kept = self._kept
        for body in kept["bodies"]:
            p.removeBody(body, physicsClientId=client)
        p.changeVisualShape(kept["wall"], -1, rgbaColor=[*scene.wall_rgb, 1.0],
                            physicsClientId=client)
        if obj.name not in kept["shapes"]:
            kept["shapes"][obj.name] = self._object_shapes(obj)
        self._scene = scene
        self._held = self._build_object(obj, kept["shapes"][obj.name])
        self._clutter = self._build_clutter(scene)
        kept["bodies"] = [b for b, _, _ in self._held] + [b for b, _ in self._clutter]
        kept["scenes"] += 1
        self._prepare(scene)

    def _prepare(self, scene: TrackScene) -> None:
        """What `frame` needs of a scene beyond its bodies."""
        self._tv_rgb = scene.tv_colours() if self._tv else None
        self._view_proj = self._view(scene)
        self._wobble = scene.wobble()
        self._occluders = scene.occluders()

    def frame(self, angle: float, index: int) -> np.ndarray:
        """(S, S, 3) uint8 image at joint `angle` (radians) of the built scene.

        `index` (0 ≤ index < scene.frames) picks what changes with time rather than with the
        angle: the object's wobble in the grasp, the video on the screen, the clutter's drift,
        whether something passes in front of the object.
        """
        p, cam, client, scene = self.p, self.camera, self.client, self._scene
        wrist = self._wrist(scene, float(angle))
        _, held_q = p.multiplyTransforms((0, 0, 0), wrist, (0, 0, 0), self._wobble[index])
        _, obj_q = p.multiplyTransforms((0, 0, 0), held_q, (0, 0, 0), scene.grasp)
        for body, pos, quat in self._held:
            self._place(body, (0, 0, 0), obj_q, pos, quat)
        for body, pos, quat in self._gripper:
            self._place(body, (0, 0, 0), wrist, pos, quat)
        for body, item in self._clutter:
            pos = [x + index * v for x, v in zip(item.position, item.velocity, strict=True)]
            p.resetBasePositionAndOrientation(body, pos, (0, 0, 0, 1), physicsClientId=client)
        for k, body in enumerate(self._tv):
            p.changeVisualShape(body, -1, rgbaColor=[*self._tv_rgb[index, k], 1.0],
                                physicsClientId=client)
        self._place_occluder(index)
        size = cam.image_size
        view, proj = self._view_proj
        _, _, rgba, _, _ = p.getCameraImage(
            size, size, view, proj, lightDirection=list(scene.light_direction),
            lightColor=list(scene.light_rgb), lightDistance=10.0, shadow=int(cam.shadows),
            lightAmbientCoeff=scene.light_coeffs[0], lightDiffuseCoeff=scene.light_coeffs[1],
            lightSpecularCoeff=scene.light_coeffs[2], renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=client,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[:, :, :3]

    def render_track(self, obj: ObjectSpec, scene: TrackScene) -> tuple[np.ndarray, np.ndarray]:
        """Images (F, S, S, 3) uint8 and joint angles (F,) float32 of one track."""
        self.build(obj, scene)
        angles = scene.angles()
        size = self.camera.image_size
        images = np.empty((len(angles), size, size, 3), dtype=np.uint8)
        for i, angle in enumerate(angles.astype(np.float64)):
            images[i] = self.frame(float(angle), i)
        return images, angles

    def _place(self, body: int, frame_pos, frame_q, pos, quat) -> None:
        world_pos, world_q = self.p.multiplyTransforms(frame_pos, frame_q, pos, quat)
        self.p.resetBasePositionAndOrientation(body, world_pos, world_q,
                                               physicsClientId=self.client)
