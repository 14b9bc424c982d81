"""The simulator's scene, described: objects and their marks, the gripper, clutter, lights,
the screen and the occluder, and the camera.

Everything random about a track is decided beforehand and stored in a `TrackScene`; a
`Renderer` (`daor/data/sim/renderer.py`) turns an (`ObjectSpec`, `TrackScene`) pair into pixels.
The meshes are `daor/data/sim/meshes.py`, the grasp's rotations `daor/data/sim/quaternions.py`.

Units: every mesh is centred and scaled to a bounding-sphere radius of 1. The camera looks
along +y at the object; the wrist axis is tilted from vertical towards the arm's side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from daor.data.sim.quaternions import grasp_quaternion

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


def arm_side(arm: str) -> float:
    """+1 for the left arm, -1 for the right: the right arm mirrors the left."""
    return 1.0 if arm == "left" else -1.0
